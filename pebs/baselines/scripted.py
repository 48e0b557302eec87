"""Shared machinery of the scripted players (SPEC §5): base class, registry, geometry helpers.

A player is a :class:`~tensordict.nn.TensorDictModuleBase` constructed as
``Cls(agent, bank, env_config, seed=0, **params)``. Called on the env's tensordict it reads

- ``(agent, "observation")`` float32 ``[B, 5]``: [own x, own y, visible flag, opponent x,
  opponent y] (unit-square units, the opponent zeros when not visible);
- ``"polygon_index"`` int64 ``[B]``: the map, ``bank.polygons[i]`` (public knowledge);
- ``"is_init"`` bool ``[B, 1]``: True on an episode's first observation (memory resets),

and writes ``(agent, "action")`` float32 ``[B, 2]`` in ``[-1, 1]``: the target point ``p``
as ``2 p - 1``; the env steps ``min(v, distance)`` towards it (``v = env.step_length``).
Nothing else is read (not ``"state"``, not the opponent's keys).

Per polygon, the triangulation, dual tree and geodesic machinery
(:class:`~pebs.envs.geodesic.PolygonPaths`) are built once and kept in a bounded cache
shared by all players of one :class:`~pebs.envs.polygon_bank.PolygonBank`.

Registry: :data:`PURSUERS`, :data:`EVADERS` and :func:`make_player`. Each registered class
has a ``Params`` dataclass (its parameters, defaults and units) from which a Hydra schema
``<name>_schema`` is stored in group ``pursuer`` / ``evader``; ``conf/<group>/<name>.yaml``
lists it first in its defaults, so a misspelt parameter fails at start-up.
"""
from __future__ import annotations

import math
import weakref
from collections import OrderedDict
from dataclasses import dataclass, fields

import numba
import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pebs.config import EnvConfig, params_schema
from pebs.envs.dynamics import move_point
from pebs.envs.geodesic import PolygonPaths, point_along_path
from pebs.envs.geometry import point_in_polygon
from pebs.envs.polygon_bank import PolygonBank
from pebs.envs.pursuit_evasion import AGENTS, as_env_config

__all__ = [
    "PURSUERS",
    "EVADERS",
    "make_player",
    "register_player",
    "ScriptedPlayer",
    "EpisodeMemory",
    "PolygonCache",
    "CachedPolygon",
    "RootedTree",
    "simulate_moves",
    "heading_targets",
    "geodesic_step",
    "fan_targets",
    "reach_point",
    "farthest_point_within",
    "corner_points",
]

PURSUERS: dict[str, type["ScriptedPlayer"]] = {}
EVADERS: dict[str, type["ScriptedPlayer"]] = {}
_REGISTRY = {"pursuer": PURSUERS, "evader": EVADERS}

# A player whose position changed by less than this since its last observation did not move
# (unit-square units; observations are float32, ~6e-8 apart near 1).
STUCK_TOLERANCE = 1e-7
# How far inside W a player aims when rounding a polygon corner (unit-square units). Aiming
# at the vertex itself stops the env's step a hair before it, which after a grazing
# approach is closer to the wall than the float32 observation resolves.
CORNER_OFFSET = 1e-4
# Angular offsets (radians) tried around an ideal heading when the straight step is blocked,
# e.g. at a reflex corner the player stopped just before (the env's wall clearance).
_FAN = np.array([1e-4, 1e-3, 1e-2, 0.05, 0.1, 0.2, 0.4])
_FAN = np.concatenate([_FAN, -_FAN])


# --------------------------------------------------------------------------------------
# Per-polygon cache
# --------------------------------------------------------------------------------------


@dataclass
class RootedTree:
    """The dual tree of a triangulation rooted at one triangle.

    ``parent (T,)`` int (-1 at the root), ``children`` lists, ``leaf_counts (T,)`` int (number
    of childless triangles in each subtree; 1 for a childless one) and ``depth (T,)`` float
    (length of the longest centroid-to-centroid chain from a triangle down to a leaf of its
    subtree, unit-square units).
    """

    root: int
    parent: np.ndarray
    children: list[list[int]]
    leaf_counts: np.ndarray
    depth: np.ndarray

    @classmethod
    def build(cls, paths: PolygonPaths, root: int) -> "RootedTree":
        parent, children = paths.root_tree(int(root))
        order = [int(root)]
        for t in order:  # breadth-first: parents before children
            order.extend(children[t])
        counts = np.zeros(paths.n_triangles, dtype=np.int64)
        depth = np.zeros(paths.n_triangles, dtype=np.float64)
        centroids = paths.centroids
        for t in reversed(order):
            kids = children[t]
            if not kids:
                counts[t] = 1
                continue
            counts[t] = sum(int(counts[c]) for c in kids)
            depth[t] = max(float(np.hypot(*(centroids[c] - centroids[t]))) + depth[c] for c in kids)
        return cls(int(root), parent, children, counts, depth)


class CachedPolygon:
    """One banked polygon's :class:`PolygonPaths`, leaves, rooted trees (built lazily) and
    ``corner_targets (V, 2)``: each vertex moved ``CORNER_OFFSET`` into W along its interior
    bisector, the point a player aims at to round that corner."""

    def __init__(self, paths: PolygonPaths):
        self.paths = paths
        self.leaves = frozenset(paths.leaves())
        self.leaf_array = np.array(sorted(self.leaves), dtype=np.int64)
        self._rooted: dict[int, RootedTree] = {}
        self._vertex_ids = {(float(x), float(y)): i for i, (x, y) in enumerate(paths.vertices)}
        self.corner_targets = corner_points(paths.vertices)

    @property
    def vertices(self) -> np.ndarray:
        return self.paths.vertices

    def rooted(self, root: int) -> RootedTree:
        """The dual tree rooted at triangle ``root`` (memoised; at most T per polygon)."""
        root = int(root)
        tree = self._rooted.get(root)
        if tree is None:
            tree = self._rooted[root] = RootedTree.build(self.paths, root)
        return tree

    def locate(self, point: np.ndarray) -> int:
        """Index of the triangle holding ``point`` ``(2,)``."""
        return int(self.paths.locate(np.asarray(point, dtype=np.float64)[None])[0])

    def inset_path(self, path: np.ndarray) -> np.ndarray:
        """``path`` ``(K, 2)`` with its inner points that are polygon vertices (the reflex
        corners a shortest path bends at) moved to their corner targets: a polyline that
        keeps ``~CORNER_OFFSET`` off the walls, so steps along it never touch one (the env
        stops a step that touches a wall, and shortest paths often run along an edge)."""
        out = np.array(path, dtype=np.float64)
        for k in range(1, out.shape[0] - 1):
            i = self._vertex_ids.get((float(out[k, 0]), float(out[k, 1])))
            if i is not None:
                out[k] = self.corner_targets[i]
        return out


def corner_points(vertices: np.ndarray, offset: float = CORNER_OFFSET) -> np.ndarray:
    """``(V, 2)``: each vertex moved ``offset`` (unit-square units) along the bisector of its
    interior angle (less, for a sliver corner where that point would be outside W)."""
    nxt = np.roll(vertices, -1, axis=0) - vertices
    prv = np.roll(vertices, 1, axis=0) - vertices
    out_angle = np.arctan2(nxt[:, 1], nxt[:, 0])
    # on a CCW ring the interior angle runs counter-clockwise from the outgoing edge to the
    # reversed incoming one; its bisector is the outgoing edge turned by half of it
    interior = np.mod(np.arctan2(prv[:, 1], prv[:, 0]) - out_angle, 2 * np.pi)
    bisector = out_angle + 0.5 * interior
    direction = np.stack([np.cos(bisector), np.sin(bisector)], axis=1)
    out = vertices.copy()
    for i in range(vertices.shape[0]):
        for scale in (1.0, 0.1, 0.01):
            point = vertices[i] + scale * offset * direction[i]
            if point_in_polygon(vertices, point[0], point[1]):
                out[i] = point
                break
    return out


class PolygonCache:
    """A bounded LRU map polygon index -> :class:`CachedPolygon` for one bank.

    Use :meth:`for_bank`: all players of a bank share one cache (the bank's polygons never
    change, an index stays valid forever).
    """

    _shared: "weakref.WeakKeyDictionary[PolygonBank, PolygonCache]" = weakref.WeakKeyDictionary()

    def __init__(self, bank: PolygonBank, max_polygons: int = 256):
        self.bank = bank
        self.max_polygons = max_polygons
        self._entries: OrderedDict[int, CachedPolygon] = OrderedDict()

    @classmethod
    def for_bank(cls, bank: PolygonBank) -> "PolygonCache":
        cache = cls._shared.get(bank)
        if cache is None:
            cache = cls._shared[bank] = cls(bank)
        return cache

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, index: int) -> CachedPolygon:
        index = int(index)
        entry = self._entries.get(index)
        if entry is None:
            if not 0 <= index < len(self.bank):
                raise ValueError(f"polygon_index {index} is not in the bank (it holds {len(self.bank)})")
            entry = CachedPolygon(PolygonPaths(self.bank.polygon_vertices(index)))
            self._entries[index] = entry
            while len(self._entries) > self.max_polygons:
                self._entries.popitem(last=False)
        else:
            self._entries.move_to_end(index)
        return entry


# --------------------------------------------------------------------------------------
# Steps (the env's exact rule) and geodesic walking
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _simulate_moves(vertices, x, y, targets, step_length):
    out = np.empty_like(targets)
    for k in range(targets.shape[0]):
        nx, ny = move_point(vertices, x, y, targets[k, 0], targets[k, 1], step_length)
        out[k, 0] = nx
        out[k, 1] = ny
    return out


def as_sent(targets: np.ndarray) -> np.ndarray:
    """Target points ``(..., 2)`` as the env receives them: clipped to the unit square and
    rounded through the float32 action ``2 p - 1``."""
    action = np.clip(2.0 * np.asarray(targets, dtype=np.float64) - 1.0, -1.0, 1.0).astype(np.float32)
    return (action.astype(np.float64) + 1.0) * 0.5


def simulate_moves(vertices: np.ndarray, position: np.ndarray, targets: np.ndarray,
                   step_length: float) -> np.ndarray:
    """Where the env's step (:func:`~pebs.envs.dynamics.move_point`) takes a player at
    ``position`` ``(2,)`` for each target ``(K, 2)``: ``(K, 2)`` positions."""
    targets = np.ascontiguousarray(as_sent(np.asarray(targets).reshape(-1, 2)))
    return _simulate_moves(vertices, float(position[0]), float(position[1]), targets, float(step_length))


def heading_targets(position: np.ndarray, n_headings: int, radius: float,
                    angles: np.ndarray | None = None) -> np.ndarray:
    """``(n, 2)`` points at ``radius`` around ``position``: ``n_headings`` evenly spaced
    headings, or the given ``angles`` (radians)."""
    if angles is None:
        angles = 2.0 * np.pi * np.arange(n_headings) / n_headings
    return position[None, :] + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def fan_targets(position: np.ndarray, towards: np.ndarray, radius: float) -> np.ndarray:
    """Points at ``radius`` from ``position`` in headings slightly off the one to ``towards``."""
    d = towards - position
    if not np.any(d):
        return np.zeros((0, 2))
    return heading_targets(position, 0, radius, math.atan2(d[1], d[0]) + _FAN)


def _blocked(position: np.ndarray, targets: np.ndarray, ends: np.ndarray, step_length: float) -> np.ndarray:
    """``(K,)`` bool: the step towards each target was cut short by a wall."""
    wanted = np.minimum(step_length, np.hypot(*(as_sent(targets) - position).T))
    return np.hypot(*(ends - position).T) < wanted - 1e-9


def geodesic_step(polygon: CachedPolygon, position: np.ndarray, goal: np.ndarray,
                  step_length: float, n_headings: int = 32, stuck: bool = False) -> np.ndarray:
    """The target point that moves a player from ``position`` along the geodesic to ``goal``
    at full speed (all ``(2,)``, unit-square units).

    The player follows the shortest path inset by ``CORNER_OFFSET`` at its corners
    (:meth:`CachedPolygon.inset_path`). The common case is exact: the goal itself when it
    is in sight and within one step, else the point at arc length ``v`` when that lies on
    the path's first segment. When the path bends within the step (a corner closer than
    ``v``), candidate steps (the corner, headings fanned around it and around the ideal point, ``n_headings``
    even headings) are simulated with the env's rule, and the one ending geodesically closest
    to the goal among those no wall cuts short is taken, so the player rounds corners instead
    of stopping at them. ``stuck`` (the last step did not move the player: it sits against a
    wall, closer than the float32 observation resolves) aims at the centroid of its triangle,
    a direction into W from anywhere near the observed position.
    """
    paths = polygon.paths
    if stuck:
        centroid = paths.centroids[polygon.locate(position)]
        if np.hypot(*(centroid - position)) > 1e-6:
            return centroid.copy()
    path = polygon.inset_path(paths.shortest_path(position, goal))
    seg = np.hypot(*np.diff(path, axis=0).T)
    if seg.shape[0] == 1 and seg[0] <= step_length:
        return np.asarray(goal, dtype=np.float64).copy()
    if seg[0] > step_length + 1e-9:
        return point_along_path(path, step_length)
    ideal = point_along_path(path, step_length)
    corner = path[1]
    candidates = np.concatenate([
        corner[None], ideal[None],
        fan_targets(position, corner, step_length),
        fan_targets(position, ideal, step_length),
        heading_targets(position, n_headings, step_length),
    ])
    ends = simulate_moves(polygon.vertices, position, candidates, step_length)
    remaining = paths.geodesic_distances(goal, ends)
    blocked = _blocked(position, candidates, ends, step_length)
    if not blocked.all():
        remaining[blocked] = np.inf
    return candidates[int(np.argmin(remaining))]


def reach_point(polygon: CachedPolygon, position: np.ndarray, point: np.ndarray, step_length: float,
                n_headings: int = 32, via: np.ndarray | None = None) -> np.ndarray:
    """The target that takes a player from ``position`` to ``point`` (within one step), or,
    when that straight step is blocked (a reflex corner in the way, or one the env's wall
    clearance stops short of), the candidate step (the points ``via`` ``(K, 2)``, headings
    fanned around ``point``, ``n_headings`` even headings at ``v`` and ``v / 2``) no wall
    cuts short whose simulated end is closest to ``point``."""
    first = simulate_moves(polygon.vertices, position, point[None], step_length)[0]
    if np.hypot(*(first - point)) <= 1e-7:
        return np.asarray(point, dtype=np.float64).copy()
    candidates = np.concatenate([
        point[None],
        np.zeros((0, 2)) if via is None else np.asarray(via, dtype=np.float64).reshape(-1, 2),
        fan_targets(position, point, step_length),
        heading_targets(position, n_headings, step_length),
        heading_targets(position, n_headings, 0.5 * step_length),
    ])
    ends = simulate_moves(polygon.vertices, position, candidates, step_length)
    gap = np.hypot(*(ends - point).T)
    blocked = _blocked(position, candidates, ends, step_length)
    if not blocked.all():
        gap[blocked] = np.inf
    return candidates[int(np.argmin(gap))]


def farthest_point_within(path: np.ndarray, point: np.ndarray, radius: float):
    """The point of polyline ``path`` ``(K, 2)`` farthest along it (largest arc length) within
    Euclidean distance ``radius`` of ``point`` ``(2,)``.

    Returns ``(q (2,), s)`` with ``s`` its arc length from ``path[0]``, or ``(None, -1.0)``
    when the whole path is farther than ``radius`` from ``point``.
    """
    a = path[:-1]
    d = np.diff(path, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 0.0
    if not np.any(keep):
        if np.hypot(*(path[0] - point)) <= radius:
            return path[0].copy(), 0.0
        return None, -1.0
    start = np.concatenate([[0.0], np.cumsum(length)])[:-1]
    a, d, length, start = a[keep], d[keep], length[keep], start[keep]
    u = d / length[:, None]
    w = a - point[None, :]
    b = np.einsum("kc,kc->k", u, w)
    c = np.einsum("kc,kc->k", w, w) - radius * radius
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    t_lo, t_hi = -b - root, -b + root  # the segment's line is within radius for t in [t_lo, t_hi]
    ok = (disc >= 0.0) & (t_hi >= 0.0) & (t_lo <= length)
    if not np.any(ok):
        return None, -1.0
    t = np.minimum(t_hi, length)
    s = np.where(ok, start + t, -np.inf)
    k = int(np.argmax(s))
    return a[k] + t[k] * u[k], float(s[k])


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
            raise ValueError(
                f"the {label} needs to see its opponent on every step; set env.full_visibility=true."
            )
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
                raise ValueError(f"the {self.role} {self.name!r} plans on its contaminated region, but the tensordict "
                                 f"has no ({self.agent!r}, 'contaminated'); play it in a PursuitEvasionEnv.")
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
            memory.wanted_move = bool(np.hypot(*(targets[b] - own)) > 1e-6)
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


def make_player(agent: str, name: str, bank: PolygonBank, env_config: EnvConfig, seed: int = 0,
                **params) -> ScriptedPlayer:
    """The registered player ``name`` for side ``agent`` (``"pursuer"`` / ``"evader"``)."""
    if agent not in _REGISTRY:
        raise ValueError(f"agent={agent!r} is not a player; use 'pursuer' or 'evader'.")
    registry = _REGISTRY[agent]
    if name not in registry:
        raise ValueError(f"unknown {agent} {name!r}; valid {agent}s: {', '.join(sorted(registry))}")
    return registry[name](agent, bank, env_config, seed=seed, **params)
