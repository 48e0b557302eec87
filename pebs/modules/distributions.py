"""A mixture of K TanhNormals: a policy that can hold several candidate targets at once.

A TanhNormal policy has one mode. Where the labels it clones (the planner's target points) or
the returns it climbs put good actions in two directions from one state, one Gaussian either
averages them (a target between two corners, where neither is seen) or covers both with a
wide scale. A mixture keeps one component per candidate: a sample (how ``pebs-eval`` plays a SAC
policy) draws one candidate by its weight, and the deterministic action
(:attr:`TanhNormalMixture.deterministic_sample`) is the heaviest component's centre, never their
average.

Shapes: ``logits`` ``[*batch, K]``, ``loc`` and ``scale`` ``[*batch, K, D]``; samples
``[*sample, *batch, D]`` in ``[low, high]``; log-probabilities ``[*sample, *batch]`` (nats, the
density on the bounded action space).

Reparameterisation, as SAC's first GMM policy did (Haarnoja et al. 2018): a sample draws its
component from the weights without gradient, then ``low + (high - low) * (tanh(u) + 1) / 2``
with ``u = loc_k + scale_k * eps``, so the critic's gradient reaches the chosen component's
``loc`` and ``scale``; the weights learn from the log-probability terms (the entropy in SAC's
actor loss, the cloning loss), which score the sample under every component.
"""

from __future__ import annotations

import math

import torch
from torch import distributions as D

__all__ = ["TanhNormalMixture"]


class TanhNormalMixture(D.Distribution):
    """``sum_k softmax(logits)_k * TanhNormal(loc_k, scale_k)`` on the box ``[low, high]^D``.

    Args:
        logits: ``[*batch, K]`` unnormalised log-weights of the components.
        loc, scale: ``[*batch, K, D]`` mean and standard deviation of each component before the tanh.
        low, high: the action bounds (floats or tensors broadcasting to ``[D]``).
    """

    arg_constraints = {}
    has_rsample = True

    def __init__(self, logits: torch.Tensor, loc: torch.Tensor, scale: torch.Tensor, low=-1.0, high=1.0):
        if loc.shape != scale.shape or loc.shape[:-1] != logits.shape:
            raise ValueError(
                f"TanhNormalMixture needs logits [*batch, K] and loc, scale [*batch, K, D]; "
                f"got {tuple(logits.shape)}, {tuple(loc.shape)}, {tuple(scale.shape)}."
            )
        self.log_weights = torch.log_softmax(logits, dim=-1)
        self.loc, self.scale = loc, scale
        self.low = torch.as_tensor(low, dtype=loc.dtype, device=loc.device)
        self.high = torch.as_tensor(high, dtype=loc.dtype, device=loc.device)
        self._half = (self.high - self.low) / 2
        super().__init__(batch_shape=logits.shape[:-1], event_shape=loc.shape[-1:], validate_args=False)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _pick(params: torch.Tensor, component: torch.Tensor) -> torch.Tensor:
        """``params`` ``[.., K, D]`` (broadcast to ``component``'s leading shape) at ``component``
        ``[..]`` -> ``[.., D]``: one component's loc or scale per row."""
        params = params.expand(*component.shape, *params.shape[-2:])
        return params.gather(-2, component[..., None, None].expand(*component.shape, 1, params.shape[-1])).squeeze(-2)

    def _squash(self, u: torch.Tensor) -> torch.Tensor:
        """Pre-tanh value -> action in ``[low, high]`` (kept off the bounds, where the density is 0)."""
        tiny = torch.finfo(u.dtype).eps
        return self.low + self._half * (torch.tanh(u).clamp(-1 + tiny, 1 - tiny) + 1)

    def _log_prob_of_preimage(self, u: torch.Tensor) -> torch.Tensor:
        """log p(action) for the action squashed from ``u`` ``[*sample, *batch, D]``: the mixture's
        density of ``u`` under each component, minus the log-Jacobian of the squash."""
        per_component = D.Normal(self.loc, self.scale).log_prob(u.unsqueeze(-2)).sum(-1)  # [*sample, *batch, K]
        log_density = torch.logsumexp(self.log_weights + per_component, dim=-1)
        # d/du tanh(u) = 1 - tanh(u)^2 = 4 / (e^u + e^-u)^2, in a form that does not overflow
        log_tanh_jacobian = 2 * (math.log(2.0) - u - torch.nn.functional.softplus(-2 * u))
        log_jacobian = (log_tanh_jacobian + torch.log(self._half)).sum(-1)
        return log_density - log_jacobian

    # ------------------------------------------------------------------ Distribution
    def rsample_and_log_prob(self, sample_shape: tuple[int, ...] = ()) -> tuple[torch.Tensor, torch.Tensor]:
        """A sample with pathwise gradients into its component's loc and scale, and its
        log-probability scored on the same pre-tanh value (torchrl's SACLoss calls this)."""
        shape = torch.Size(sample_shape)
        component = D.Categorical(logits=self.log_weights).sample(shape)  # [*sample, *batch]
        loc, scale = self._pick(self.loc, component), self._pick(self.scale, component)
        u = loc + scale * torch.randn_like(loc)
        return self._squash(u), self._log_prob_of_preimage(u)

    def rsample(self, sample_shape: tuple[int, ...] = ()) -> torch.Tensor:
        return self.rsample_and_log_prob(sample_shape)[0]

    def sample(self, sample_shape: tuple[int, ...] = ()) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """log p(value) ``[*batch]``; a value on or beyond a bound is scored just inside it."""
        unit = ((value - self.low) / self._half - 1).clamp(-1 + 1e-6, 1 - 1e-6)
        return self._log_prob_of_preimage(torch.atanh(unit))

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """The heaviest component's centre, squashed: one candidate, not the mixture's mean."""
        return self._squash(self._pick(self.loc, self.log_weights.argmax(-1)))

    @property
    def mode(self) -> torch.Tensor:
        return self.deterministic_sample

    @property
    def weights(self) -> torch.Tensor:
        """``[*batch, K]`` the components' weights (sum to 1)."""
        return self.log_weights.exp()
