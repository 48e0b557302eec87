"""Scripted evaders (SPEC §5): static, greedy, rash, random.

All positions are unit-square coordinates; ``v`` is the env's ``step_length``. See
:mod:`pebs.baselines.scripted` for the calling convention.

Staying put is the action "target = own position". Actions are float32, so that target
is the observed position rounded to float32 and a "still" player may drift by up to
~1e-7 (once) towards it; nothing larger.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pebs.baselines.scripted import EpisodeMemory, ScriptedPlayer, register_player
from pebs.world.motion import simulate_moves
from pebs.world.navigation import CachedPolygon, geodesic_step, heading_targets

__all__ = ["StaticEvader", "GreedyEvader", "RashEvader", "RandomEvader", "greedy_scores"]


@register_player("evader", "static")
class StaticEvader(ScriptedPlayer):
    """Never moves: the target is always its own position."""

    @dataclass
    class Params:
        pass

    def act(self, observation: np.ndarray, memory: EpisodeMemory) -> np.ndarray:
        return observation[0:2].copy()


def greedy_scores(
    polygon: CachedPolygon, own: np.ndarray, pursuer: np.ndarray, targets: np.ndarray, step_length: float
):
    """Score the candidate ``targets`` ``(K, 2)`` of an evader at ``own`` against a pursuer at
    ``pursuer``: ``(ends (K, 2), score (K,), seen (K,))``.

    ``ends`` are the env's step results, ``score = max(0, d_geo(end, pursuer) - v)`` the
    geodesic distance left after the pursuer's best reply (one step of ``v`` along its
    geodesic towards the end) and ``seen`` whether the pursuer sees the end now.
    """
    ends = simulate_moves(polygon.vertices, own, targets, step_length)
    distance = polygon.paths.geodesic_distances(pursuer, ends)
    score = np.maximum(0.0, distance - step_length)
    seen = polygon.paths.sees(pursuer, ends)
    return ends, score, seen


@register_player("evader", "greedy")
class GreedyEvader(ScriptedPlayer):
    """Full visibility: among the candidate steps (``n_headings`` headings at each of the
    ``step_fractions`` of ``v``, and staying), the one whose end is geodesically farthest
    from the pursuer after the pursuer's best reply; scores within ``tie_tolerance`` of the
    best count as tied and the tie goes to an end the pursuer cannot see (then to the first
    candidate, staying first)."""

    needs_full_visibility = True

    @dataclass
    class Params:
        n_headings: int = 32  # candidate headings, evenly spaced (count)
        # candidate step lengths (fractions of v)
        step_fractions: list[float] = field(default_factory=lambda: [1.0, 0.5])
        tie_tolerance: float = 1e-9  # scores this close to the best are tied (unit-square units)

        def __post_init__(self):
            if self.n_headings < 1 or not self.step_fractions or any(not 0 < f <= 1 for f in self.step_fractions):
                raise ValueError("greedy evader: n_headings must be >= 1 and step_fractions in (0, 1]")

    def candidates(self, own: np.ndarray) -> np.ndarray:
        """``(1 + n_headings * len(step_fractions), 2)`` target points, staying first."""
        rings = [heading_targets(own, self.params.n_headings, f * self.step_length) for f in self.params.step_fractions]
        return np.concatenate([own[None], *rings])

    def act(self, observation: np.ndarray, memory: EpisodeMemory) -> np.ndarray:
        own, pursuer = observation[0:2], observation[3:5]
        if observation[2] < 0.5:  # not observed (cannot happen with full visibility): stay
            return own.copy()
        polygon = self.polygon(memory)
        targets = self.candidates(own)
        _, score, seen = greedy_scores(polygon, own, pursuer, targets, self.step_length)
        tied = score >= score.max() - self.params.tie_tolerance
        hidden = tied & ~seen
        pick = hidden if hidden.any() else tied
        return targets[int(np.argmax(pick))]


@dataclass
class _RashMemory(EpisodeMemory):
    target_triangle: int = -1  # the child triangle being walked to (-1: none)


@register_player("evader", "rash")
class RashEvader(ScriptedPlayer):
    """The rash evader: hides and does not move until seen.

    When seen, the dual tree is rooted at the pursuer's triangle; the children of the
    evader's triangle are its neighbours farther from the pursuer. It walks the geodesic to
    the centroid of one child, ``child_choice``: ``"deepest"`` (default) the child with the
    longest centroid chain down its subtree (the longest run away), ``"most_leaves"`` the
    one with most leaves below, ``"random"`` a uniform one. The choice is kept while that
    triangle stays a child; on entering it the next child is chosen. It freezes as soon as
    it is hidden. In a triangle without children (a leaf of the rooted tree) it goes to,
    and stays at, the candidate point of its triangle (the vertices and edge midpoints,
    pulled 1 % towards the centroid, and the centroid) geodesically farthest from the
    pursuer.
    """

    @dataclass
    class Params:
        child_choice: str = "deepest"  # which child triangle to flee to: deepest | most_leaves | random
        n_headings: int = 32  # headings simulated when a straight step cannot follow the path (count)

        def __post_init__(self):
            if self.child_choice not in ("deepest", "most_leaves", "random"):
                raise ValueError(
                    f"rash evader: child_choice={self.child_choice!r} is unknown; "
                    "use 'deepest', 'most_leaves' or 'random'."
                )

    Memory = _RashMemory

    def act(self, observation: np.ndarray, memory: _RashMemory) -> np.ndarray:
        own = observation[0:2]
        if observation[2] < 0.5:
            return own.copy()
        pursuer = observation[3:5]
        polygon = self.polygon(memory)
        tree = polygon.rooted(polygon.locate(pursuer))
        here = polygon.locate(own)
        kids = tree.children[here]
        if not kids:
            goal = self._farthest_point(polygon, here, pursuer)
        else:
            if memory.target_triangle not in kids:
                memory.target_triangle = self._choose_child(tree, kids)
            goal = polygon.paths.centroids[memory.target_triangle]
        if np.hypot(*(goal - own)) <= 1e-9:
            return own.copy()
        return geodesic_step(polygon, own, goal, self.step_length, self.params.n_headings, stuck=memory.stuck)

    def _choose_child(self, tree, kids: list[int]) -> int:
        if self.params.child_choice == "random":
            return int(kids[int(self.rng.integers(len(kids)))])
        key = tree.depth if self.params.child_choice == "deepest" else tree.leaf_counts
        return int(max(kids, key=lambda t: key[t]))

    @staticmethod
    def _farthest_point(polygon: CachedPolygon, triangle: int, pursuer: np.ndarray) -> np.ndarray:
        corners = polygon.paths.triangles[triangle]
        centroid = polygon.paths.centroids[triangle]
        midpoints = 0.5 * (corners + np.roll(corners, -1, axis=0))
        points = np.concatenate([corners, midpoints])
        points = np.concatenate([points + 0.01 * (centroid - points), centroid[None]])
        distance = polygon.paths.geodesic_distances(pursuer, points)
        return points[int(np.argmax(distance))]


@dataclass
class _RandomWalkMemory(EpisodeMemory):
    target: np.ndarray | None = None
    hold: int = 0  # steps the current target is still kept


@register_player("evader", "random")
class RandomEvader(ScriptedPlayer):
    """Random walk: a target uniform in the disk of ``radius`` around the current position,
    kept for ``hold_steps`` steps (or until reached), then redrawn."""

    @dataclass
    class Params:
        hold_steps: int = 10  # steps each random target is kept (steps)
        radius: float = 0.2  # radius of the disk the target is drawn from (unit-square units)

        def __post_init__(self):
            if self.hold_steps < 1 or self.radius <= 0:
                raise ValueError("random evader: hold_steps must be >= 1 and radius > 0")

    Memory = _RandomWalkMemory

    def act(self, observation: np.ndarray, memory: _RandomWalkMemory) -> np.ndarray:
        own = observation[0:2]
        if memory.hold <= 0 or np.hypot(*(memory.target - own)) <= 1e-6:
            angle, u = self.rng.random(2)
            r = self.params.radius * np.sqrt(u)  # sqrt: uniform over the disk's area
            memory.target = np.clip(own + r * np.array([np.cos(2 * np.pi * angle), np.sin(2 * np.pi * angle)]), 0, 1)
            memory.hold = self.params.hold_steps
        memory.hold -= 1
        return memory.target
