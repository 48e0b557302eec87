"""Walking in W: the per-polygon geodesic cache and the steps that follow a shortest path.

What the scripted players (:mod:`pebs.baselines`) and the steering controller walk with.
Coordinates are unit-square units; a step is the env's rule (:func:`pebs.world.motion.move_point`),
replayed exactly (:func:`~pebs.world.motion.simulate_moves`) to choose among candidate targets.

Per polygon, the triangulation, dual tree and geodesic machinery
(:class:`~pebs.world.geodesic.PolygonPaths`) are built once and kept in a bounded cache
(:class:`PolygonCache`) shared by everything that plays on one polygon bank.
"""

from __future__ import annotations

import math
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pebs.world.geodesic import PolygonPaths, point_along_path
from pebs.world.geometry import point_in_polygon
from pebs.world.motion import as_sent, simulate_moves

__all__ = [
    "STUCK_TOLERANCE",
    "CORNER_OFFSET",
    "PolygonSource",
    "PolygonCache",
    "CachedPolygon",
    "RootedTree",
    "corner_points",
    "heading_targets",
    "fan_targets",
    "geodesic_step",
    "STEERINGS",
    "check_steering",
    "GeodesicController",
    "reach_point",
    "farthest_point_within",
]


class PolygonSource(Protocol):
    """What :class:`PolygonCache` reads of a polygon bank (:class:`pebs.envs.polygon_bank.PolygonBank`)."""

    def __len__(self) -> int: ...

    def polygon_vertices(self, index: int) -> np.ndarray: ...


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
    def build(cls, paths: PolygonPaths, root: int) -> RootedTree:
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

    _shared: weakref.WeakKeyDictionary[PolygonSource, PolygonCache] = weakref.WeakKeyDictionary()

    def __init__(self, bank: PolygonSource, max_polygons: int = 256):
        self.bank = bank
        self.max_polygons = max_polygons
        self._entries: OrderedDict[int, CachedPolygon] = OrderedDict()

    @classmethod
    def for_bank(cls, bank: PolygonSource) -> PolygonCache:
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
# Geodesic walking
# --------------------------------------------------------------------------------------


def heading_targets(
    position: np.ndarray, n_headings: int, radius: float, angles: np.ndarray | None = None
) -> np.ndarray:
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


def geodesic_step(
    polygon: CachedPolygon,
    position: np.ndarray,
    goal: np.ndarray,
    step_length: float,
    n_headings: int = 32,
    stuck: bool = False,
) -> np.ndarray:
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
    candidates = np.concatenate(
        [
            corner[None],
            ideal[None],
            fan_targets(position, corner, step_length),
            fan_targets(position, ideal, step_length),
            heading_targets(position, n_headings, step_length),
        ]
    )
    ends = simulate_moves(polygon.vertices, position, candidates, step_length)
    remaining = paths.geodesic_distances(goal, ends)
    blocked = _blocked(position, candidates, ends, step_length)
    if not blocked.all():
        remaining[blocked] = np.inf
    return candidates[int(np.argmin(remaining))]


#: the ways a player's target point becomes its move: ``"straight"`` towards it (the env's rule,
#: SPEC §2) or ``"geodesic"`` along the shortest path in W (:class:`GeodesicController`)
STEERINGS = ("straight", "geodesic")


def check_steering(value, key: str) -> str:
    """``value`` if it names a steering, else a one-sentence error naming ``key``."""
    if value not in STEERINGS:
        raise ValueError(f"{key}={value!r} is not a steering; use {' or '.join(STEERINGS)}.")
    return value


class GeodesicController:
    """Walks a batch of players towards their target points along the geodesic, one call per
    move: the controller of a learned player's ``steering="geodesic"`` in play
    (:class:`pebs.baselines.steering.GeodesicSteering`) and of the env's ``env.steering=geodesic``
    in training, so both take the same steps.

    Per row it keeps the own position at the previous call and whether its target lay away from
    it: a position that did not change since is *stuck* (against a wall, or on a corner the path
    starts on), and :func:`geodesic_step` then aims back into W. It reads only what the player
    observes (its float32 position) and the map.
    """

    def __init__(self, cache: PolygonCache, step_length: float):
        self.cache = cache
        self.step_length = float(step_length)  # distance planned per call (unit-square units)
        self._last_position: np.ndarray | None = None  # (B, 2)
        self._wanted_move: np.ndarray | None = None  # (B,) bool

    def steps(
        self,
        targets: np.ndarray,
        own: np.ndarray,
        polygon_index: np.ndarray,
        episode_start: np.ndarray,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """Target points ``(B, 2)`` whose straight step walks each player along the geodesic
        towards ``targets`` ``(B, 2)`` (clipped to the unit square, as the env clips actions).

        ``own`` ``(B, 2)``: the observed own positions; ``polygon_index`` ``(B,)``;
        ``episode_start`` ``(B,)`` bool: an episode's first move (never stuck; the env's
        ``"is_init"``); ``rows`` ``(B,)`` bool: the rows that move now (the others are returned
        as their clipped targets and keep their state; default all).
        """
        targets = np.clip(np.asarray(targets, dtype=np.float64), 0.0, 1.0)
        own = np.asarray(own, dtype=np.float64)
        n = targets.shape[0]
        rows = np.ones(n, dtype=np.bool_) if rows is None else np.asarray(rows, dtype=np.bool_)
        episode_start = np.asarray(episode_start, dtype=np.bool_)
        if self._last_position is None or self._last_position.shape[0] != n:
            self._last_position, self._wanted_move = own.copy(), np.zeros(n, np.bool_)
        stuck = self._wanted_move & ~episode_start & (np.hypot(*(own - self._last_position).T) < STUCK_TOLERANCE)
        steps = targets.copy()
        away = np.hypot(*(targets - own).T) > 1e-6
        for b in np.flatnonzero(rows & away):
            steps[b] = geodesic_step(
                self.cache.get(int(polygon_index[b])), own[b], targets[b], self.step_length, stuck=bool(stuck[b])
            )
        self._last_position[rows] = own[rows]
        # the target, not the step: a step that goes nowhere (a corner the path starts on) is
        # stuck too, and the next move aims back into W
        self._wanted_move[rows] = away[rows]
        return steps


def reach_point(
    polygon: CachedPolygon,
    position: np.ndarray,
    point: np.ndarray,
    step_length: float,
    n_headings: int = 32,
    via: np.ndarray | None = None,
) -> np.ndarray:
    """The target that takes a player from ``position`` to ``point`` (within one step), or,
    when that straight step is blocked (a reflex corner in the way, or one the env's wall
    clearance stops short of), the candidate step (the points ``via`` ``(K, 2)``, headings
    fanned around ``point``, ``n_headings`` even headings at ``v`` and ``v / 2``) no wall
    cuts short whose simulated end is closest to ``point``."""
    first = simulate_moves(polygon.vertices, position, point[None], step_length)[0]
    if np.hypot(*(first - point)) <= 1e-7:
        return np.asarray(point, dtype=np.float64).copy()
    candidates = np.concatenate(
        [
            point[None],
            np.zeros((0, 2)) if via is None else np.asarray(via, dtype=np.float64).reshape(-1, 2),
            fan_targets(position, point, step_length),
            heading_targets(position, n_headings, step_length),
            heading_targets(position, n_headings, 0.5 * step_length),
        ]
    )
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
