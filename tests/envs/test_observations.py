"""The baselines' inputs from the compact state: exact lidar ranges, points sampled in C."""

import math

import numpy as np
import pytest
import shapely
import torch

from pebs.envs import make_env
from pebs.envs.observations import (
    ROUND_FEATURES,
    VIEWPOINT_FEATURES,
    LidarRanges,
    RegionPoints,
    RoundMemory,
    ViewpointInputs,
    lidar_ranges,
    sample_region_points,
)
from pebs.envs.transforms import unpack_bits_torch
from pebs.world.geometry import polygon_vertices
from pebs.world.polygons import random_polygon
from pebs.world.raster import unpack_bits


def lidar_reference(vertices: np.ndarray, point: np.ndarray, n_rays: int) -> np.ndarray:
    """Float64 ray-segment intersection against every edge, in plain numpy."""
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    out = np.empty(n_rays)
    for k in range(n_rays):
        d = np.array([math.cos(2 * math.pi * k / n_rays), math.sin(2 * math.pi * k / n_rays)])
        e = b - a
        w = a - point
        denom = d[0] * e[:, 1] - d[1] * e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
            s = (w[:, 0] * d[1] - w[:, 1] * d[0]) / denom
        hit = (denom != 0) & (t >= 0) & (s >= 0) & (s <= 1)
        out[k] = t[hit].min()
    return out


@pytest.mark.parametrize("seed", range(6))
def test_lidar_ranges_equal_the_float64_reference_on_random_polygons(seed):
    polygon = random_polygon(30, 10, seed=seed)
    vertices = polygon_vertices(polygon)
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = polygon.bounds
    points = rng.uniform([minx, miny], [maxx, maxy], size=(400, 2))
    points = points[shapely.contains_xy(polygon, points[:, 0], points[:, 1])][:60]
    ranges = lidar_ranges(polygon, points, 32)
    assert ranges.shape == (len(points), 32) and ranges.dtype == np.float64
    for point, row in zip(points, ranges):
        np.testing.assert_allclose(row, lidar_reference(vertices, point, 32), rtol=0, atol=1e-12)
    # the end of every ray lies on the boundary, and the segment to it inside W
    angles = 2 * np.pi * np.arange(32) / 32
    ends = points[:, None, :] + ranges[..., None] * np.stack([np.cos(angles), np.sin(angles)], -1)
    assert np.abs(shapely.distance(polygon.exterior, shapely.points(ends.reshape(-1, 2)))).max() < 1e-12
    assert np.all(ranges > 0)


@pytest.mark.parametrize("seed", range(4))
def test_lidar_rays_through_a_vertex_meet_the_boundary_by_it(seed):
    """A ray aimed exactly at a vertex: rounding can put it just outside both edges there,
    which once read inf and made a policy's action NaN (sac_mlp_lidar, seed 0, epoch 10)."""
    polygon = random_polygon(20, 5, seed=seed)
    rng = np.random.default_rng(seed)
    n_rays = 32
    points, reach = [], []
    for vertex in polygon_vertices(polygon):
        for k in range(n_rays):
            angle = 2 * math.pi * k / n_rays
            r = rng.uniform(0.01, 0.3)
            point = vertex - r * np.array([math.cos(angle), math.sin(angle)])
            if polygon.contains(shapely.Point(point)):
                points.append(point)
                reach.append((k, r))
    ranges = lidar_ranges(polygon, np.array(points), n_rays)
    assert np.isfinite(ranges).all()
    for row, (k, r) in zip(ranges, reach):
        assert row[k] <= r + 1e-9  # the ray meets the boundary at the vertex or before it


@pytest.mark.parametrize("seed", range(4))
def test_lidar_from_a_rounding_error_outside_the_wall_reads_as_from_inside(seed):
    """A player that walked to within ~6e-8 of a wall is observed (float32) just outside W;
    that once read inf (sac_mlp_lidar seed 0's evaluation at epoch 10: 1.7e-8 outside)."""
    polygon = random_polygon(30, 10, seed=seed)
    vertices = polygon_vertices(polygon)
    rng = np.random.default_rng(seed)
    nxt = np.roll(vertices, -1, axis=0)
    edge = nxt - vertices
    normal = np.stack([edge[:, 1], -edge[:, 0]], 1) / np.hypot(*edge.T)[:, None]  # outward on a CCW ring
    where = rng.uniform(0.2, 0.8, size=len(vertices))[:, None]
    on_wall = vertices + where * edge
    inside, outside = on_wall - 1e-8 * normal, on_wall + 2e-8 * normal
    assert shapely.contains_xy(polygon, *inside.T).all() and not shapely.contains_xy(polygon, *outside.T).any()
    from_inside, from_outside = lidar_ranges(polygon, inside, 32), lidar_ranges(polygon, outside, 32)
    assert np.isfinite(from_outside).all() and (from_outside >= 0).all()
    # a ray within a few degrees of the wall's line runs beside it for a while on either side:
    # the two readings differ there by more than the rounding error, as they would from inside
    angles = 2 * np.pi * np.arange(32) / 32
    rays = np.stack([np.cos(angles), np.sin(angles)], 1)
    steep = np.abs(rays @ normal.T).T > 0.05
    np.testing.assert_allclose(from_outside[steep], from_inside[steep], rtol=0, atol=1e-6)


def test_lidar_in_a_square_from_its_centre():
    square = shapely.Polygon([(0.1, 0.1), (0.9, 0.1), (0.9, 0.9), (0.1, 0.9)])
    ranges = lidar_ranges(square, np.array([[0.5, 0.5]]), 8)[0]
    np.testing.assert_allclose(ranges, [0.4, 0.4 * math.sqrt(2)] * 4, atol=1e-12)


def test_sampled_points_lie_in_a_pixel_of_the_region_and_repeat_per_seed():
    env = make_env(batch_size=6, pool_size=3, resolution=64, n_vertices=20, n_reflex=5, seed=2)
    td = env.reset()
    for _ in range(5):  # let the regions grow, differ and collapse
        for agent in ("pursuer", "evader"):
            td[agent, "action"] = torch.rand(6, 2) * 2 - 1
        td = env.step(td)["next"]
    region = td["pursuer", "contaminated"]
    points = sample_region_points(region, 500, torch.Generator().manual_seed(0))
    assert points.shape == (6, 500, 2) and points.dtype == torch.float32
    mask = unpack_bits_torch(region, 64)
    column = (points[..., 0] * 64).long().clamp(0, 63)
    row = (points[..., 1] * 64).long().clamp(0, 63)
    assert mask[torch.arange(6)[:, None], row, column].all()
    # every set pixel is drawn with the same chance: a region's pixels all show up
    for b in range(6):
        assert len(set((row[b] * 64 + column[b]).tolist())) >= min(int(mask[b].sum()), 500) * 0.5
    again = sample_region_points(region, 500, torch.Generator().manual_seed(0))
    assert torch.equal(points, again)


def test_a_revealed_disk_is_where_the_points_fall():
    bits = np.zeros((1, 64, 1), dtype=np.uint64)
    bits[0, 30, 0] = np.uint64(0b111 << 20)  # three pixels of row 30
    region = torch.from_numpy(bits.view(np.int64))
    points = sample_region_points(region, 64, torch.Generator().manual_seed(1))
    assert torch.all((points[..., 1] >= 30 / 64) & (points[..., 1] < 31 / 64))
    assert torch.all((points[..., 0] >= 20 / 64) & (points[..., 0] < 23 / 64))
    assert unpack_bits(bits[0], 64).sum() == 3


def test_transforms_fill_a_stored_batch_root_and_next():
    env = make_env(batch_size=4, pool_size=2, resolution=64, n_vertices=20, n_reflex=5, seed=0)
    td = env.rand_step(env.reset())
    stored = td.select(
        "polygon_index",
        ("pursuer", "observation"),
        ("pursuer", "contaminated"),
        ("next", "polygon_index"),
        ("next", "pursuer", "observation"),
        ("next", "pursuer", "contaminated"),
    )
    LidarRanges(env.base_env.bank, 16, agents=("pursuer",))(stored)
    RegionPoints(64, 8, seed=0, agents=("pursuer",))(stored)
    assert stored["pursuer", "lidar"].shape == (4, 16) and stored["next", "pursuer", "lidar"].shape == (4, 16)
    assert stored["next", "pursuer", "region_points"].shape == (4, 8, 2)
    own = stored["pursuer", "observation"][:, :2].double().numpy()
    for b in range(4):
        polygon = env.base_env.bank.polygons[int(stored["polygon_index"][b])]
        np.testing.assert_allclose(
            stored["pursuer", "lidar"][b].numpy(), lidar_ranges(polygon, own[b : b + 1], 16)[0], rtol=1e-6
        )


def _viewpoint_rollout(steps, seed=0, round_memory=False):
    """An 8-env batch with :class:`ViewpointInputs` appended (``round_memory``: after a
    :class:`RoundMemory`), rolled ``steps`` steps with random targets and partial resets;
    yields each step's tensordict before its actions."""
    env = make_env(batch_size=8, pool_size=4, resolution=64, n_vertices=24, n_reflex=8, seed=seed, max_steps=12)
    if round_memory:
        env.append_transform(RoundMemory())
    env.append_transform(ViewpointInputs(n_viewpoints=6, decision_moves=6, round_memory=round_memory))
    rng = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(steps):
        yield env, td
        for agent in ("pursuer", "evader"):
            td[agent, "action"] = torch.rand(8, 2, generator=rng) * 2 - 1
        td = env.step_and_maybe_reset(td)[1]


def test_viewpoint_inputs_are_the_planner_s_viewpoints_scored_as_the_docstring_says():
    """Each kept row: a viewpoint of the planner's set, the pixels of C it surely sees as a share
    of W (counted on unpacked masks), its geodesic distance, that share per move, best first;
    the step is one decision (6 v) along the inset shortest path to it; zeros after the last
    viewpoint that clears anything."""
    from pebs.baselines.planner import PlannerPursuer
    from pebs.world.geodesic import point_along_path
    from pebs.world.navigation import PolygonCache

    checked = 0
    for env, td in _viewpoint_rollout(10):
        bank, config = env.base_env.bank, env.base_env.config
        planner = PlannerPursuer("pursuer", bank, config)
        v = config.step_length
        features = td["pursuer", "viewpoints"].numpy()
        assert features.shape == (8, 6, len(VIEWPOINT_FEATURES))
        for b in range(8):
            index = int(td["polygon_index"][b])
            polygon = PolygonCache.for_bank(bank).get(index)
            views = planner.viewpoints(index, polygon)
            own = td["pursuer", "observation"][b, :2].numpy().astype(np.float64)
            region = unpack_bits(td["pursuer", "contaminated"][b].numpy().view(np.uint64), 64)
            free = unpack_bits(bank.free[index], 64)
            masks = [unpack_bits(m, 64) for m in views.masks]
            clears = np.array([(region & m).sum() for m in masks]) / free.sum()
            field = polygon.paths.distance_field(own)
            distance = field(views.points)
            rate = clears / np.maximum(1, np.ceil(distance / v - 1e-9))
            kept = features[b][features[b][:, 7] == 1.0]
            assert len(kept) == min(6, int((clears > 0).sum()))
            assert np.all(features[b][len(kept) :] == 0.0)
            assert np.all(np.diff(kept[:, 6]) <= 1e-7)  # best first
            for row in kept:
                k = int(np.argmin(np.hypot(*(views.points - row[2:4]).T)))
                np.testing.assert_allclose(row[2:4], views.points[k], atol=1e-6)
                np.testing.assert_allclose(row[4:7], (clears[k], distance[k], rate[k]), rtol=1e-6, atol=1e-7)
                step = point_along_path(polygon.inset_path(field.path_to(views.points[k])), 6 * v)
                np.testing.assert_allclose(row[0:2], step, atol=1e-6)
            # the viewpoints it keeps are the best by rate (ties aside)
            if len(kept):
                assert kept[-1, 6] >= np.sort(rate)[::-1][len(kept) - 1] - 1e-7
            checked += len(kept)
    assert checked > 200


def test_viewpoint_inputs_reused_for_unchanged_rows_equal_a_fresh_computation():
    """The transform reuses a row's features while its state is unchanged (a partial reset's
    other rows): over a rollout with resets, what it wrote at the root and in "next" is what a
    fresh transform computes from the same compact state, and the env's specs hold."""
    from torchrl.envs.utils import check_env_specs

    fresh = ViewpointInputs(n_viewpoints=6, decision_moves=6)
    for env, td in _viewpoint_rollout(30, seed=1):
        fresh._bank, fresh._env_config = env.base_env.bank, env.base_env.config
        again = fresh.fill(td.select("polygon_index", ("pursuer", "observation"), ("pursuer", "contaminated")).clone())
        torch.testing.assert_close(again["pursuer", "viewpoints"], td["pursuer", "viewpoints"], rtol=0, atol=0)
    check_env_specs(env)


def test_viewpoint_inputs_need_a_viewpoint_a_move_and_a_map():
    with pytest.raises(ValueError, match="n_viewpoints=0 and decision_moves=1 must be at least 1"):
        ViewpointInputs(n_viewpoints=0)
    td = next(_viewpoint_rollout(1))[1]
    with pytest.raises(ValueError, match="outside an env, pass bank= and env_config="):
        ViewpointInputs().fill(td.select("polygon_index", ("pursuer", "observation"), ("pursuer", "contaminated")))


def test_round_memory_is_the_planner_s_update_over_each_episode_s_steps():
    """(pursuer, "explored") over a rollout with partial resets: empty at each episode's first
    observation, then what was not contaminated at each step, started again from what is not
    contaminated now once nothing of C is left outside it (counted here on unpacked masks)."""
    from torchrl.envs.utils import check_env_specs

    expected = [None] * 8
    rounds = grown = 0
    for env, td in _viewpoint_rollout(40, seed=2, round_memory=True):
        bank = env.base_env.bank
        for b in range(8):
            free = unpack_bits(bank.free[int(td["polygon_index"][b])], 64)
            region = unpack_bits(td["pursuer", "contaminated"][b].numpy().view(np.uint64), 64)
            if bool(td["is_init"][b]):
                expected[b] = np.zeros_like(free)
            expected[b] = expected[b] | (free & ~region)
            if not (region & ~expected[b]).any():
                expected[b], rounds = free & ~region, rounds + 1
            written = unpack_bits(td["pursuer", "explored"][b].numpy().view(np.uint64), 64)
            np.testing.assert_array_equal(written, expected[b])
            grown += int(not bool(td["is_init"][b]))
    assert grown > 200
    check_env_specs(env)


def test_viewpoint_inputs_with_round_memory_order_the_views_as_the_planner_chooses():
    """round_memory: two more columns, the pixels of C a view clears outside the explored ones
    (a share of W) and (those + 0.1 x the rest) per move; views that clear a never-cleared pixel
    first, each group by that value; the first eight columns as without it."""
    from pebs.world.navigation import PolygonCache
    from pebs.world.viewpoints import ViewpointCache

    checked = 0
    for env, td in _viewpoint_rollout(12, seed=3, round_memory=True):
        bank, config = env.base_env.bank, env.base_env.config
        views_cache = ViewpointCache(bank, 1.0, float(config.window_halo_px))
        features = td["pursuer", "viewpoints"].numpy()
        assert features.shape == (8, 6, len(VIEWPOINT_FEATURES) + len(ROUND_FEATURES))
        for b in range(8):
            index = int(td["polygon_index"][b])
            polygon = PolygonCache.for_bank(bank).get(index)
            views = views_cache.get(index, polygon)
            own = td["pursuer", "observation"][b, :2].numpy().astype(np.float64)
            region = unpack_bits(td["pursuer", "contaminated"][b].numpy().view(np.uint64), 64)
            explored = unpack_bits(td["pursuer", "explored"][b].numpy().view(np.uint64), 64)
            free = unpack_bits(bank.free[index], 64).sum()
            masks = [unpack_bits(m, 64) for m in views.masks]
            clears = np.array([(region & m).sum() for m in masks]) / free
            fresh = np.array([(region & ~explored & m).sum() for m in masks]) / free
            moves = np.maximum(1, np.ceil(polygon.paths.distance_field(own)(views.points) / config.step_length - 1e-9))
            value = (fresh + 0.1 * (clears - fresh)) / moves
            kept = features[b][features[b][:, 7] == 1.0]
            assert len(kept) == min(6, int((clears > 0).sum()))
            ks = [int(np.argmin(np.hypot(*(views.points - row[2:4]).T))) for row in kept]
            np.testing.assert_allclose(
                kept[:, 8:], np.stack([fresh[ks], value[ks]], 1).reshape(-1, 2), rtol=1e-6, atol=1e-7
            )
            key = [(-int(fresh[k] > 0), -value[k]) for k in ks]
            assert all(key[i] <= (key[i + 1][0], key[i + 1][1] + 1e-7) for i in range(len(key) - 1))
            checked += len(kept)
    assert checked > 100


def test_round_memory_runs_in_an_env_only():
    td = next(_viewpoint_rollout(1))[1]
    with pytest.raises(RuntimeError, match="RoundMemory remembers across an episode's steps, so it runs in an env"):
        RoundMemory()(td)
