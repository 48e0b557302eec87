"""The scripted players' base class and registry (SPEC §5).

A player is a :class:`~tensordict.nn.TensorDictModuleBase` constructed as
``Cls(agent, bank, env_config, seed=0, **params)``. Called on the env's tensordict it reads

- ``(agent, "observation")`` float32 ``[B, 5]``: [own x, own y, visible flag, opponent x,
  opponent y] (unit-square units, the opponent zeros when not visible);
- ``"polygon_index"`` int64 ``[B]``: the map, ``bank.polygons[i]`` (public knowledge);
- ``"is_init"`` bool ``[B, 1]``: True on an episode's first observation (memory resets),

and writes ``(agent, "action")`` float32 ``[B, 2]`` in ``[-1, 1]``: the target point ``p``
as ``2 p - 1``; the env steps ``min(v, distance)`` towards it (``v = env.step_length``).
Nothing else is read (not ``"state"``, not the opponent's keys).

The geometry they walk with (the per-polygon geodesic cache, geodesic steps) is
:mod:`pebs.world.navigation`; each family of players is its own module
(:mod:`~pebs.baselines.pursuers`, :mod:`~pebs.baselines.planner`, :mod:`~pebs.baselines.evaders`).

Registry: :data:`PURSUERS`, :data:`EVADERS` and :func:`make_player`. Each registered class
has a ``Params`` dataclass (its parameters, defaults and units) from which a Hydra schema
``<name>_schema`` is stored in group ``pursuer`` / ``evader``; ``conf/<group>/<name>.yaml``
lists it first in its defaults, so a misspelt parameter fails at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pebs.config import EnvConfig, params_schema
from pebs.envs.polygon_bank import PolygonBank
from pebs.envs.pursuit_evasion import AGENTS, as_env_config
from pebs.world.navigation import STUCK_TOLERANCE, CachedPolygon, PolygonCache

__all__ = [
    "PURSUERS",
    "EVADERS",
    "make_player",
    "register_player",
    "ScriptedPlayer",
    "EpisodeMemory",
]

PURSUERS: dict[str, type[ScriptedPlayer]] = {}
EVADERS: dict[str, type[ScriptedPlayer]] = {}
_REGISTRY = {"pursuer": PURSUERS, "evader": EVADERS}

# --------------------------------------------------------------------------------------
# The base class
# --------------------------------------------------------------------------------------


@dataclass
class EpisodeMemory:
    """What a player remembers of one sub-env's episode; reset on ``is_init``."""

    polygon_index: int
    step: int = 0  # observations of this episode already acted on
    last_position: np.ndarray | None = None  # own position at the previous observation
    wanted_move: bool = False  # the previous action aimed away from the own position
    stuck: bool = False  # it did, but the own position did not change (a wall stopped the step)
    contaminated: np.ndarray | None = None  # (R, W) uint64: the own region now (players that read it)


class ScriptedPlayer(TensorDictModuleBase):
    """Base of the scripted players: reads the observation, writes ``(agent, "action")``.

    Subclasses define ``Params`` (a dataclass of their parameters), optionally ``Memory``
    (an :class:`EpisodeMemory` subclass) and :meth:`act`, which maps one sub-env's
    observation to a target point in the unit square.

    Args:
        agent: ``"pursuer"`` or ``"evader"``; the side this player plays.
        bank: the env's polygon bank (``env.base_env.bank``).
        env_config: the env's :class:`~pebs.config.EnvConfig` (or a dict / Hydra node).
        seed: seed of the player's own ``numpy`` Generator.
        **params: the fields of ``Params``.
    """

    name: str = ""
    role: str = ""
    needs_full_visibility: bool = False
    # True: it also reads its own ``(agent, "contaminated")`` region (``[B, R, W]`` bit words,
    # the player's information state, not a peek at the opponent) into ``memory.contaminated``
    reads_contaminated: bool = False

    @dataclass
    class Params:
        pass

    Memory = EpisodeMemory

    def __init__(self, agent: str, bank: PolygonBank, env_config: EnvConfig, seed: int = 0, **params):
        super().__init__()
        label = f"{self.role} {self.name!r}" if self.name else type(self).__name__
        if agent not in AGENTS:
            raise ValueError(f"agent={agent!r} is not a player; use 'pursuer' or 'evader'.")
        if self.role and agent != self.role:
            raise ValueError(f"the {label} plays the {self.role}, not the {agent}; pass agent={self.role!r}.")
        self.agent = agent
        self.bank = bank
        self.env_config = env_config if isinstance(env_config, EnvConfig) else as_env_config(env_config)
        # the distance covered per decision: with env.action_repeat = k a target is held for k
        # moves, so the player plans k steps ahead
        self.step_length = float(self.env_config.step_length) * int(self.env_config.action_repeat)
        self.seed = int(seed)
        valid = [f.name for f in fields(self.Params)]
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ValueError(
                f"unknown parameter(s) {', '.join(unknown)} for the {label}; "
                f"valid parameters: {', '.join(valid) or 'none'}."
            )
        self.params = self.Params(**params)
        if self.needs_full_visibility and not self.env_config.full_visibility:
            raise ValueError(f"the {label} needs to see its opponent on every step; set env.full_visibility=true.")
        self.rng = np.random.default_rng(self.seed)
        self.cache = PolygonCache.for_bank(bank)
        self.in_keys = [(agent, "observation"), "polygon_index", "is_init"]
        if self.reads_contaminated:
            self.in_keys.append((agent, "contaminated"))
        self.out_keys = [(agent, "action")]
        self._memory: list[EpisodeMemory | None] = []
        # None: act in every sub-env; a bool array (B,): act only there (others: stay put),
        # for a trainer that lets this player play some sub-envs of a batch
        self.active_rows: np.ndarray | None = None
        # None, or a bool array (B,): rows where it only labels (its target is computed, another
        # player's is played, train.expert_labels): no stuck inference there, since the moves
        # it would read are that player's, not its own
        self.labelling_rows: np.ndarray | None = None

    @property
    def label(self) -> str:
        """How tables name this player."""
        return self.name or type(self).__name__

    @property
    def metrics(self) -> dict[str, float]:
        """Scalars over the states it acted in (none for a scripted player; a learned one has some)."""
        return {}

    def env_transforms(self) -> list:
        """Transforms it needs in the env it plays in (none: it keeps its memory itself)."""
        return []

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self.params).items())
        return f"{type(self).__name__}(agent={self.agent!r}, seed={self.seed}{', ' if params else ''}{params})"

    def reset(self) -> None:
        """Forget every sub-env's episode and restart the random stream from the seed."""
        self._memory = []
        self.rng = np.random.default_rng(self.seed)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get((self.agent, "observation"))
        batch_shape = observation.shape[:-1]
        obs = observation.detach().cpu().numpy().astype(np.float64).reshape(-1, 5)
        n = obs.shape[0]
        index = tensordict.get("polygon_index", None)
        index = np.full(n, -1) if index is None else index.cpu().numpy().reshape(n).astype(np.int64)
        is_init = tensordict.get("is_init", None)
        fresh = np.zeros(n, bool) if is_init is None else is_init.cpu().numpy().reshape(n).astype(bool)
        if len(self._memory) != n:
            self._memory = [None] * n
        regions = None
        if self.reads_contaminated:
            bits = tensordict.get((self.agent, "contaminated"), None)
            if bits is None:
                raise ValueError(
                    f"the {self.role} {self.name!r} plans on its contaminated region, but the tensordict "
                    f"has no ({self.agent!r}, 'contaminated'); play it in a PursuitEvasionEnv."
                )
            regions = bits.detach().cpu().numpy().view(np.uint64).reshape(n, *bits.shape[-2:])
        targets = obs[:, 0:2].copy()  # rows not played stay put
        rows = range(n) if self.active_rows is None else np.flatnonzero(self.active_rows)
        for b in rows:
            memory = self._memory[b]
            if memory is None or fresh[b] or memory.polygon_index != index[b]:
                memory = self._memory[b] = self.Memory(int(index[b]))
            own = obs[b, 0:2]
            memory.stuck = memory.wanted_move and bool(np.hypot(*(own - memory.last_position)) < STUCK_TOLERANCE)
            if regions is not None:
                memory.contaminated = regions[b]
            targets[b] = self.act(obs[b], memory)
            memory.last_position = own.copy()
            labelling = self.labelling_rows is not None and bool(self.labelling_rows[b])
            memory.wanted_move = not labelling and bool(np.hypot(*(targets[b] - own)) > 1e-6)
            memory.step += 1
        action = np.clip(2.0 * targets - 1.0, -1.0, 1.0).astype(np.float32)
        action = torch.from_numpy(action).reshape(*batch_shape, 2).to(observation.device)
        tensordict.set((self.agent, "action"), action)
        return tensordict

    def act(self, observation: np.ndarray, memory: EpisodeMemory) -> np.ndarray:
        """Target point ``(2,)`` in the unit square for one sub-env.

        ``observation``: ``(5,)`` float64 [own x, own y, visible, opponent x, opponent y].
        """
        raise NotImplementedError

    # helpers for subclasses
    def polygon(self, memory: EpisodeMemory) -> CachedPolygon:
        if memory.polygon_index < 0:
            raise ValueError(f"the {self.role} {self.name!r} needs the map: the tensordict has no 'polygon_index'.")
        return self.cache.get(memory.polygon_index)


# --------------------------------------------------------------------------------------
# Registry and Hydra schemas
# --------------------------------------------------------------------------------------


def register_player(role: str, name: str):
    """Class decorator: add a player to :data:`PURSUERS` / :data:`EVADERS` and store its
    Hydra schema ``<name>_schema`` (``_target_``, ``name`` and the ``Params`` fields) in
    config group ``role``."""

    def decorate(cls):
        cls.role, cls.name = role, name
        _REGISTRY[role][name] = cls
        cls.Schema = params_schema(cls, name)
        ConfigStore.instance().store(group=role, name=f"{name}_schema", node=cls.Schema)
        return cls

    return decorate


def make_player(
    agent: str, name: str, bank: PolygonBank, env_config: EnvConfig, seed: int = 0, **params
) -> ScriptedPlayer:
    """The registered player ``name`` for side ``agent`` (``"pursuer"`` / ``"evader"``)."""
    if agent not in _REGISTRY:
        raise ValueError(f"agent={agent!r} is not a player; use 'pursuer' or 'evader'.")
    registry = _REGISTRY[agent]
    if name not in registry:
        raise ValueError(f"unknown {agent} {name!r}; valid {agent}s: {', '.join(sorted(registry))}")
    return registry[name](agent, bank, env_config, seed=seed, **params)
