"""SAC policy and critic (pebs.modules.actor_critic), alone and inside torchrl's SACLoss."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Bounded, Composite
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from pebs.modules.actor_critic import make_actor, make_qvalue, sac_loss_keys
from pebs.modules.belief import belief_image_loss, make_belief_module

AGENT = "pursuer"
BELIEF_DIM = 16
IN_KEYS = [(AGENT, "belief"), (AGENT, "observation")]
IN_FEATURES = BELIEF_DIM + 5


def _state(batch: tuple[int, ...]) -> TensorDict:
    return TensorDict(
        {
            AGENT: TensorDict(
                {
                    "belief": torch.randn(*batch, BELIEF_DIM),
                    "observation": torch.rand(*batch, 5),
                },
                batch,
            )
        },
        batch,
    )


@pytest.mark.parametrize("batch", [(6,), (3, 4)])
def test_actor_samples_bounded_actions_with_log_probs(batch):
    torch.manual_seed(0)
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32)
    td = _state(batch)
    with set_exploration_type(ExplorationType.RANDOM):
        actor(td)
    action = td[AGENT, "action"]
    log_prob = td[AGENT, "action_log_prob"]
    assert action.shape == (*batch, 2)
    assert log_prob.shape == batch
    assert action.abs().max() <= 1.0
    assert torch.isfinite(log_prob).all()
    assert td[AGENT, "loc"].shape == td[AGENT, "scale"].shape == (*batch, 2)
    assert (td[AGENT, "scale"] > 0).all()


def test_actor_deterministic_mode_is_repeatable_and_in_bounds():
    torch.manual_seed(0)
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32)
    td = _state((5,))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        first = actor(td.clone())[AGENT, "action"]
        second = actor(td.clone())[AGENT, "action"]
    assert torch.equal(first, second)
    assert first.abs().max() <= 1.0


def test_actor_spec_bounds_and_composite_specs():
    spec = Composite({AGENT: Composite({"action": Bounded(0.0, 0.5, shape=(2,))})})
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=16, action_spec=spec)
    td = _state((64,))
    with set_exploration_type(ExplorationType.RANDOM):
        action = actor(td)[AGENT, "action"]
    assert action.min() >= 0.0 and action.max() <= 0.5
    with pytest.raises(KeyError, match="evader"):
        make_actor("evader", IN_KEYS, in_features=IN_FEATURES, action_spec=spec)


def test_actor_log_prob_key_is_what_sacloss_reads():
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=16)
    assert actor.log_prob_keys == [(AGENT, "action_log_prob")]
    assert actor.dist_sample_keys == [(AGENT, "action")]


def test_lazy_in_features_materialise_on_first_call():
    actor = make_actor(AGENT, IN_KEYS, hidden=16)
    qvalue = make_qvalue(AGENT, IN_KEYS, hidden=16)
    td = _state((4,))
    actor(td)
    qvalue(td)
    assert td[AGENT, "state_action_value"].shape == (4, 1)


@pytest.mark.parametrize("batch", [(6,), (3, 4)])
def test_qvalue_shape(batch):
    qvalue = make_qvalue(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32)
    td = _state(batch)
    td[AGENT, "action"] = torch.rand(*batch, 2) * 2 - 1
    qvalue(td)
    assert td[AGENT, "state_action_value"].shape == (*batch, 1)


def _sac_batch(batch_size: int, resolution: int) -> TensorDict:
    def group(extra: dict) -> TensorDict:
        pixels = torch.randint(0, 2, (batch_size, 3, resolution, resolution), dtype=torch.uint8)
        fields = {"pixels": pixels, "observation": torch.rand(batch_size, 5), **extra}
        return TensorDict(fields, [batch_size])

    flags = torch.zeros(batch_size, 1, dtype=torch.bool)
    flags[0] = True
    nxt = group({"reward": torch.randn(batch_size, 1), "done": flags, "terminated": flags.clone()})
    current = group({"action": torch.rand(batch_size, 2) * 2 - 1})
    return TensorDict({AGENT: current, "next": TensorDict({AGENT: nxt}, [batch_size])}, [batch_size])


def test_sac_loss_on_nested_keys_backward_is_finite():
    torch.manual_seed(0)
    resolution = 32
    belief = make_belief_module(AGENT, resolution, belief_dim=BELIEF_DIM, channels=8)
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32)
    qvalue = make_qvalue(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32)
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2)
    loss.set_keys(**sac_loss_keys(AGENT))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    target_updater = SoftUpdate(loss, tau=0.005)
    assert loss.tensor_keys.log_prob == (AGENT, "action_log_prob")

    td = _sac_batch(8, resolution)
    belief(td)  # the belief is an input of both networks: run it now and at "next"
    belief(td["next"])
    out = loss(td)
    image_loss = belief_image_loss(td[AGENT, "belief_image"], td[AGENT, "pixels"][:, 2])
    total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"] + image_loss
    total.backward()

    for name in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
        assert torch.isfinite(out[name]).all(), name
    assert torch.isfinite(image_loss)
    for module in (belief, loss.actor_network_params, loss.qvalue_network_params):
        params = (
            list(module.parameters())
            if isinstance(module, TensorDictSequential)
            else list(module.values(include_nested=True, leaves_only=True))
        )
        grads = [p.grad for p in params if p.grad is not None]
        assert grads, f"no gradient reached {type(module).__name__}"
        assert all(torch.isfinite(g).all() for g in grads)
    target_updater.step()


def test_relative_actor_is_centred_on_the_own_position():
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    actor = make_actor(
        "pursuer",
        [("pursuer", "belief"), ("pursuer", "observation")],
        in_features=8 + 5,
        hidden=16,
        relative_to_self=True,
    )
    last = actor.module[0].module.mlp[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    obs = torch.rand(6, 5)
    td = TensorDict({"pursuer": TensorDict({"belief": torch.randn(6, 8), "observation": obs}, [6])}, [6])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        action = actor(td)["pursuer", "action"]
    assert torch.allclose(action, 2 * obs[:, :2] - 1, atol=1e-5)  # a zero offset: stay where you are


@pytest.mark.parametrize("relative", [False, True])
def test_a_mixture_policy_writes_its_components_and_acts_deterministically_at_the_heaviest(relative):
    torch.manual_seed(0)
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32, components=3, relative_to_self=relative)
    td = _state((6,))
    with set_exploration_type(ExplorationType.RANDOM):
        actor(td)
    assert td[AGENT, "logits"].shape == (6, 3)
    assert td[AGENT, "loc"].shape == td[AGENT, "scale"].shape == (6, 3, 2)
    assert td[AGENT, "action"].shape == (6, 2) and td[AGENT, "action"].abs().max() < 1.0
    assert torch.isfinite(td[AGENT, "action_log_prob"]).all() and td[AGENT, "action_log_prob"].shape == (6,)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        played = actor(td.clone())[AGENT, "action"]
    heaviest = td[AGENT, "logits"].argmax(-1)
    torch.testing.assert_close(played, torch.tanh(td[AGENT, "loc"][torch.arange(6), heaviest]))


def test_a_mixture_policy_trains_under_sacloss_its_weights_included():
    torch.manual_seed(0)
    resolution = 32
    belief = make_belief_module(AGENT, resolution, belief_dim=BELIEF_DIM, channels=8)
    actor = make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32, components=4)
    qvalue = make_qvalue(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=32)
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2)
    loss.set_keys(**sac_loss_keys(AGENT))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    td = _sac_batch(8, resolution)
    belief(td)
    belief(td["next"])
    out = loss(td)
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    for name in ("loss_actor", "loss_qvalue", "loss_alpha", "entropy"):
        assert torch.isfinite(out[name]).all(), name
    last = loss.actor_network_params.flatten_keys()
    bias = next(v for k, v in last.items() if k.endswith("mlp.4.bias"))
    # the output rows of the 4 logits get the entropy term's gradient, the others the critic's too
    assert bias.grad is not None and (bias.grad[:4].abs() > 0).all() and torch.isfinite(bias.grad).all()


def test_a_policy_without_components_is_one_sentence():
    with pytest.raises(ValueError, match=r"algo.policy_components=0: a policy needs at least 1 component"):
        make_actor(AGENT, IN_KEYS, in_features=IN_FEATURES, components=0)


def _anchored_state(batch: int, n_anchors: int) -> tuple[TensorDict, torch.Tensor]:
    """A state with ``(AGENT, "viewpoints")`` rows ``(x, y, ..., valid)``: row k valid in the first k + 1 states."""
    td = _state((batch,))
    anchors = torch.zeros(batch, n_anchors, 8)
    anchors[..., :2] = torch.rand(batch, n_anchors, 2) * 0.9 + 0.05
    anchors[..., 7] = (torch.arange(n_anchors)[None, :] <= torch.arange(batch)[:, None]).float()
    td[AGENT, "viewpoints"] = anchors
    return td, anchors


def _anchored_actor(n_anchors: int, free: int = 1):
    from pebs.modules.actor_critic import make_anchored_actor

    return make_anchored_actor(
        AGENT, IN_KEYS, (AGENT, "viewpoints"), n_anchors, [0, 1], 7, in_features=IN_FEATURES, hidden=16, free=free
    )


def test_an_anchored_policy_centres_a_component_on_each_valid_candidate_and_one_on_the_own_position():
    torch.manual_seed(0)
    actor = _anchored_actor(3, free=2)
    td, anchors = _anchored_state(4, 3)
    with torch.no_grad():
        dist = actor.get_dist(td)
    assert dist.weights.shape == (4, 5) and dist.loc.shape == (4, 5, 2)
    # invalid candidates get no weight; the free components always have some
    valid = anchors[..., 7] > 0
    assert bool((dist.weights[:, :3][~valid] < 1e-30).all()) and bool((dist.weights[:, :3][valid] > 1e-3).all())
    assert bool((dist.weights[:, 3:] > 1e-3).all())
    # a candidate's centre is its point (the MLP's output only corrects it, by 0.1 per unit)
    last = actor.module[0].module.mlp[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    with torch.no_grad():
        dist = actor.get_dist(td)
    torch.testing.assert_close(torch.tanh(dist.loc[:, :3]), 2 * anchors[..., :2] - 1, atol=1e-5, rtol=0)
    own = 2 * td[AGENT, "observation"][:, None, :2] - 1
    torch.testing.assert_close(torch.tanh(dist.loc[:, 3:]), own.expand(4, 2, 2), atol=1e-5, rtol=0)
    # equal logits: the deterministic action is the first valid candidate, the best-rate one
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        played = actor(td.clone())[AGENT, "action"]
    torch.testing.assert_close(played, 2 * anchors[:, 0, :2] - 1, atol=1e-5, rtol=0)


def test_an_anchored_policy_trains_under_sacloss_and_clones_a_candidate():
    torch.manual_seed(0)
    actor = _anchored_actor(3)
    qvalue = make_qvalue(AGENT, IN_KEYS, in_features=IN_FEATURES, hidden=16)
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2)
    loss.set_keys(**sac_loss_keys(AGENT))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    td = _sac_batch(4, 32)
    state, anchors = _anchored_state(4, 3)
    for part in (td, td["next"]):
        part[AGENT, "belief"] = torch.randn(4, BELIEF_DIM)
        part[AGENT, "viewpoints"] = anchors
    out = loss(td)
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    assert all(torch.isfinite(out[k]).all() for k in ("loss_actor", "loss_qvalue", "entropy"))
    assert all(torch.isfinite(p.grad).all() for p in actor.parameters() if p.grad is not None)
    # cloning a label on the last valid candidate raises that candidate's weight
    actor.zero_grad()
    optimizer = torch.optim.Adam(actor.parameters(), lr=1e-2)
    label = 2 * anchors[torch.arange(4), torch.arange(4).clamp(max=2), :2] - 1
    before = actor.get_dist(state).weights.detach()
    for _ in range(50):
        optimizer.zero_grad()
        (-actor.get_dist(state).log_prob(label).mean()).backward()
        optimizer.step()
    after = actor.get_dist(state).weights.detach()
    chosen = torch.arange(4).clamp(max=2)
    assert bool((after[torch.arange(4), chosen] > before[torch.arange(4), chosen]).all())


def test_an_anchored_policy_without_candidates_or_free_components_is_one_sentence():
    with pytest.raises(ValueError, match=r"at least 1 candidate and 1 free component, got n_anchors=3 and free=0"):
        _anchored_actor(3, free=0)
