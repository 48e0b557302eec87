"""The mixture of TanhNormals (pebs.modules.distributions): exact against torchrl's TanhNormal,
a density on its box, samples that follow the weights, and the heaviest component in play."""

import pytest
import torch
from torchrl.modules import TanhNormal

from pebs.modules.distributions import TanhNormalMixture


def _mixture(batch=(3,), components=3, low=-1.0, high=1.0, seed=0):
    generator = torch.Generator().manual_seed(seed)
    logits = torch.randn(*batch, components, generator=generator)
    loc = torch.randn(*batch, components, 2, generator=generator)
    scale = 0.2 + torch.rand(*batch, components, 2, generator=generator)
    return TanhNormalMixture(logits, loc, scale, low=low, high=high)


@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (0.0, 0.5)])
def test_identical_components_are_torchrls_tanh_normal(bounds):
    low, high = bounds
    loc, scale = torch.randn(5, 2), 0.1 + torch.rand(5, 2)
    k = 4
    mixture = TanhNormalMixture(
        torch.randn(5, k), loc.unsqueeze(-2).expand(5, k, 2), scale.unsqueeze(-2).expand(5, k, 2), low=low, high=high
    )
    reference = TanhNormal(loc, scale, low=low, high=high)
    value = reference.sample((7,)).clamp(low + 1e-3, high - 1e-3)
    torch.testing.assert_close(mixture.log_prob(value), reference.log_prob(value), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(mixture.deterministic_sample, reference.deterministic_sample)


@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (0.0, 0.5)])
def test_the_density_integrates_to_one_on_its_box(bounds):
    low, high = bounds
    mixture = _mixture(batch=(1,), low=low, high=high)
    n = 600  # midpoint rule on an n x n grid
    side = low + (high - low) * (torch.arange(n, dtype=torch.float64) + 0.5) / n
    grid = torch.stack(torch.meshgrid(side, side, indexing="ij"), -1).reshape(-1, 1, 2).float()
    density = mixture.log_prob(grid).double().exp()
    assert float(density.sum() * ((high - low) / n) ** 2) == pytest.approx(1.0, abs=0.02)


def test_a_reparameterised_sample_is_scored_as_log_prob_scores_it_and_stays_in_bounds():
    torch.manual_seed(0)
    mixture = _mixture(batch=(4,), low=0.0, high=0.5)
    action, log_prob = mixture.rsample_and_log_prob((200,))
    assert action.shape == (200, 4, 2) and log_prob.shape == (200, 4)
    assert action.min() > 0.0 and action.max() < 0.5
    inside = ((action > 0.01) & (action < 0.49)).all(-1)  # away from the saturated tanh
    torch.testing.assert_close(log_prob[inside], mixture.log_prob(action)[inside], rtol=1e-3, atol=1e-3)


def test_samples_follow_the_weights_and_play_takes_the_heaviest_centre():
    torch.manual_seed(0)
    centres = torch.tensor([[-0.6, -0.6], [0.6, 0.6], [0.6, -0.6]])
    weights = torch.tensor([0.2, 0.5, 0.3])
    mixture = TanhNormalMixture(weights.log(), torch.atanh(centres), torch.full((3, 2), 0.05))
    samples = mixture.sample((20000,))
    nearest = torch.cdist(samples, centres).argmin(-1)
    shares = torch.bincount(nearest, minlength=3).float() / len(nearest)
    torch.testing.assert_close(shares, weights, atol=0.015, rtol=0)
    # one candidate, not the mixture's mean (0.24, 0.0), which lies between them all
    torch.testing.assert_close(mixture.deterministic_sample, centres[1])
    torch.testing.assert_close(mixture.weights, weights)


def test_gradients_reach_the_chosen_component_through_the_sample_and_the_weights_through_the_score():
    torch.manual_seed(0)
    logits = torch.zeros(1, 2, requires_grad=True)
    loc = torch.tensor([[[-1.0, -1.0], [1.0, 1.0]]], requires_grad=True)
    scale = torch.full((1, 2, 2), 0.3, requires_grad=True)
    mixture = TanhNormalMixture(logits, loc, scale)
    action, _ = mixture.rsample_and_log_prob()
    action.sum().backward()
    moved = loc.grad.abs().sum(-1)[0]
    assert (moved > 0).sum() == 1  # only the drawn component's centre moves with the sample
    assert logits.grad is None or float(logits.grad.abs().sum()) == 0.0
    logits.grad = None
    mixture.log_prob(torch.tensor([[0.7, 0.7]])).sum().backward()
    assert logits.grad[0, 1] > 0 > logits.grad[0, 0]  # the score favours the component near the value


def test_mismatched_shapes_are_one_sentence():
    with pytest.raises(ValueError, match=r"logits \[\*batch, K\] and loc, scale \[\*batch, K, D\]"):
        TanhNormalMixture(torch.zeros(3, 2), torch.zeros(3, 4, 2), torch.ones(3, 4, 2))


def test_a_bound_is_scored_just_inside_it():
    mixture = _mixture(batch=(2,))
    log_prob = mixture.log_prob(torch.tensor([[1.0, -1.0], [1.5, 0.0]]))
    assert torch.isfinite(log_prob).all()
