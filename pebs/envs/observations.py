"""Inputs of the feed-forward baselines computed from the env's compact state (SPEC §7).

- :func:`lidar_ranges` / :class:`LidarRanges`: K range readings from the own position to the
  walls of W, ray k at angle 2πk/K from +x (counter-clockwise), in unit-square units, exact
  (float64 ray-edge intersection against every edge, compiled and parallel over points).
- :func:`sample_region_points` / :class:`RegionPoints`: M points drawn uniformly from the
  player's contaminated region C (a set pixel of the bit-packed region, then uniform inside
  that pixel), in unit-square coordinates (x, y); pixel (row i, column j) spans
  x in [j/R, (j+1)/R), y in [i/R, (i+1)/R) (SPEC §1).

- :class:`ViewpointInputs`: the map's viewpoints (:mod:`pebs.world.viewpoints`) that would
  clear most of the player's contaminated region per move, each with the step one decision
  takes towards it along the shortest path, what it clears and how far it is.
- :class:`RoundMemory`: the pixels the player has cleared in this round (the planner pursuer's
  memory, :func:`~pebs.world.viewpoints.update_explored`), kept across an episode's steps;
  with it :class:`ViewpointInputs` also says what of each view was never cleared this round.

These transforms (but :class:`RoundMemory`, which remembers) read only ``"polygon_index"``,
``(agent, "observation")`` and ``(agent, "contaminated")`` (and ``(agent, "explored")``), so, like :class:`~pebs.envs.transforms.BeliefImages`, the same
code runs where a policy acts and on a replay-buffer sample (``forward`` fills the root
and ``"next"``): the buffer stores the compact state only. :class:`ViewpointInputs` costs
about 0.35 ms a state (a distance field, then one sight test per viewpoint), which at replay
(root and next of 64 transitions, 64 updates an epoch) would be 8 times the 1,024 states the env
describes an epoch, so it runs in the env instead (an env transform: its output is
stored with each transition).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import shapely
import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs.transforms import Transform

from pebs.envs.polygon_bank import PolygonBank
from pebs.envs.transforms import unpack_bits_torch
from pebs.world.geodesic import point_along_path
from pebs.world.geometry import as_vertices
from pebs.world.navigation import PolygonCache
from pebs.world.viewpoints import ViewpointCache, moves_to_each, region_gain, region_gains, update_explored

__all__ = [
    "lidar_ranges",
    "lidar_ranges_banked",
    "sample_region_points",
    "LidarRanges",
    "RegionPoints",
    "ViewpointInputs",
    "VIEWPOINT_FEATURES",
]

# How far outside an edge's ends (a fraction of the edge) a ray still counts as meeting it.
VERTEX_SLACK = 1e-12
# How far outside W (unit-square units) an observed position may lie: float32 rounding of a
# position within ~6e-8 of a wall, with a margin.
OUTSIDE_SLACK = 1e-6


@numba.njit(cache=True, parallel=True)
def _lidar_kernel(vertices, n_vertices, polygon_index, points, n_rays):
    """``(B, K)`` float64 distances: point b's rays against polygon ``polygon_index[b]``'s edges.

    ``vertices (P, Vmax, 2)`` CCW, ``n_vertices (P,)``, ``polygon_index (B,)``, ``points (B, 2)``.

    A reading is where the ray leaves W: from inside W, its nearest edge crossing, which
    crosses from the edge's inner side (an exit: ``denom > 0`` on a CCW ring). An observed
    position is float32, and a player that walked to a point within ~6e-8 of a wall is
    observed a rounding error outside W. Its rays into W first enter W across that wall,
    within ``OUTSIDE_SLACK``: they read their nearest exit, the far wall. Its rays away from
    W enter it nowhere near, or never: they read 0 (it stands at the wall). Both are within
    that rounding error of the readings from its true position.
    """
    n = points.shape[0]
    out = np.empty((n, n_rays))
    for b in numba.prange(n):
        p = polygon_index[b]
        nv = n_vertices[p]
        px = points[b, 0]
        py = points[b, 1]
        for k in range(n_rays):
            angle = 2.0 * math.pi * k / n_rays
            dx = math.cos(angle)
            dy = math.sin(angle)
            exit_t = np.inf
            entry_t = np.inf
            for e in range(nv):
                ax = vertices[p, e, 0]
                ay = vertices[p, e, 1]
                f = e + 1 if e + 1 < nv else 0
                ex = vertices[p, f, 0] - ax
                ey = vertices[p, f, 1] - ay
                denom = dx * ey - dy * ex
                if denom == 0.0:  # ray parallel to the edge: it meets it only end-on, at a vertex
                    continue  # that the neighbouring edges also hold
                wx = ax - px
                wy = ay - py
                t = (wx * ey - wy * ex) / denom
                s = (wx * dy - wy * dx) / denom
                # s within a hair of [0, 1]: a ray through a vertex meets one of its two edges
                # although rounding puts s just outside both (it would read as if outside W)
                if t >= 0.0 and -VERTEX_SLACK <= s <= 1.0 + VERTEX_SLACK:
                    if denom > 0.0:
                        exit_t = min(exit_t, t)
                    else:
                        entry_t = min(entry_t, t)
            if exit_t < np.inf and (exit_t <= entry_t or entry_t < OUTSIDE_SLACK):
                out[b, k] = exit_t
            else:
                out[b, k] = 0.0
    return out


def lidar_ranges(polygon: shapely.Polygon, points: np.ndarray, n_rays: int) -> np.ndarray:
    """Range readings ``[N, n_rays]`` float64 from each point ``[N, 2]`` (inside ``polygon``)
    to its walls: ray k at angle 2πk/n_rays from +x, distances in unit-square units."""
    if n_rays < 1:
        raise ValueError(f"n_rays={n_rays} must be at least 1")
    vertices = as_vertices(polygon)
    points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    return _lidar_kernel(
        vertices[None], np.array([len(vertices)]), np.zeros(len(points), dtype=np.int64), points, int(n_rays)
    )


def lidar_ranges_banked(bank: PolygonBank, polygon_index: np.ndarray, points: np.ndarray, n_rays: int) -> np.ndarray:
    """:func:`lidar_ranges` for a batch over banked polygons: ``[B]``, ``[B, 2]`` -> ``[B, n_rays]``."""
    return _lidar_kernel(
        bank.vertices,
        bank.n_vertices,
        np.ascontiguousarray(polygon_index, dtype=np.int64),
        np.ascontiguousarray(points, dtype=np.float64),
        int(n_rays),
    )


def sample_region_points(
    contaminated: torch.Tensor, n_points: int, generator: torch.Generator | None = None, resolution: int | None = None
) -> torch.Tensor:
    """``n_points`` points drawn uniformly from each bit-packed region.

    Args:
        contaminated: ``[B, R, W]`` int64 bit words (column j = bit j % 64 of word j // 64).
        n_points: points M per region.
        generator: torch generator on ``contaminated``'s device (seeded: the same draws again).
        resolution: R (default: the number of rows).

    Returns ``[B, M, 2]`` float32 (x, y) in the unit square: a set pixel drawn uniformly (with
    replacement), then a uniform point inside it. An empty region (never in the env: C holds
    the opponent's pixel or the disk around a seen opponent) gives zeros.
    """
    resolution = contaminated.shape[-2] if resolution is None else resolution
    batch = contaminated.shape[0]
    weights = unpack_bits_torch(contaminated, resolution).reshape(batch, -1).float()
    empty = weights.sum(-1) == 0
    weights[empty] = 1.0  # multinomial needs mass; these rows are zeroed below
    pixel = torch.multinomial(weights, n_points, replacement=True, generator=generator)
    offset = torch.rand((batch, n_points, 2), generator=generator, device=contaminated.device)
    row = torch.div(pixel, resolution, rounding_mode="floor")
    column = pixel - row * resolution
    points = (torch.stack([column, row], dim=-1).float() + offset) / resolution
    points[empty] = 0.0
    return points


class _CompactStateTransform(Transform):
    """A transform that computes ``(agent, out_name)`` from the compact state of a tensordict:
    in an env (``_call`` / ``_reset``) and on a stored batch (``forward``: root and ``"next"``)."""

    out_name = ""

    def __init__(self, agents, in_names):
        agents = tuple(agents)
        in_keys = ["polygon_index"] + [(a, k) for a in agents for k in in_names]
        super().__init__(in_keys=in_keys, out_keys=[(a, self.out_name) for a in agents])
        self.agents = agents

    def compute(self, td: TensorDictBase, agent: str) -> torch.Tensor:
        raise NotImplementedError

    def fill(self, td: TensorDictBase) -> TensorDictBase:
        for agent in self.agents:
            td.set((agent, self.out_name), self.compute(td, agent))
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.fill(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self.fill(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if (self.agents[0], "observation") in tensordict.keys(include_nested=True):
            self.fill(tensordict)
        nxt = tensordict.get("next", None)
        if nxt is not None and (self.agents[0], "observation") in nxt.keys(include_nested=True):
            self.fill(nxt)
        return tensordict


class LidarRanges(_CompactStateTransform):
    """``(agent, "lidar")`` float32 ``[B, K]``: :func:`lidar_ranges` from the own position."""

    out_name = "lidar"

    def __init__(self, bank: PolygonBank, n_rays: int = 32, agents=("pursuer", "evader")):
        if n_rays < 1:
            raise ValueError(f"n_rays={n_rays} must be at least 1")
        super().__init__(agents, ("observation",))
        self.bank = bank
        self.n_rays = int(n_rays)

    def compute(self, td: TensorDictBase, agent: str) -> torch.Tensor:
        position = td.get((agent, "observation"))[..., 0:2]
        index = td.get("polygon_index")
        batch_shape = index.shape
        ranges = lidar_ranges_banked(
            self.bank,
            index.reshape(-1).cpu().numpy(),
            position.reshape(-1, 2).detach().cpu().double().numpy(),
            self.n_rays,
        )
        return torch.from_numpy(ranges.astype(np.float32)).reshape(*batch_shape, self.n_rays).to(position.device)


class RegionPoints(_CompactStateTransform):
    """``(agent, "region_points")`` float32 ``[B, M, 2]``: :func:`sample_region_points` of the
    player's own contaminated region, from a generator seeded with ``seed`` (one per device)."""

    out_name = "region_points"

    def __init__(self, resolution: int, n_points: int = 32, seed: int = 0, agents=("pursuer", "evader")):
        if n_points < 1:
            raise ValueError(f"n_points={n_points} must be at least 1")
        super().__init__(agents, ("contaminated",))
        self.resolution = int(resolution)
        self.n_points = int(n_points)
        self.seed = int(seed)
        self._generators: dict[str, torch.Generator] = {}

    def generator(self, device: torch.device) -> torch.Generator:
        key = str(device)
        if key not in self._generators:
            self._generators[key] = torch.Generator(device=device).manual_seed(self.seed)
        return self._generators[key]

    def compute(self, td: TensorDictBase, agent: str) -> torch.Tensor:
        region = td.get((agent, "contaminated"))
        batch_shape = region.shape[:-2]
        flat = region.reshape(-1, *region.shape[-2:])
        points = sample_region_points(flat, self.n_points, self.generator(flat.device), self.resolution)
        return points.reshape(*batch_shape, self.n_points, 2)


#: the columns of ``(agent, "viewpoints")``, per viewpoint kept (unit-square units; shares of W's free pixels)
VIEWPOINT_FEATURES = ("step_x", "step_y", "point_x", "point_y", "clears", "distance", "clears_per_move", "valid")
#: the columns after those with ``round_memory``: what of C it clears that this round never
#: cleared, and the planner's value per move (those plus ``recontaminated_weight`` x the rest)
ROUND_FEATURES = ("clears_fresh", "value_per_move")


class RoundMemory(Transform):
    """``(agent, "explored")`` int64 bit words ``[B, R, W]`` (the layout of ``(agent,
    "contaminated")``): the free pixels the player has cleared in this round, the planner
    pursuer's memory (:func:`~pebs.world.viewpoints.update_explored`: what is not contaminated
    is added; when nothing of C is left outside it, a new round starts from what is not
    contaminated now).

    It is updated once per env step from that step's C (a decision of ``env.action_repeat``
    moves in training, one move in a one-move env; the planner updates it every move), and
    starts empty at each episode's first observation (``"is_init"``). It is a memory of the
    player's own information, so it runs in the env, never on a stored batch.

    Args:
        bank: the env's polygon bank (its free-space masks); ``None``: the env it is appended to.
        agents: the players it remembers for.
    """

    def __init__(self, bank: PolygonBank | None = None, agents=("pursuer",)):
        self.agents = tuple(agents)
        super().__init__(
            in_keys=["polygon_index", *[(a, "contaminated") for a in self.agents]],
            out_keys=[(a, "explored") for a in self.agents],
        )
        self._bank = bank

    def _free(self) -> np.ndarray:
        if self._bank is None:
            if self.parent is None:
                raise ValueError(
                    "RoundMemory reads the free space of the env it is appended to; outside an env, pass bank= "
                    "(the env's base_env.bank)."
                )
            self._bank = self.parent.base_env.bank
        return self._bank.free

    def _update(self, td: TensorDictBase, previous: TensorDictBase | None, fresh: np.ndarray | None) -> TensorDictBase:
        """Write ``(agent, "explored")`` into ``td``: the previous step's (``fresh`` rows: empty)
        updated with ``td``'s region."""
        free = self._free()
        index = td.get("polygon_index").reshape(-1).cpu().numpy()
        for agent in self.agents:
            region_t = td.get((agent, "contaminated"))
            regions = region_t.reshape(-1, *region_t.shape[-2:]).cpu().numpy().view(np.uint64)
            before = None if previous is None else previous.get((agent, "explored"), None)
            if before is None or before.shape != region_t.shape:
                explored = np.zeros_like(regions)
                rows = np.arange(len(index))
            else:
                explored = before.reshape(regions.shape).cpu().numpy().view(np.uint64).copy()
                rows = np.arange(len(index)) if fresh is None else np.flatnonzero(fresh)
                if fresh is not None:  # rows not reset keep their memory as it is: their state did not move
                    explored[rows] = 0
            for b in rows:
                update_explored(explored[b], regions[b], free[index[b]])
            td.set(
                (agent, "explored"),
                torch.from_numpy(explored.view(np.int64)).reshape(region_t.shape).to(region_t.device),
            )
        return td

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._update(next_tensordict, tensordict, None)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        fresh = tensordict_reset.get("is_init").reshape(-1).cpu().numpy()
        return self._update(tensordict_reset, tensordict, fresh)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "RoundMemory remembers across an episode's steps, so it runs in an env (append it), not on a batch."
        )

    def transform_observation_spec(self, observation_spec):
        for agent in self.agents:
            group = observation_spec[agent]
            group["explored"] = group["contaminated"].clone()
        return observation_spec


class ViewpointInputs(_CompactStateTransform):
    """``(agent, "viewpoints")`` float32 ``[B, M, 8]``: the ``M`` viewpoints of the map that clear
    most of the player's contaminated region C per move, best first.

    A viewpoint k (:class:`~pebs.world.viewpoints.ViewpointCache`: reflex corners inset and
    triangle centroids) reached in ``t_k = max(1, ceil(d_k / v))`` moves (``d_k``: geodesic
    distance from the own position, ``v``: ``env.step_length``) clears ``|C & V_k|`` pixels,
    V_k what it surely sees: the planner pursuer's first screen, without its lookahead or its
    memory of what this round cleared. Per viewpoint kept, the columns of
    :data:`VIEWPOINT_FEATURES`: the point ``decision_moves * v`` along the (inset) shortest path
    towards it (where one decision's target would walk), the viewpoint itself, ``|C & V_k|`` and
    ``|C & V_k| / t_k`` as shares of W's free pixels, ``d_k``, and 1; rows past the viewpoints
    that clear anything are zeros. The observation's own position (float32) is the start.

    ``round_memory``: it also reads ``(agent, "explored")`` (:class:`RoundMemory`, appended
    before it) and adds the columns of :data:`ROUND_FEATURES`: ``|C & V_k|`` outside the
    explored pixels (never cleared this round), and the planner's value per move, those plus
    ``recontaminated_weight`` times the rest, over ``t_k``. The viewpoints are then ordered as
    the planner chooses: those that clear a never-cleared pixel first, each group by that value.

    Args:
        bank, env_config: the env's polygon bank and config (``step_length``, ``window_halo_px``);
            ``None``: the env this transform is appended to (its ``base_env``).
        n_viewpoints: M, the viewpoints kept (count).
        decision_moves: moves one decision walks (the action repeat it was trained with).
        inset_px: how far into W the reflex-corner viewpoints sit (pixels; the planner's default).
        agents: the players it describes.
        round_memory: also describe the views against the round's explored pixels (see above).
        recontaminated_weight: the value of a pixel cleared earlier in the round (the planner's, 0.1).
    """

    out_name = "viewpoints"

    def __init__(
        self,
        bank: PolygonBank | None = None,
        env_config=None,
        n_viewpoints: int = 8,
        decision_moves: int = 1,
        inset_px: float = 1.0,
        agents=("pursuer",),
        round_memory: bool = False,
        recontaminated_weight: float = 0.1,
    ):
        if n_viewpoints < 1 or decision_moves < 1:
            raise ValueError(f"n_viewpoints={n_viewpoints} and decision_moves={decision_moves} must be at least 1")
        super().__init__(
            agents, ("observation", "contaminated", "explored") if round_memory else ("observation", "contaminated")
        )
        self.round_memory = bool(round_memory)
        self.recontaminated_weight = float(recontaminated_weight)
        self.features = VIEWPOINT_FEATURES + ROUND_FEATURES if round_memory else VIEWPOINT_FEATURES
        self._bank, self._env_config = bank, env_config
        self.n_viewpoints = int(n_viewpoints)
        self.decision_moves = int(decision_moves)
        self.inset_px = float(inset_px)
        self._viewpoints: ViewpointCache | None = None
        self._last: dict[str, tuple] = {}  # per agent: the last rows' inputs and features (a row that did not move)

    def _setup(self) -> None:
        if self._viewpoints is not None:
            return
        if self._bank is None:
            if self.parent is None:
                raise ValueError(
                    "ViewpointInputs reads the map of the env it is appended to; outside an env, pass "
                    "bank= and env_config= (the env's base_env.bank and base_env.config)."
                )
            base = self.parent.base_env
            self._bank, self._env_config = base.bank, base.config
        self.step_length = float(self._env_config.step_length)
        self._polygons = PolygonCache.for_bank(self._bank)
        self._viewpoints = ViewpointCache(self._bank, self.inset_px, float(self._env_config.window_halo_px))
        self._free_pixels: dict[int, int] = {}

    def describe(
        self, index: int, own: np.ndarray, region: np.ndarray, explored: np.ndarray | None = None
    ) -> np.ndarray:
        """``(M, F)`` float64: the features of one state (polygon ``index``, own position ``(2,)``,
        bit-packed region ``(R, W)`` uint64, and with ``round_memory`` the explored pixels, same layout)."""
        self._setup()
        polygon = self._polygons.get(index)
        views = self._viewpoints.get(index, polygon)
        free = self._free_pixels.get(index)
        if free is None:
            free = self._free_pixels[index] = int(region_gain(self._bank.free[index], self._bank.free[index]))
        query = polygon.paths.distance_field(own).query(views.prepared)
        distances = query.distances
        clears = region_gains(region, views.masks).astype(np.float64) / free
        moves = moves_to_each(distances, self.step_length)
        rate = clears / moves
        if self.round_memory:
            fresh = region_gains(region & ~explored, views.masks).astype(np.float64) / free
            value = (fresh + self.recontaminated_weight * (clears - fresh)) / moves
            order = np.lexsort((-value, fresh <= 0))  # the planner's choice: never-cleared pixels first
        else:
            order = np.argsort(-rate, kind="stable")
        order = order[: self.n_viewpoints]
        order = order[clears[order] > 0]
        out = np.zeros((self.n_viewpoints, len(self.features)))
        for slot, (k, path) in enumerate(zip(order, query.paths(order))):
            step = point_along_path(polygon.inset_path(path), self.decision_moves * self.step_length)
            out[slot, : len(VIEWPOINT_FEATURES)] = (*step, *views.points[k], clears[k], distances[k], rate[k], 1.0)
            if self.round_memory:
                out[slot, len(VIEWPOINT_FEATURES) :] = (fresh[k], value[k])
        return out

    def compute(self, td: TensorDictBase, agent: str) -> torch.Tensor:
        index = td.get("polygon_index")
        observation = td.get((agent, "observation"))
        batch_shape = index.shape
        flat_index = index.reshape(-1).cpu().numpy()
        own = observation[..., 0:2].reshape(-1, 2).detach().cpu().numpy()
        region = td.get((agent, "contaminated"))
        regions = region.reshape(-1, *region.shape[-2:]).cpu().numpy().view(np.uint64)
        if self.round_memory:
            explored = td.get((agent, "explored")).reshape(regions.shape).cpu().numpy().view(np.uint64)
        else:
            explored = np.zeros((len(flat_index), 0, 0), dtype=np.uint64)  # nothing to compare
        out = np.empty((len(flat_index), self.n_viewpoints, len(self.features)), dtype=np.float32)
        last = self._last.get(agent)
        for b in range(len(flat_index)):
            if (
                last is not None
                and b < len(last[0])
                and last[0][b] == flat_index[b]
                and np.array_equal(last[1][b], own[b])
                and np.array_equal(last[2][b], regions[b])
                and np.array_equal(last[3][b], explored[b])
            ):
                out[b] = last[4][b]  # the same state as last time (a partial reset's other rows)
            else:
                memory = explored[b] if self.round_memory else None
                out[b] = self.describe(int(flat_index[b]), own[b].astype(np.float64), regions[b], memory)
        self._last[agent] = (flat_index.copy(), own.copy(), regions.copy(), explored.copy(), out.copy())
        shape = (*batch_shape, self.n_viewpoints, len(self.features))
        return torch.from_numpy(out).reshape(shape).to(observation.device)

    def transform_observation_spec(self, observation_spec):
        for agent in self.agents:
            group = observation_spec[agent]
            group[self.out_name] = Unbounded(
                shape=(*group.shape, self.n_viewpoints, len(self.features)),
                dtype=torch.float32,
                device=group.device,
            )
        return observation_spec
