"""A pursuer that plans on its own exact contaminated region: ``pursuer=planner``.

RLS searches the triangulation's leaves at random and forgets what it has already seen. The
env, though, keeps every player's contaminated region C (SPEC §3): the pixels where the
opponent may be, given only what the player itself has seen. This pursuer reads its own C
(``(pursuer, "contaminated")``: its information state, never the evader's position) and
chooses where to look next:

- **Viewpoints.** Per polygon, the reflex corners (moved ``inset_px`` pixels into W along
  their bisectors) and the triangle centroids, each with the mask of pixels it surely sees
  (the env's own rule: free space minus shadows and window halos), and the geodesic
  distances between them (:mod:`pebs.world.viewpoints`). Per plan, ``region_samples`` pixels of C (0 by default) and the
  evader's last seen position are added.
- **Scores.** A viewpoint k reached in ``t_k`` moves (geodesic distance over v) clears
  ``|grow(C, t_k) & V_k|`` pixels, where ``grow`` is the env's geodesic growth over those
  moves. A plan is a sequence of ``1 + lookahead`` viewpoints, scored by pixels cleared per
  move (weighted, see Rounds); the region after each viewpoint is the env's update ``grow(C, t) \\ V``. The
  ``beam`` best viewpoints by a cheap screen (cleared now, per move) are expanded at each
  level. A viewpoint is scored by the best plan that starts with it.
- **Rounds.** A pixel of C cleared earlier in the round and contaminated again (by the
  growth) is worth ``recontaminated_weight``, one never cleared in the round 1; and a plan
  must start at a viewpoint that sees a never-cleared one while any is left (else the
  cheap nearby re-clearing of what grew back wins over the far, never-seen corner: the
  pursuer circles). When no fixed viewpoint sees such a pixel (they hide in window halos),
  pixels of it are tried as viewpoints; when none is left, a new round starts
  (:func:`~pebs.world.viewpoints.update_explored`). ``round_memory=false`` keeps that mask empty, every pixel of C
  never cleared: the planner as a player without memory of the round.
- **Choice.** Uniform among the scored viewpoints within a factor ``1 - randomisation`` of
  the best (0: always the best; 1: any with a positive score), from the player's seeded
  generator, so that its route is not one fixed, exploitable sequence. The target is kept
  until reached, until nothing it was chosen for is left in its view, or ``replan_every`` moves.
- **Chase.** When the evader is observed it chases it with RLS's lion's strategy; when
  sight is lost, C is the revealed disk growing each move, and the plans go after it.

Costs: a plan is ``O(beam ** (1 + lookahead))`` region growths and ``beam`` times as many
mask intersections, all compiled (numba) on the bit-packed rows; between plans a move costs
one intersection and one geodesic step, as RLS's search does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from pebs.baselines.pursuers import RLSMemory, RLSPursuer, arc_length_at
from pebs.baselines.scripted import register_player
from pebs.envs.pursuit_evasion import growth_steps
from pebs.world.geodesic import point_along_path
from pebs.world.navigation import CachedPolygon, geodesic_step
from pebs.world.raster import grow_bits, unpack_bits
from pebs.world.viewpoints import (
    ViewpointCache,
    Viewpoints,
    moves_to,
    popcount,
    region_gain,
    update_explored,
    viewpoint_masks,
)

__all__ = ["PlannerPursuer", "Viewpoints", "viewpoint_masks", "plan_scores"]

FALLBACK_SAMPLES = 4  # pixels of C tried as viewpoints when no fixed one sees what the plan needs


# --------------------------------------------------------------------------------------
# Compiled kernels on bit-packed (R, W) uint64 masks (layout of pebs.world.raster)
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _value(region, explored, mask, weight):
    """Pixels of ``region`` in ``mask``: those outside ``explored`` count 1, those inside it
    (cleared earlier in the round and contaminated again) count ``weight``."""
    fresh = 0
    again = 0
    for i in range(region.shape[0]):
        for w in range(region.shape[1]):
            seen = region[i, w] & mask[i, w]
            fresh += popcount(seen & ~explored[i, w])
            again += popcount(seen & explored[i, w])
    return fresh + weight * again


@numba.njit(cache=True)
def _visit(region, explored, mask, t, passable, free, n_grow, work, weight):
    """The plan's model of walking ``t`` moves to a viewpoint and looking: the region grows
    by the env's rule, then loses what the viewpoint surely sees. Returns the value seen
    there and the region and explored mask after (new arrays)."""
    resolution = region.shape[0]
    nxt = region.copy()
    grow_bits(nxt, passable, free, int(t) * n_grow, work, resolution)
    value = _value(nxt, explored, mask, weight)
    seen = explored.copy()
    for i in range(resolution):
        for w in range(nxt.shape[1]):
            nxt[i, w] &= ~mask[i, w]
            seen[i, w] |= mask[i, w]
    return value, nxt, seen


@numba.njit(cache=True)
def _best_rate(
    region,
    explored,
    at,
    gained,
    moves,
    masks,
    distances,
    move_length,
    depth,
    beam,
    passable,
    free,
    n_grow,
    work,
    weight,
):
    """Best value per move of a plan that has reached viewpoint ``at`` with ``region`` and
    ``explored`` (after its view), ``gained`` value in ``moves`` moves, and may visit
    ``depth`` more viewpoints. The last one's value is counted in the region as it is (not
    grown over the walk there): a lower bound that spares the growths at the plan's leaves."""
    best = gained / moves
    if depth == 0:
        return best
    n = masks.shape[0]
    screen = np.empty(n)
    for j in range(n):
        g = _value(region, explored, masks[j], weight)
        screen[j] = (gained + g) / (moves + moves_to(distances[at, j], move_length)) if g > 0 else -1.0
    if depth == 1:  # the last viewpoint: the region after it is not needed, the screen is its score
        for j in range(n):
            if screen[j] > best:
                best = screen[j]
        return best
    order = np.argsort(-screen)
    for r in range(min(beam, n)):
        j = order[r]
        if screen[j] <= 0.0:
            break
        t = moves_to(distances[at, j], move_length)
        g, nxt, seen = _visit(region, explored, masks[j], t, passable, free, n_grow, work, weight)
        rate = _best_rate(
            nxt,
            seen,
            j,
            gained + g,
            moves + t,
            masks,
            distances,
            move_length,
            depth - 1,
            beam,
            passable,
            free,
            n_grow,
            work,
            weight,
        )
        if rate > best:
            best = rate
    return best


@numba.njit(cache=True)
def plan_scores(
    region,
    explored,
    masks,
    own_distances,
    distances,
    move_length,
    lookahead,
    beam,
    passable,
    free,
    n_grow,
    weight,
    require_fresh,
):
    """Score every viewpoint as the first of a plan (see the module docstring).

    Args:
        region: ``(R, W)`` uint64, the pursuer's contaminated region now.
        explored: ``(R, W)`` uint64, the pixels it has cleared in this round.
        masks: ``(K, R, W)`` uint64, what each viewpoint surely sees.
        own_distances: ``(K,)`` geodesic distances from the pursuer (unit-square units).
        distances: ``(K, K)`` geodesic distances between the viewpoints.
        move_length: the env's step length v (distance per move).
        lookahead: viewpoints after the first (0: the value per move of the first alone).
        beam: viewpoints expanded per level.
        passable, free: the polygon's ``(4, R, W)`` and ``(R, W)`` rasters (the env's growth).
        n_grow: pixel steps of growth per move (:func:`~pebs.envs.pursuit_evasion.growth_steps`).
        weight: value of a contaminated pixel inside ``explored`` (an unexplored one is worth 1).
        require_fresh: only viewpoints that see a contaminated pixel outside ``explored`` may
            start a plan (the round is finished first).

    Returns ``(K,)`` float64: value per move of the best plan starting there; -1 for
    viewpoints outside the first level's beam or that would see nothing of the region.
    """
    n = masks.shape[0]
    work = np.empty_like(region)
    screen = np.empty(n)
    for k in range(n):
        g = _value(region, explored, masks[k], weight)
        if require_fresh and _value(region, explored, masks[k], 0.0) == 0:
            g = 0.0
        screen[k] = g / moves_to(own_distances[k], move_length) if g > 0 else -1.0
    scores = np.full(n, -1.0)
    order = np.argsort(-screen)
    for r in range(min(beam, n)):
        k = order[r]
        if screen[k] <= 0.0:
            break
        t = moves_to(own_distances[k], move_length)
        g, nxt, seen = _visit(region, explored, masks[k], t, passable, free, n_grow, work, weight)
        if g <= 0:
            continue
        scores[k] = _best_rate(
            nxt, seen, k, g, t, masks, distances, move_length, lookahead, beam, passable, free, n_grow, work, weight
        )
    return scores


# --------------------------------------------------------------------------------------
# The player
# --------------------------------------------------------------------------------------


@dataclass
class _PlannerMemory(RLSMemory):
    target: np.ndarray | None = None  # the viewpoint walked to (None: plan on the next move)
    path: np.ndarray | None = None  # (K, 2): the inset shortest path to it, kept between moves
    target_mask: np.ndarray | None = None  # (R, W): what it surely sees
    planned_at: int = 0  # step of the last plan
    last_seen_mask: np.ndarray | None = None  # (R, W): what the last seen position surely sees
    explored: np.ndarray | None = None  # (R, W): pixels cleared in this round (see update_explored)
    fresh_plan: bool = False  # the target was chosen for pixels this round has not cleared yet


@register_player("pursuer", "planner")
class PlannerPursuer(RLSPursuer):
    """Plans where to look on its own contaminated region; chases with the lion's strategy
    (see the module docstring). Reads ``(pursuer, "observation")``, ``"polygon_index"``,
    ``"is_init"`` and ``(pursuer, "contaminated")``, nothing else."""

    reads_contaminated = True

    @dataclass
    class Params:
        lookahead: int = 1  # viewpoints planned after the first (0: the best clearing rate now) (count)
        beam: int = 6  # viewpoints expanded at each level of the plan (count)
        randomisation: float = 0.1  # choose among viewpoints scoring >= (1 - this) x the best: 0 greedy, 1 any
        recontaminated_weight: float = 0.1  # value of a pixel cleared earlier this round and contaminated again (0..1)
        region_samples: int = 0  # pixels of C added as viewpoints per plan (count; 0: only when no fixed one will do)
        replan_every: int = 0  # moves after which the target is re-planned anyway (0: on arrival only)
        inset_px: float = 1.0  # how far into W the reflex-corner viewpoints sit (pixels)
        n_headings: int = 32  # headings simulated when a straight step cannot follow the path (count)
        path_samples: int = 16  # points of the lion's path tried when a corner blocks the straight step (count)
        stuck_steps: int = 3  # moves without progress before the target is dropped (steps)
        max_polygons: int = 256  # polygons whose viewpoints are kept in memory (count)
        round_memory: bool = True  # false: the explored mask stays empty (no memory of the round)

        def __post_init__(self):
            problems = []
            if self.lookahead < 0:
                problems.append(f"lookahead={self.lookahead} must be >= 0")
            if self.beam < 1:
                problems.append(f"beam={self.beam} must be >= 1")
            if not 0.0 <= self.randomisation <= 1.0:
                problems.append(f"randomisation={self.randomisation} must lie in [0, 1]")
            if not 0.0 <= self.recontaminated_weight <= 1.0:
                problems.append(f"recontaminated_weight={self.recontaminated_weight} must lie in [0, 1]")
            if self.region_samples < 0 or self.replan_every < 0:
                problems.append("region_samples and replan_every must be >= 0")
            if not self.inset_px > 0.0:
                problems.append(f"inset_px={self.inset_px} must be > 0")
            if self.n_headings < 4 or self.path_samples < 2 or self.stuck_steps < 1 or self.max_polygons < 1:
                problems.append("n_headings must be >= 4, path_samples >= 2, stuck_steps >= 1, max_polygons >= 1")
            if problems:
                raise ValueError("planner pursuer: " + "; ".join(problems) + " (set pursuer.<name>=<value>).")

    Memory = _PlannerMemory

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.move_length = float(self.env_config.step_length)
        self.n_grow = growth_steps(self.env_config, self.bank.resolution)
        self._viewpoints = ViewpointCache(
            self.bank, self.params.inset_px, float(self.env_config.window_halo_px), self.params.max_polygons
        )

    # ------------------------------------------------------------------ per polygon
    def viewpoints(self, index: int, polygon: CachedPolygon) -> Viewpoints:
        """The polygon's fixed viewpoints (built once, kept for ``max_polygons`` polygons)."""
        return self._viewpoints.get(index, polygon)

    def _masks(self, index: int, points: np.ndarray) -> np.ndarray:
        return self._viewpoints.masks(index, points)

    # ------------------------------------------------------------------ acting
    def act(self, observation: np.ndarray, memory: _PlannerMemory) -> np.ndarray:
        polygon = self.polygon(memory)
        own = observation[0:2]
        if observation[2] >= 0.5:  # the evader is observed: chase it
            evader = observation[3:5]
            if memory.mode != "chase":
                memory.mode, memory.chase_root = "chase", own.copy()
            memory.last_seen = evader.copy()
            memory.target = None
            return self._chase(polygon, memory, own, evader)
        if memory.mode == "chase":  # sight lost: C is the revealed disk, growing; plan on it
            memory.mode = "search"
            memory.last_seen_mask = self._masks(memory.polygon_index, memory.last_seen)[0]
            memory.target = None
        region = memory.contaminated
        if memory.explored is None:
            memory.explored = np.zeros_like(region)
        if self.params.round_memory:
            update_explored(memory.explored, region, self.bank.free[memory.polygon_index])
        memory.stuck_steps = memory.stuck_steps + 1 if memory.stuck else 0
        if self._should_plan(memory, own, region):
            self._plan(polygon, memory, own, region)
        if memory.target is None:
            return own.copy()
        return self._step_to_target(polygon, memory, own)

    def _step_to_target(self, polygon: CachedPolygon, memory: _PlannerMemory, own: np.ndarray) -> np.ndarray:
        """:func:`~pebs.world.navigation.geodesic_step` to the target, with the path kept
        between moves: a step along a straight stretch of it needs no new shortest path."""
        v, target = self.step_length, memory.target
        if memory.stuck:
            return geodesic_step(polygon, own, target, v, self.params.n_headings, stuck=True)
        path, s = memory.path, 0.0
        if path is not None:
            s = arc_length_at(path, own)
            if np.hypot(*(point_along_path(path, s) - own)) > 1e-6:
                path = None  # off it (a corner was rounded): a new one from here
        if path is None:
            path, s = polygon.inset_path(polygon.paths.shortest_path(own, target)), 0.0
        memory.path = path
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        rest = np.concatenate([own[None], path[cum > s + 1e-12]])
        if rest.shape[0] < 2:
            return target.copy()
        first = float(np.hypot(*(rest[1] - rest[0])))
        if rest.shape[0] == 2 and first <= v:
            return target.copy()  # the last stretch is a straight segment of W: in sight
        if first > v + 1e-9:
            return point_along_path(rest, v)
        return geodesic_step(polygon, own, target, v, self.params.n_headings)  # a corner within the step

    def _should_plan(self, memory: _PlannerMemory, own: np.ndarray, region: np.ndarray) -> bool:
        if memory.target is None or np.hypot(*(own - memory.target)) <= 1e-6:
            return True
        if memory.stuck_steps >= self.params.stuck_steps:
            return True
        if self.params.replan_every and memory.step - memory.planned_at >= self.params.replan_every:
            return True
        if memory.fresh_plan:  # nothing left there that this round has not cleared
            return _value(region, memory.explored, memory.target_mask, 0.0) == 0
        return region_gain(region, memory.target_mask) == 0  # nothing left to see there

    def _plan(self, polygon: CachedPolygon, memory: _PlannerMemory, own: np.ndarray, region: np.ndarray) -> None:
        """Choose the next target: first among viewpoints that see a pixel not yet cleared in
        this round (then also from such pixels themselves, when no fixed viewpoint sees one:
        they hide in window halos); only when none is left, by the weighted value."""
        fresh = region & ~memory.explored
        attempts = (
            (fresh, self.params.region_samples, True),
            (fresh, FALLBACK_SAMPLES, True),
            (region, FALLBACK_SAMPLES, False),
        )
        for sample_from, samples, require_fresh in attempts:
            points, masks, own_field, scores = self._scores(
                polygon, memory, own, region, sample_from, samples, require_fresh
            )
            if scores.max() > 0.0:
                break
        memory.planned_at, memory.stuck_steps = memory.step, 0
        if scores.max() <= 0.0:
            memory.target = memory.target_mask = memory.path = None
            return
        near_best = np.flatnonzero(scores >= (1.0 - self.params.randomisation) * scores.max())
        near_best = near_best[scores[near_best] > 0.0]
        k = int(near_best[self.rng.integers(len(near_best))]) if len(near_best) > 1 else int(near_best[0])
        memory.target, memory.target_mask, memory.fresh_plan = points[k].copy(), masks[k], require_fresh
        memory.path = polygon.inset_path(own_field.path_to(memory.target))

    def _scores(
        self,
        polygon: CachedPolygon,
        memory: _PlannerMemory,
        own: np.ndarray,
        region: np.ndarray,
        sample_from: np.ndarray,
        samples: int,
        require_fresh: bool,
    ):
        """The candidates (the fixed viewpoints, ``samples`` pixels of ``sample_from``, the last
        seen position while it sees any of C) and their :func:`plan_scores`."""
        fixed = self.viewpoints(memory.polygon_index, polygon)
        extra = self._sampled_points(sample_from, samples)
        extra_masks = [self._masks(memory.polygon_index, extra)] if len(extra) else []
        if memory.last_seen_mask is not None and region_gain(region, memory.last_seen_mask) > 0:
            extra = np.concatenate([extra, memory.last_seen[None]])
            extra_masks.append(memory.last_seen_mask[None])
        paths = polygon.paths
        own_field = paths.distance_field(own)
        points, masks, distances = fixed.points, fixed.masks, fixed.distances
        own_distances = own_field(fixed.prepared)
        if len(extra):
            n_fixed = len(fixed.points)
            points = np.concatenate([fixed.points, extra])
            masks = np.concatenate([fixed.masks, *extra_masks])
            k = points.shape[0]
            distances = np.empty((k, k))
            distances[:n_fixed, :n_fixed] = fixed.distances
            for i in range(n_fixed, k):
                field = paths.distance_field(points[i])
                distances[i, :n_fixed] = distances[:n_fixed, i] = field(fixed.prepared)
                distances[i, n_fixed:] = distances[n_fixed:, i] = field(points[n_fixed:])
            own_distances = np.concatenate([own_distances, own_field(extra)])
        if memory.stuck_steps >= self.params.stuck_steps and memory.target is not None:
            own_distances[np.all(points == memory.target, axis=1)] = np.inf  # try another one
        scores = plan_scores(
            region,
            memory.explored,
            masks,
            own_distances,
            distances,
            self.move_length,
            self.params.lookahead,
            self.params.beam,
            self.bank.passable[memory.polygon_index],
            self.bank.free[memory.polygon_index],
            self.n_grow,
            self.params.recontaminated_weight,
            require_fresh,
        )
        return points, masks, own_field, scores

    def _sampled_points(self, region: np.ndarray, count: int) -> np.ndarray:
        """``count`` pixel centres of the region, uniform among its pixels."""
        if not count:
            return np.zeros((0, 2))
        resolution = self.bank.resolution
        rows, cols = np.nonzero(unpack_bits(region, resolution))
        if rows.shape[0] == 0:
            return np.zeros((0, 2))
        pick = self.rng.choice(rows.shape[0], size=min(count, rows.shape[0]), replace=False)
        return np.stack([(cols[pick] + 0.5) / resolution, (rows[pick] + 0.5) / resolution], axis=1)
