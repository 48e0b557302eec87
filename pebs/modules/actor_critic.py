"""SAC policy and critic for one player group (paper §V.E, SPEC §7).

Policy pi_theta: an MLP on the concatenated ``in_keys`` (for PEBS ``(agent, "belief")`` and
``(agent, "observation")``) -> loc, scale -> TanhNormal on [-1, 1]^2, written to
``(agent, "action")`` with its log-probability at ``(agent, "action_log_prob")``. The action is
a target point; the env maps it to [0, 1]^2.

Critic Q: an MLP on the same inputs plus ``(agent, "action")`` -> ``(agent, "state_action_value")``
[.., 1].

Both read the belief from the tensordict, so the belief module runs first: on the batch and
on ``batch["next"]`` before a SAC loss, and as ``TensorDictSequential(encoder, actor)`` when
acting. With torchrl 0.14.1, ``SACLoss`` picks the actor's action and log-prob keys up by itself
(``actor.dist_sample_keys`` / ``actor.log_prob_keys``); set the rest with :func:`sac_loss_keys`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from pebs.modules.distributions import TanhNormalMixture

ACTION_DIM = 2  # a target point (x, y)


def mlp(in_features: int | None, out_features: int, hidden: int, n_layers: int) -> MLP:
    """``n_layers`` linear layers (n_layers - 1 hidden ones of width ``hidden``), ReLU between.

    torchrl's MLP concatenates several inputs along the last dim; ``in_features=None`` makes
    the first layer lazy (run one forward pass before building an optimizer or a loss).
    """
    if n_layers < 1:
        raise ValueError(f"An MLP needs n_layers >= 1, got {n_layers}.")
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=[hidden] * (n_layers - 1),
        activation_class=nn.ReLU,
    )


def unit_point_preimage(points: torch.Tensor) -> torch.Tensor:
    """``[.., 2]`` the pre-tanh loc whose squashed action is ``points`` (unit-square ``(x, y)``),
    kept off the bounds."""
    return torch.atanh((2.0 * points - 1.0).clamp(-0.999, 0.999))


def own_position_offset(observation: torch.Tensor) -> torch.Tensor:
    """``[.., 2]`` the pre-tanh loc whose squashed action is the player's own position (the
    observation's first two entries, in [0, 1]^2), kept off the bounds."""
    return unit_point_preimage(observation[..., 0:2])


class _GaussianHead(nn.Module):
    """MLP on the concatenated inputs -> (loc, scale), each [.., action_dim]; scale > 0.

    ``relative_to_self``: the last input is the observation vector, and loc is offset by
    atanh(2 * own position - 1), so a zero MLP output puts the TanhNormal's median at the
    player's own position: the network learns where to go *from where it stands* (the
    action itself stays an absolute target point in [-1, 1]^2, SPEC §2).
    """

    def __init__(self, mlp: MLP, relative_to_self: bool = False) -> None:
        super().__init__()
        self.mlp = mlp
        self.relative_to_self = relative_to_self
        self.extractor = NormalParamExtractor()  # scale = biased softplus, >= 1e-4

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, scale = self.extractor(self.mlp(*inputs))
        if self.relative_to_self:
            loc = loc + own_position_offset(inputs[-1])
        return loc, scale


class _MixtureHead(nn.Module):
    """MLP on the concatenated inputs -> (logits [.., K], loc [.., K, D], scale [.., K, D]): the
    parameters of :class:`~pebs.modules.distributions.TanhNormalMixture`; ``relative_to_self``
    offsets every component's loc as :class:`_GaussianHead` does its one."""

    def __init__(self, mlp: MLP, components: int, action_dim: int, relative_to_self: bool = False) -> None:
        super().__init__()
        self.mlp = mlp
        self.components, self.action_dim = components, action_dim
        self.relative_to_self = relative_to_self
        self.extractor = NormalParamExtractor()

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = self.mlp(*inputs)
        logits, params = out[..., : self.components], out[..., self.components :]
        loc, scale = self.extractor(params.unflatten(-1, (self.components, 2 * self.action_dim)))
        if self.relative_to_self:
            loc = loc + own_position_offset(inputs[-1]).unsqueeze(-2)
        return logits, loc, scale


class _AnchoredMixtureHead(_MixtureHead):
    """MLP on the concatenated inputs but the last -> the parameters of a
    :class:`~pebs.modules.distributions.TanhNormalMixture` whose first M components sit on
    given candidate target points and whose last ``free`` ones are centred on the own position.

    The last input is the anchors ``[.., M, F]``: per row a candidate target point ``(x, y)`` in
    the unit square at ``point_columns`` and a flag at ``valid_column`` (0: no candidate, its
    component gets no weight). An anchored component's loc is ``atanh(2 * point - 1)`` plus
    ``ANCHOR_RESIDUAL`` times the MLP's output, so an untrained policy already targets the
    candidates exactly and learns small corrections; the free ones are :class:`_MixtureHead`'s
    with ``relative_to_self`` (the last feature input is the observation vector).
    """

    ANCHOR_RESIDUAL = 0.1  # pre-tanh units per MLP output unit: corrections to a candidate stay near it

    def __init__(self, mlp: MLP, n_anchors: int, free: int, action_dim: int, point_columns, valid_column: int):
        super().__init__(mlp, n_anchors + free, action_dim)
        self.n_anchors, self.free = n_anchors, free
        self.point_columns, self.valid_column = list(point_columns), int(valid_column)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        *features, anchors = inputs
        logits, loc, scale = super().forward(*features)
        points = unit_point_preimage(anchors[..., self.point_columns])
        own = own_position_offset(features[-1]).unsqueeze(-2)
        loc = torch.cat(
            [points + self.ANCHOR_RESIDUAL * loc[..., : self.n_anchors, :], own + loc[..., self.n_anchors :, :]], -2
        )
        valid = torch.cat(
            [anchors[..., self.valid_column] > 0.5, torch.ones_like(logits[..., self.n_anchors :], dtype=torch.bool)],
            -1,
        )
        # a large finite log-weight, not -inf: logsumexp and its gradient stay finite
        return logits.masked_fill(~valid, -1e4), loc, scale


def _action_spec(agent: str, action_spec: TensorSpec | None) -> Composite:
    """The actor's spec, a Composite holding ``(agent, "action")``.

    ``None`` gives Bounded(-1, 1, shape [2]); a leaf spec is nested under the agent; a
    Composite (e.g. the env's full action spec) is used as it is.
    """
    if action_spec is None:
        action_spec = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))
    if isinstance(action_spec, Composite):
        if action_spec.get((agent, "action"), None) is None:
            raise KeyError(
                f"The action spec given to make_actor has no ({agent!r}, 'action') entry; "
                f"pass the env's action spec or the leaf Bounded spec of that key."
            )
        return action_spec
    return Composite({agent: Composite({"action": action_spec})})


def _bound(value: torch.Tensor) -> torch.Tensor | float:
    """A uniform bound as a float (no per-call device copies or syncs in TanhNormal), else the tensor."""
    flat = value.flatten()
    return float(flat[0]) if bool((flat == flat[0]).all()) else value


def _policy(agent: str, head: TensorDictModule, spec: Composite, distribution_class) -> ProbabilisticActor:
    """The head's parameters (its out_keys) -> ``distribution_class`` on the bounds of
    ``(agent, "action")``, writing the action and its log-probability."""
    leaf = spec[(agent, "action")]
    return ProbabilisticActor(
        head,
        in_keys=head.out_keys,
        out_keys=[(agent, "action")],
        spec=spec,
        distribution_class=distribution_class,
        distribution_kwargs={"low": _bound(leaf.space.low), "high": _bound(leaf.space.high)},
        return_log_prob=True,
        log_prob_key=(agent, "action_log_prob"),
    )


def make_actor(
    agent: str,
    in_keys: Sequence[NestedKey],
    in_features: int | None = None,
    hidden: int = 256,
    n_layers: int = 3,
    action_spec: TensorSpec | None = None,
    relative_to_self: bool = False,
    components: int = 1,
) -> ProbabilisticActor:
    """SAC policy for ``agent``: TanhNormal (or a mixture of ``components`` of them) on the bounds
    of ``(agent, "action")``.

    Args:
        agent: player group, "pursuer" or "evader".
        in_keys: tensordict keys concatenated (last dim) as the MLP input, e.g.
            ``[(agent, "belief"), (agent, "observation")]``.
        in_features: total size of those inputs (e.g. 128 + 5); None for a lazy first layer.
        hidden: width of the hidden layers.
        n_layers: number of linear layers (3: two hidden layers and the output layer).
        action_spec: spec of the action (leaf or Composite, see :func:`_action_spec`);
            default Bounded(-1, 1, [2]). Its low/high are the TanhNormal bounds.
        relative_to_self: centre the policy on the own position (the last in_key must be
            ``(agent, "observation")``); see :class:`_GaussianHead`.
        components: 1 for one TanhNormal; K > 1 for a mixture of K
            (:class:`~pebs.modules.distributions.TanhNormalMixture`), whose deterministic action is
            its heaviest component's centre.

    Writes ``(agent, "loc")``, ``(agent, "scale")`` [.., 2] (a mixture: [.., K, 2], and
    ``(agent, "logits")`` [.., K]), ``(agent, "action")`` [.., 2] in [low, high] and
    ``(agent, "action_log_prob")`` [..]. The default interaction type is deterministic (tanh of
    loc); sampling needs ``set_exploration_type(ExplorationType.RANDOM)`` (collectors and SACLoss
    set it).
    """
    if components < 1:
        raise ValueError(
            f"algo.policy_components={components}: a policy needs at least 1 component "
            f"(1: one TanhNormal, K > 1: a mixture of K)."
        )
    spec = _action_spec(agent, action_spec)
    leaf = spec[(agent, "action")]
    action_dim = leaf.shape[-1]
    if components == 1:
        net = _GaussianHead(mlp(in_features, 2 * action_dim, hidden, n_layers), relative_to_self=relative_to_self)
        params, distribution_class = [(agent, "loc"), (agent, "scale")], TanhNormal
    else:
        out_features = components * (1 + 2 * action_dim)
        net = _MixtureHead(mlp(in_features, out_features, hidden, n_layers), components, action_dim, relative_to_self)
        params, distribution_class = [(agent, "logits"), (agent, "loc"), (agent, "scale")], TanhNormalMixture
    return _policy(agent, TensorDictModule(net, in_keys=list(in_keys), out_keys=params), spec, distribution_class)


def make_anchored_actor(
    agent: str,
    in_keys: Sequence[NestedKey],
    anchor_key: NestedKey,
    n_anchors: int,
    point_columns: Sequence[int],
    valid_column: int,
    in_features: int | None = None,
    hidden: int = 256,
    n_layers: int = 3,
    action_spec: TensorSpec | None = None,
    free: int = 1,
) -> ProbabilisticActor:
    """SAC policy for ``agent`` whose components sit on candidate targets the env gives it: a
    :class:`~pebs.modules.distributions.TanhNormalMixture` of ``n_anchors + free`` TanhNormals
    (see :class:`_AnchoredMixtureHead`).

    Args:
        in_keys: the MLP's inputs, as for :func:`make_actor`; the last is ``(agent, "observation")``.
        anchor_key: ``[.., n_anchors, F]`` candidates, a target point in the unit square at
            ``point_columns`` and a 0/1 flag at ``valid_column`` per row (e.g. the viewpoint inputs'
            steps, :class:`~pebs.envs.observations.ViewpointInputs`).
        free: components centred on the own position, beside the anchored ones (at least 1, so
            a state without candidates still has a policy).
        in_features, hidden, n_layers, action_spec: as for :func:`make_actor`.

    Writes what :func:`make_actor`'s mixture writes (``logits`` [.., K], ``loc``, ``scale``
    [.., K, 2], ``action``, ``action_log_prob``; K = n_anchors + free).
    """
    if n_anchors < 1 or free < 1:
        raise ValueError(
            f"An anchored policy needs at least 1 candidate and 1 free component, got n_anchors={n_anchors} "
            f"and free={free}."
        )
    spec = _action_spec(agent, action_spec)
    leaf = spec[(agent, "action")]
    action_dim = leaf.shape[-1]
    components = n_anchors + free
    net = _AnchoredMixtureHead(
        mlp(in_features, components * (1 + 2 * action_dim), hidden, n_layers),
        n_anchors,
        free,
        action_dim,
        point_columns,
        valid_column,
    )
    params = [(agent, "logits"), (agent, "loc"), (agent, "scale")]
    return _policy(
        agent, TensorDictModule(net, in_keys=[*in_keys, anchor_key], out_keys=params), spec, TanhNormalMixture
    )


def make_qvalue(
    agent: str,
    in_keys: Sequence[NestedKey],
    in_features: int | None = None,
    hidden: int = 256,
    n_layers: int = 3,
    action_dim: int = ACTION_DIM,
) -> ValueOperator:
    """SAC critic for ``agent``: Q(in_keys, action) -> ``(agent, "state_action_value")`` [.., 1].

    Args:
        agent: player group.
        in_keys: state keys, as for :func:`make_actor`; ``(agent, "action")`` is appended.
        in_features: total size of the state inputs (without the action); None for lazy.
        hidden, n_layers: as for :func:`make_actor`.
        action_dim: size of ``(agent, "action")``.
    """
    total = None if in_features is None else in_features + action_dim
    return ValueOperator(
        mlp(total, 1, hidden, n_layers),
        in_keys=[*in_keys, (agent, "action")],
        out_keys=[(agent, "state_action_value")],
    )


def sac_loss_keys(agent: str) -> dict[str, NestedKey]:
    """Keyword arguments for ``SACLoss.set_keys`` (torchrl 0.14.1) routing the loss to ``agent``.

    The value key is nested too, so two groups' losses never share ``("next", "state_value")``.
    """
    return {
        "action": (agent, "action"),
        "log_prob": (agent, "action_log_prob"),
        "state_action_value": (agent, "state_action_value"),
        "value": (agent, "state_value"),
        "reward": (agent, "reward"),
        "done": (agent, "done"),
        "terminated": (agent, "terminated"),
    }
