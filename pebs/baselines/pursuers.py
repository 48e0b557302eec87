"""Scripted pursuers (SPEC §5): randomized lion's strategy, greedy, random.

All positions are unit-square coordinates; ``v`` is the env's ``step_length``. See
:mod:`pebs.baselines.scripted` for the calling convention.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pebs.baselines.scripted import EpisodeMemory, ScriptedPlayer, register_player
from pebs.world.geodesic import PolygonPaths, point_along_path
from pebs.world.motion import simulate_moves
from pebs.world.navigation import CachedPolygon, RootedTree, farthest_point_within, geodesic_step, reach_point

__all__ = ["RLSPursuer", "GreedyPursuer", "RandomPursuer", "choose_target_leaf", "arc_length_at"]

ON_LOST = ("search", "nearest_leaf", "last_seen")  # RLS's rules after losing sight of the evader
SIGHT = ("line_of_sight", "observation")  # what RLS reacts to (differs only under full visibility)


def choose_target_leaf(tree: RootedTree, rng: np.random.Generator) -> int:
    """RLS's random target: descend from ``tree.root``, taking each child with probability
    proportional to the number of leaves under it, until a childless triangle.

    This is a uniform draw among the leaves of the rooted tree, i.e. (the root being a leaf
    of the dual tree) among the other leaves. A one-triangle tree returns the root.
    """
    node = tree.root
    while tree.children[node]:
        kids = tree.children[node]
        weights = tree.leaf_counts[kids].astype(np.float64)
        node = kids[int(rng.choice(len(kids), p=weights / weights.sum()))]
    return int(node)


def _sees(polygon: CachedPolygon, a: np.ndarray, b: np.ndarray) -> bool:
    return bool(polygon.paths.sees(a, b[None])[0])


@dataclass
class RLSMemory(EpisodeMemory):
    mode: str = "search"  # "search" | "chase" | "lost"
    root_leaf: int = -1  # leaf the current search round is rooted at (-1: not at a leaf yet)
    target_leaf: int = -1  # leaf the round walks to (-1: none chosen)
    chase_root: np.ndarray | None = None  # the lion's root r, fixed at the first sighting
    last_seen: np.ndarray | None = None  # the evader's last observed position
    deadline: int = 0  # step by which the walk to last_seen gives up
    stuck_steps: int = 0  # consecutive observations without moving while searching


@register_player("pursuer", "rls")
class RLSPursuer(ScriptedPlayer):
    """Randomized lion's strategy (Isler, Kannan, Khanna, IEEE T-RO 21(5), 2005).

    - Search: go to the geodesically nearest leaf of the triangulation's dual tree (at once
      if the own triangle is one), root the tree there, draw a target leaf
      (:func:`choose_target_leaf`, uniform among the other leaves) and walk the geodesic to
      its centroid at full speed. Arrival is *entering* the leaf triangle: it is convex, so
      from any point of it the pursuer sees all of it. A new round is rooted there.
    - Chase (evader visible): the lion's strategy. At the first sighting the root ``r`` is
      fixed at the pursuer's position; each step the pursuer moves to the point of the
      shortest path ``r -> evader`` farthest from ``r`` (along the path) within one step,
      so it stays on that path and its geodesic distance from ``r`` never decreases. When
      the evader is within one step and in sight it steps straight at it.
    - Sight lost (``on_lost``): ``"search"`` (default) starts a new randomized search round
      rooted at the own triangle, the target leaf uniform among all leaves, as RLS restarts
      its randomized guess when the evader escapes the lion; ``"nearest_leaf"`` starts over
      from phase one (the nearest leaf, then rounds); ``"last_seen"`` walks to the last seen
      position and searches (from the nearest leaf) if the evader is not seen on arrival or
      the walk is overdue by ``lost_patience`` steps. The default was calibrated against
      Table I of the paper (docs/players.md, "RLS and its calibration"): against the rash evader, which
      freezes where it was last seen, ``"last_seen"`` re-finds it almost every time.
    - What it reacts to (``sight``): ``"line_of_sight"`` (default) chases only an evader in
      its line of sight, also in full-visibility games (RLS is a line-of-sight algorithm:
      it searches until it sees the evader); ``"observation"`` chases whenever the
      observation's visible flag is set, i.e. from t = 0 under full visibility. Under
      partial visibility the two are the same (the flag is the line of sight).
    """

    @dataclass
    class Params:
        n_headings: int = 32  # headings simulated when a straight step cannot follow the path (count)
        lost_patience: int = 10  # extra steps allowed for the walk to the last seen position (steps)
        stuck_steps: int = 3  # observations without moving before a search round is redrawn (steps)
        path_samples: int = 16  # points of the lion's path tried when a corner blocks the straight step (count)
        on_lost: str = "search"  # after losing sight: search | nearest_leaf | last_seen (see the class docstring)
        sight: str = "line_of_sight"  # what it chases: line_of_sight | observation (differ only under full visibility)

        def __post_init__(self):
            if self.n_headings < 4 or self.lost_patience < 0 or self.stuck_steps < 1 or self.path_samples < 2:
                raise ValueError(
                    "rls pursuer: n_headings must be >= 4, lost_patience >= 0, stuck_steps >= 1, path_samples >= 2"
                )
            if self.on_lost not in ON_LOST:
                raise ValueError(
                    f"rls pursuer: on_lost={self.on_lost!r} is not one of {', '.join(ON_LOST)}; "
                    f"set pursuer.on_lost to one of them"
                )
            if self.sight not in SIGHT:
                raise ValueError(
                    f"rls pursuer: sight={self.sight!r} is not one of {', '.join(SIGHT)}; "
                    f"set pursuer.sight to one of them"
                )

    Memory = RLSMemory

    def choose_target_leaf(self, paths: PolygonPaths, root: int, rng: np.random.Generator | None = None) -> int:
        """A target leaf for a search round rooted at triangle ``root`` (see the module
        function :func:`choose_target_leaf`)."""
        return choose_target_leaf(RootedTree.build(paths, root), self.rng if rng is None else rng)

    def act(self, observation: np.ndarray, memory: RLSMemory) -> np.ndarray:
        polygon = self.polygon(memory)
        own = observation[0:2]
        if self._in_sight(polygon, observation):
            evader = observation[3:5]
            if memory.mode != "chase":
                memory.mode = "chase"
                memory.chase_root = own.copy()
            memory.last_seen = evader.copy()
            return self._chase(polygon, memory, own, evader)
        if memory.mode == "chase":
            if self.params.on_lost == "search":
                memory.mode = "search"
                self._start_round(polygon, memory, polygon.locate(own))
                return self._search(polygon, memory, own)
            if self.params.on_lost == "nearest_leaf":
                memory.mode = "search"
                memory.root_leaf = memory.target_leaf = -1
                return self._search(polygon, memory, own)
            memory.mode = "lost"
            remaining = polygon.paths.geodesic_distance(own, memory.last_seen)
            memory.deadline = memory.step + math.ceil(remaining / self.step_length) + self.params.lost_patience
        if memory.mode == "lost":
            arrived = np.hypot(*(own - memory.last_seen)) <= 1e-6
            if not arrived and memory.step < memory.deadline:
                return geodesic_step(
                    polygon, own, memory.last_seen, self.step_length, self.params.n_headings, stuck=memory.stuck
                )
            memory.mode = "search"
            memory.root_leaf = memory.target_leaf = -1
        return self._search(polygon, memory, own)

    def _in_sight(self, polygon: CachedPolygon, observation: np.ndarray) -> bool:
        """Whether RLS reacts to the evader this step (see ``sight`` in the class docstring)."""
        if observation[2] < 0.5:
            return False
        if self.params.sight == "observation" or not self.env_config.full_visibility:
            return True  # under partial visibility the flag is the env's exact line of sight
        return _sees(polygon, observation[0:2], observation[3:5])

    def _search(self, polygon: CachedPolygon, memory: RLSMemory, own: np.ndarray) -> np.ndarray:
        memory.stuck_steps = memory.stuck_steps + 1 if memory.stuck else 0
        here = polygon.locate(own)
        if memory.target_leaf < 0:
            if here in polygon.leaves:
                self._start_round(polygon, memory, here)
            else:  # phase one: the geodesically nearest leaf
                centroids = polygon.paths.centroids[polygon.leaf_array]
                distance = polygon.paths.geodesic_distances(own, centroids)
                memory.target_leaf = int(polygon.leaf_array[int(np.argmin(distance))])
        elif here == memory.target_leaf:
            self._start_round(polygon, memory, here)
        elif memory.stuck_steps >= self.params.stuck_steps:
            # cannot make progress towards this leaf (should not happen): redraw it
            self._start_round(polygon, memory, memory.root_leaf if memory.root_leaf >= 0 else here)
        goal = polygon.paths.centroids[memory.target_leaf]
        return geodesic_step(polygon, own, goal, self.step_length, self.params.n_headings, stuck=memory.stuck)

    def _start_round(self, polygon: CachedPolygon, memory: RLSMemory, root: int) -> None:
        memory.root_leaf = int(root)
        memory.target_leaf = choose_target_leaf(polygon.rooted(root), self.rng)
        memory.stuck_steps = 0

    def _chase(self, polygon: CachedPolygon, memory: RLSMemory, own: np.ndarray, evader: np.ndarray) -> np.ndarray:
        v = self.step_length
        if np.hypot(*(evader - own)) <= v and _sees(polygon, own, evader):
            return evader.copy()
        if memory.stuck:
            return geodesic_step(polygon, own, evader, v, self.params.n_headings, stuck=True)
        target = self.lion_target(polygon, memory.chase_root, own, evader)
        if target is None:  # off the root's path by more than a step (cannot happen in a chase): re-root here
            memory.chase_root = own.copy()
            return geodesic_step(polygon, own, evader, v, self.params.n_headings)
        return target

    def lion_target(
        self, polygon: CachedPolygon, root: np.ndarray, own: np.ndarray, evader: np.ndarray
    ) -> np.ndarray | None:
        """The lion's step: the target on the shortest path ``root -> evader`` (inset at its
        corners, :meth:`~pebs.world.navigation.CachedPolygon.inset_path`) farthest from
        ``root`` along it that lies within one step of ``own`` and that a straight step
        reaches (a corner of the path may hide the farthest point within ``v``: then the
        farthest reachable point of the path, at worst the corner). ``None`` when the path
        is farther than ``v`` from ``own``."""
        v = self.step_length
        path = polygon.inset_path(polygon.paths.shortest_path(root, evader))
        lion, s_lion = farthest_point_within(path, own, v)
        if lion is None:
            return None
        end = simulate_moves(polygon.vertices, own, lion[None], v)[0]
        if np.hypot(*(end - lion)) <= 1e-7:
            return lion
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        s_own = arc_length_at(path, own)
        arcs = np.linspace(s_own, s_lion, self.params.path_samples)
        arcs = np.unique(np.concatenate([arcs, cum[(cum > s_own) & (cum < s_lion)]]))
        points = np.stack([point_along_path(path, a) for a in arcs])
        ends = simulate_moves(polygon.vertices, own, points, v)
        reachable = np.nonzero(np.hypot(*(ends - points).T) <= 1e-7)[0]
        if reachable.shape[0]:
            return points[reachable[-1]]
        return reach_point(polygon, own, lion, v, self.params.n_headings)


def arc_length_at(path: np.ndarray, point: np.ndarray) -> float:
    """Arc length along polyline ``path`` ``(K, 2)`` of its point nearest to ``point``."""
    a = path[:-1]
    d = np.diff(path, axis=0)
    length2 = np.maximum(np.einsum("kc,kc->k", d, d), 1e-300)
    t = np.clip(np.einsum("kc,kc->k", point[None] - a, d) / length2, 0.0, 1.0)
    gap = np.hypot(*(a + t[:, None] * d - point[None]).T)
    k = int(np.argmin(gap))
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(length2))])
    return float(cum[k] + t[k] * np.sqrt(length2[k]))


@register_player("pursuer", "greedy")
class GreedyPursuer(ScriptedPlayer):
    """Steps along the geodesic towards the evader (needs ``env.full_visibility=true``);
    straight at it when it is within one step and in sight."""

    needs_full_visibility = True

    @dataclass
    class Params:
        n_headings: int = 32  # headings simulated when a straight step cannot follow the path (count)

    def act(self, observation: np.ndarray, memory: EpisodeMemory) -> np.ndarray:
        own, evader = observation[0:2], observation[3:5]
        if observation[2] < 0.5:  # not observed (cannot happen with full visibility): stay
            return own.copy()
        polygon = self.polygon(memory)
        if np.hypot(*(evader - own)) <= self.step_length and _sees(polygon, own, evader):
            return evader.copy()
        return geodesic_step(polygon, own, evader, self.step_length, self.params.n_headings, stuck=memory.stuck)


@dataclass
class _RandomMemory(EpisodeMemory):
    target: np.ndarray | None = None
    hold: int = 0  # steps the current target is still kept


@register_player("pursuer", "random")
class RandomPursuer(ScriptedPlayer):
    """Random target points, uniform in the unit square, each kept for ``hold_steps`` steps
    (or until reached) so the pursuer travels instead of jittering in place."""

    @dataclass
    class Params:
        hold_steps: int = 10  # steps each random target is kept (steps)

        def __post_init__(self):
            if self.hold_steps < 1:
                raise ValueError(f"random pursuer: hold_steps={self.hold_steps} must be >= 1")

    Memory = _RandomMemory

    def act(self, observation: np.ndarray, memory: _RandomMemory) -> np.ndarray:
        own = observation[0:2]
        if memory.hold <= 0 or np.hypot(*(memory.target - own)) <= 1e-6:
            memory.target = self.rng.random(2)
            memory.hold = self.params.hold_steps
        memory.hold -= 1
        return memory.target
