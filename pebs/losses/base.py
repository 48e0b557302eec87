"""The learner seam: what a training algorithm declares, and the registry of algorithms.

A learner owns the networks, losses and optimisers of the side(s) it trains. The trainer
(:mod:`pebs.training`) and the learned player (:mod:`pebs.baselines.learned`) call only what
:class:`Learner` declares:

- ``agents``: the sides it plays (``("pursuer",)``, ``("evader",)``, or both);
- :meth:`stored_keys`: the compact keys a transition of its replay buffer keeps;
- :meth:`input_transform`: the transform that computes its inputs from the env's compact
  state (``"polygon_index"``, own position, bit-packed region), run on replay samples, and
  inside :meth:`policy` for inputs the env does not render itself (the env renders images);
- ``on_policy``: where its batches come from (BenchMARL's ``on_policy()``): ``False``, a replay
  buffer of everything it collected, with :meth:`make_sampler` (``None``: uniform) and
  :meth:`replay_batch_size`, the transitions it samples for a requested batch (a sequence
  sampler takes whole slices); ``True``, the last rollout ``[B', T]`` only, cut into
  minibatches by :meth:`rollout_batches` (PPO: its advantages computed there, once);
- :meth:`update`: one gradient step on a batch -> scalars named ``"<agent>/<metric>"``;
- :meth:`policy`: the acting module of one side (reads the env's tensordict, writes
  ``(agent, "action")``), as evaluation plays it; :meth:`exploration_policy`, the one that
  collects its training data (SAC samples its policy: the same module; DDPG adds noise),
  and :meth:`observe_collection`, told the env-steps collected (noise annealing);
- :meth:`compile_updates`: ``torch.compile`` what its updates run, where it has such a part
  (``train.compile``: a setting of the machine, not of the algorithm);
- :meth:`env_transforms`: transforms its policy needs appended to the env it acts in (a
  recurrent policy's hidden-state primer); ``recurrent``: whether its policy carries a state
  from one decision to the next (a GRU memory; the learned player notes another decision
  interval than the trained one);
- :meth:`training_state` / :meth:`load_training_state`: models, targets, optimisers;
- optional :meth:`acting_metrics` (per-row scalars on the states it acted in, e.g. PEBS's
  held-out belief IoU) and :meth:`figures` (pictures from a sampled batch).

Registry: ``@register_algorithm("sac_cnn")`` on a subclass adds it to :data:`ALGORITHMS` and
stores its Hydra schema ``<name>_schema`` in config group ``algo`` (``_target_``, ``name`` and
the fields of its ``Params`` dataclass): the dataclass *is* the schema, so every
hyper-parameter is declared once and a misspelt key fails at start-up. ``conf/algo/<name>.yaml``
lists the schema first and documents each value.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import ClassVar

import torch
from hydra.core.config_store import ConfigStore
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from pebs.config import params_schema

__all__ = [
    "ALGORITHMS",
    "EnvInfo",
    "Learner",
    "register_algorithm",
    "algorithm_class",
    "make_learner",
    "learner_key",
    "expert_action",
    "algorithm_config",
    "ComputeInputs",
    "adam",
]

ALGORITHMS: dict[str, type[Learner]] = {}


@dataclass(frozen=True)
class EnvInfo:
    """The env settings a learner's networks and inputs depend on (saved in its checkpoints)."""

    resolution: int  # raster size R of the images and regions (pixels)
    action_repeat: int = 1  # moves per decision the policy was trained with
    self_radius_px: float = 2.0  # own-position disk in the images (pixels)
    max_steps: int = 150  # episode timeout T (moves)
    steering: str = "straight"  # how the env walked the policy's targets in training (env.steering)

    @classmethod
    def from_env_config(cls, env_config) -> EnvInfo:
        return cls(
            int(env_config.resolution),
            int(env_config.action_repeat),
            float(env_config.self_radius_px),
            int(env_config.max_steps),
            str(env_config.steering),
        )

    @classmethod
    def from_saved(cls, saved: Mapping) -> EnvInfo:
        """From a checkpoint's ``env`` metadata (older checkpoints lack the later fields)."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in saved.items() if k in known})

    @property
    def decisions_per_episode(self) -> int:
        """Decisions a player makes in an episode that times out (T / action_repeat, rounded up)."""
        return -(-self.max_steps // self.action_repeat)


def expert_action(batch: TensorDictBase, agent: str) -> torch.Tensor:
    """The action a cloning loss fits on a demonstration row ``[..., 2]``: the expert's
    ``(agent, "expert_action")`` (played, or only labelled with ``train.expert_labels``), or
    ``(agent, "action")`` for a batch without it (the expert played those rows)."""
    action = batch.get((agent, "expert_action"), None)
    return batch.get((agent, "action")) if action is None else action


def adam(parameters, lr: float) -> torch.optim.Optimizer:
    """The learners' Adam: torch's fused kernel (one pass over all tensors instead of a
    Python loop of small ops per parameter; about 1 ms less per update and optimiser at the
    ``pebs_quick`` shapes on the CPU), the same update rule up to float rounding."""
    return torch.optim.Adam(parameters, lr=lr, fused=True)


class Learner(nn.Module):
    """Base class of the training algorithms (see the module docstring).

    Args:
        agents: the sides it trains, e.g. ``("pursuer",)``.
        env_info: :class:`EnvInfo` of the env it trains in.
        seed: seed of its own random draws (e.g. sampled inputs).
        acting_only: build only what :meth:`policy` needs (a player in ``pebs-eval``: no
            critics, targets or optimisers); it cannot :meth:`update`.
        **params: the fields of its ``Params`` dataclass.
    """

    name: ClassVar[str] = ""

    @dataclass
    class Params:
        pass

    #: whether one instance must own both sides (``maddpg``); per-player learners are built once per side
    owns_both_sides: ClassVar[bool] = False
    #: whether it learns from the last rollout only (PPO) instead of a replay buffer
    on_policy: ClassVar[bool] = False
    #: whether its policy carries a state from one decision to the next (a GRU memory that steps
    #: once a decision): another decision interval feeds that memory a cadence it never learned
    recurrent: ClassVar[bool] = False
    #: the share of ``Params.imitation_weight`` its cloning loss weighs with now: 1, or less late in
    #: training where the trainer anneals it (``train.imitation_anneal_from``, set every epoch)
    imitation_scale: float = 1.0

    def __init__(self, agents: Sequence[str], env_info: EnvInfo, seed: int = 0, acting_only: bool = False, **params):
        super().__init__()
        self.agents = tuple(agents)
        self.env_info = env_info
        self.seed = int(seed)
        self.acting_only = bool(acting_only)
        self.params = self.Params(**params)

    @property
    def imitation_weight(self) -> float:
        """The cloning loss's weight in this update: ``Params.imitation_weight`` (0 where its
        algorithm has none) times :attr:`imitation_scale`."""
        return float(getattr(self.params, "imitation_weight", 0.0)) * self.imitation_scale

    # ------------------------------------------------------------------ declared
    @property
    def uses_demonstrations(self) -> bool:
        """Whether its buffer also keeps the transitions a scripted expert played on its side,
        flagged ``(agent, "expert")``, with the expert's action ``(agent, "expert_action")``
        (behaviour cloning; with ``train.expert_labels`` also its own moves, the expert's
        action there the one it would have played)."""
        return False

    def stored_keys(self) -> list[NestedKey]:
        """The compact keys a transition keeps (everything else is recomputed at sampling)."""
        keys: list[NestedKey] = ["polygon_index", ("next", "polygon_index")]
        for agent in self.agents:
            keys += [
                (agent, "observation"),
                (agent, "contaminated"),
                (agent, "action"),
                ("next", agent, "observation"),
                ("next", agent, "contaminated"),
                ("next", agent, "reward"),
                ("next", agent, "done"),
                ("next", agent, "terminated"),
            ]
            if self.uses_demonstrations:
                keys += [(agent, "expert"), (agent, "expert_action")]
        return keys

    def input_transform(self, bank):
        """The transform computing its inputs from a stored batch's compact state, or ``None``."""
        return None

    def make_sampler(self):
        """Its replay sampler (``None``: TorchRL's uniform ``RandomSampler``)."""
        return None

    def replay_batch_size(self, requested: int) -> int:
        """Transitions to sample when ``requested`` are asked for (a multiple of its slice length)."""
        return requested

    def rollout_batches(self, rollout: TensorDictBase, batch_size: int) -> Iterator[TensorDictBase]:
        """An on-policy learner's batches of ``batch_size`` from the last rollout ``[B', T]`` (the
        sub-envs where its own policies acted, or with demonstrations all, in time order; its
        inputs computed): as many as the trainer draws."""
        raise NotImplementedError(f"{self.name} learns from a replay buffer (on_policy is False).")

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step on ``batch`` (its inputs computed); scalars ``"<agent>/<metric>"``."""
        raise NotImplementedError

    def policy(self, agent: str, bank=None) -> TensorDictModuleBase:
        """Acting module of ``agent``: the env's tensordict -> ``(agent, "action")``.

        ``bank``: the env's polygon bank, for inputs computed from the map (lidar)."""
        raise NotImplementedError

    def exploration_policy(self, agent: str, bank=None) -> TensorDictModuleBase:
        """The module that collects ``agent``'s training data (default: :meth:`policy`)."""
        return self.policy(agent, bank)

    def compile_updates(self) -> bool:
        """``torch.compile`` the part of its updates worth compiling (``train.compile``); False
        when it has none (the default). Acting stays eager; the numbers are the eager ones up
        to float rounding, the checkpoint format is the same either way."""
        return False

    def observe_collection(self, env_steps: int) -> None:
        """Told after each collected batch how many env-steps it held (e.g. to anneal noise)."""

    def env_transforms(self, agent: str) -> list:
        """Transforms to append to an env that ``agent``'s policy acts in (default: none)."""
        return []

    def acting_networks(self) -> list[nn.Module]:
        """The modules its policies and :meth:`acting_metrics` read (default: all of it); an
        exported player (:mod:`pebs.checkpoints`) keeps only their tensors."""
        return [self]

    def acting_state_dict(self) -> dict[str, torch.Tensor]:
        """The entries of ``state_dict()`` that hold the tensors of :meth:`acting_networks`,
        each tensor once (a module registered under two names keeps its first); loading them
        with ``strict=False`` restores everything acting reads."""
        wanted = {
            (t.data_ptr(), tuple(t.shape))
            for module in self.acting_networks()
            for t in (*module.parameters(), *module.buffers())
        }
        kept, seen = {}, set()
        for key, tensor in self.state_dict(keep_vars=True).items():
            identity = (tensor.data_ptr(), tuple(tensor.shape))
            if identity in wanted and identity not in seen:
                kept[key] = tensor.detach()
                seen.add(identity)
        return kept

    def training_state(self) -> dict:
        """Models, target networks and optimiser states."""
        return {"modules": self.state_dict(), "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()}}

    def load_training_state(self, state: dict) -> None:
        self.load_state_dict(state["modules"])
        for key, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state["optimizers"][key])

    def acting_metrics(self, td: TensorDictBase, agent: str) -> dict[str, torch.Tensor]:
        """Per-row scalars ``[B]`` on the states ``agent`` just acted in (after :meth:`policy`)."""
        return {}

    def rendered_belief(self, td: TensorDictBase, agent: str) -> torch.Tensor | None:
        """The belief image ``[B, R, R]`` in [0, 1] that ``agent`` renders on the states ``td``
        (from its ``(agent, "pixels")``, or its ``(agent, "belief")`` once it acted there), in
        the pixel convention of the images; None for a learner without a belief."""
        return None

    def figures(self, batch: TensorDictBase, run_dir: Path) -> list[Path]:
        """Pictures of a sampled batch (its inputs computed) written into ``run_dir``."""
        return []

    def describe(self) -> dict:
        """The algorithm config that rebuilds it: ``_target_``, ``name`` and its parameters."""
        return {
            "_target_": f"{type(self).__module__}.{type(self).__qualname__}",
            "name": self.name,
            **asdict(self.params),
        }


class ComputeInputs(TensorDictModuleBase):
    """A compact-state transform (:mod:`pebs.envs.observations`) as the first module of a policy."""

    def __init__(self, transform):
        super().__init__()
        self.transform = transform
        self.in_keys = list(transform.in_keys)
        self.out_keys = list(transform.out_keys)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return self.transform.fill(td)


def register_algorithm(name: str):
    """Class decorator: add a :class:`Learner` subclass to :data:`ALGORITHMS` and store its
    Hydra schema ``<name>_schema`` in config group ``algo``."""

    def decorate(cls):
        cls.name = name
        ALGORITHMS[name] = cls
        cls.Schema = params_schema(cls, name)
        ConfigStore.instance().store(group="algo", name=f"{name}_schema", node=cls.Schema)
        return cls

    return decorate


def algorithm_class(name: str, target: str | None = None) -> type[Learner]:
    """The learner class of algorithm ``name`` (its ``_target_`` imported first, so a user's
    module registers itself); one sentence listing the registered names otherwise."""
    if target:
        import hydra

        try:
            hydra.utils.get_class(target)
        except Exception as error:  # hydra wraps import errors in its own
            raise ValueError(f"algorithm {name!r}: cannot import its class {target!r} ({error}).") from None
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; registered algorithms: {', '.join(sorted(ALGORITHMS))}.")
    return ALGORITHMS[name]


def algorithm_config(name: str, base: Mapping | None = None, overrides: Mapping | None = None) -> dict:
    """The full config of algorithm ``name``: its registered defaults, updated by ``base`` (a
    config of the same algorithm, e.g. the ``algo`` group) and then ``overrides``; unknown
    keys are one sentence listing the valid ones."""
    cls = algorithm_class(name, (base or {}).get("_target_"))
    config = {"_target_": f"{cls.__module__}.{cls.__qualname__}", "name": name, **asdict(cls.Params())}
    for source in (base or {}), (overrides or {}):
        _check_parameters(cls, name, {k for k in source if k not in ("_target_", "name")})
        config.update(source)
    return config


def _check_parameters(cls: type[Learner], name: str, keys) -> None:
    """One sentence naming the keys that are not parameters of algorithm ``name``."""
    valid = [f.name for f in fields(cls.Params)]
    unknown = sorted(set(keys) - set(valid))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {', '.join(unknown)} for algorithm {name!r}; valid parameters: {', '.join(valid)}."
        )


def learner_key(learner: Learner) -> str:
    """A learner's name in buffers, counters and checkpoints: the sides it plays, joined by ``+``
    (``"pursuer"``, ``"evader"``, or ``"pursuer+evader"`` for an algorithm that owns both)."""
    return "+".join(learner.agents)


def make_learner(
    config: Mapping, agents: Sequence[str], env_info: EnvInfo, seed: int = 0, acting_only: bool = False
) -> Learner:
    """A learner from an algorithm config (``name``, optional ``_target_``, parameters)."""
    config = dict(config)
    name = config.pop("name")
    cls = algorithm_class(name, config.pop("_target_", None))
    _check_parameters(cls, name, config)
    if cls.owns_both_sides and len(agents) != 2:
        raise ValueError(
            f"algorithm {name!r} trains both players; set pursuer=learned and evader=learned, both with {name}."
        )
    return cls(agents, env_info, seed=seed, acting_only=acting_only, **config)
