"""The compiled raster kernels against float64 references (SPEC §1 pixel convention)."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from pebs.world import geometry, raster
from pebs.world.polygons import random_polygon

# Hand-drawn polygons in the unit square (CCW): a comb, an L, a spiral-ish corridor.
COMB = np.array(
    [
        [0.05, 0.05],
        [0.95, 0.05],
        [0.95, 0.95],
        [0.8, 0.95],
        [0.8, 0.3],
        [0.65, 0.3],
        [0.65, 0.95],
        [0.5, 0.95],
        [0.5, 0.3],
        [0.35, 0.3],
        [0.35, 0.95],
        [0.2, 0.95],
        [0.2, 0.3],
        [0.05, 0.3],
    ]
)
ELL = np.array([[0.1, 0.1], [0.9, 0.1], [0.9, 0.4], [0.4, 0.4], [0.4, 0.9], [0.1, 0.9]])
SPIRAL = np.array(
    [
        [0.05, 0.05],
        [0.95, 0.05],
        [0.95, 0.95],
        [0.25, 0.95],
        [0.25, 0.45],
        [0.6, 0.45],
        [0.6, 0.6],
        [0.4, 0.6],
        [0.4, 0.8],
        [0.8, 0.8],
        [0.8, 0.25],
        [0.05, 0.25],
    ]
)
HAND_DRAWN = {"comb": COMB, "ell": ELL, "spiral": SPIRAL}


def random_inside(vertices, rng, n):
    points = []
    while len(points) < n:
        q = rng.uniform(0, 1, 2)
        if geometry.point_in_polygon(vertices, q[0], q[1]):
            points.append(q)
    return points


def test_pixel_centres_follow_the_convention():
    c = geometry.pixel_centres(4)
    assert c[0, 0].tolist() == [0.125, 0.125]
    assert c[0, 3].tolist() == [0.875, 0.125]  # column j follows x
    assert c[3, 0].tolist() == [0.125, 0.875]  # row i follows y


@pytest.mark.parametrize("resolution", [64, 100, 128])
def test_pack_unpack_round_trip(resolution):
    mask = np.random.default_rng(resolution).random((3, resolution, resolution)) < 0.5
    bits = raster.pack_bits(mask)
    assert bits.shape == (3, resolution, raster.n_words(resolution))
    assert (raster.unpack_bits(bits, resolution) == mask).all()
    # column j is bit j % 64 of word j // 64
    one = np.zeros((resolution, resolution), bool)
    one[2, 70 % resolution] = True
    j = 70 % resolution
    assert raster.pack_bits(one)[2, j // 64] == np.uint64(1) << np.uint64(j % 64)


@pytest.mark.parametrize("name", sorted(HAND_DRAWN))
def test_free_bits_match_shapely(name):
    vertices = HAND_DRAWN[name]
    for resolution in (64, 128):
        fast = raster.unpack_bits(raster.free_bits_kernel(vertices, resolution), resolution)
        assert (fast == geometry.free_mask(vertices, resolution)).all()


@pytest.mark.parametrize("name", sorted(HAND_DRAWN))
def test_visibility_matches_float64_reference_hand_drawn(name):
    vertices = HAND_DRAWN[name]
    rng = np.random.default_rng(1)
    for point in random_inside(vertices, rng, 6):
        fast = raster.visibility_mask(vertices, point, 128)
        reference = geometry.visibility_mask_reference(vertices, point, 128)
        assert (fast == reference).all(), f"{(fast != reference).sum()} pixels differ at {point}"


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), n_reflex=st.integers(5, 20), resolution=st.sampled_from([64, 128]))
def test_visibility_matches_float64_reference_random(seed, n_reflex, resolution):
    vertices = geometry.polygon_vertices(random_polygon(40, n_reflex, seed=seed))
    rng = np.random.default_rng(seed)
    for point in random_inside(vertices, rng, 2):
        fast = raster.visibility_mask(vertices, point, resolution)
        reference = geometry.visibility_mask_reference(vertices, point, resolution)
        assert (fast == reference).all()


def test_visibility_is_symmetric_between_pixel_centres():
    vertices = SPIRAL
    free = geometry.free_mask(vertices, 64)
    centres = geometry.pixel_centres(64)
    cells = list(zip(*np.nonzero(free)))
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = cells[rng.integers(len(cells))]
        vis_a = raster.visibility_mask(vertices, centres[a], 64)
        for b in zip(*np.nonzero(vis_a)):
            if rng.random() < 0.05:
                assert raster.visibility_mask(vertices, centres[b], 64)[a]


def test_segment_in_polygon_and_wall_hits():
    assert geometry.line_of_sight(ELL, 0.2, 0.2, 0.8, 0.2)
    assert not geometry.line_of_sight(ELL, 0.8, 0.3, 0.3, 0.8)  # across the reflex corner
    assert geometry.line_of_sight(ELL, 0.3, 0.8, 0.3, 0.2)
    # grazing the reflex vertex (0.4, 0.4) from inside is still sight (closed segment in closed W)
    assert geometry.line_of_sight(ELL, 0.2, 0.6, 0.6, 0.2)
    t = geometry.first_wall_hit(ELL, 0.2, 0.2, 0.2, -0.2)
    assert t == pytest.approx(0.25)
    assert geometry.first_wall_hit(ELL, 0.2, 0.2, 0.3, 0.3) == 2.0


def test_passable_links_never_cross_walls():
    # a wall thinner than a pixel: pixels on both sides are free, but no link crosses it
    thin = shapely.Polygon(
        [(0.05, 0.05), (0.95, 0.05), (0.95, 0.95), (0.505, 0.95), (0.505, 0.3), (0.5, 0.3), (0.5, 0.95), (0.05, 0.95)]
    )
    vertices = geometry.polygon_vertices(thin)
    free = raster.free_bits_kernel(vertices, 64)
    passable = raster.passable_bits_kernel(vertices, free, 64)
    east = raster.unpack_bits(passable[0], 64)
    row = int(0.7 * 64)
    column_left_of_wall = int(0.5 * 64) - 1  # centre 0.4921875 < 0.5, its east neighbour > 0.505
    assert not east[row, column_left_of_wall]
    region = np.zeros_like(free)
    region[row, column_left_of_wall >> 6] |= np.uint64(1) << np.uint64(column_left_of_wall & 63)
    raster.grow_bits(region, passable, free, 6, np.zeros((64, 1), np.uint64), 64)
    grown = raster.unpack_bits(region, 64)
    assert grown[row, column_left_of_wall - 3]
    assert not grown[:, column_left_of_wall + 1 :].any()  # nothing leaked through the wall


def test_growth_alternates_square_and_cross_steps():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * 0.9 + 0.05
    free = raster.free_bits_kernel(square, 64)
    passable = raster.passable_bits_kernel(square, free, 64)
    region = np.zeros_like(free)
    region[32, 0] |= np.uint64(1) << np.uint64(32)
    raster.grow_bits(region, passable, free, 2, np.zeros((64, 1), np.uint64), 64)
    grown = raster.unpack_bits(region, 64)
    rows, cols = np.nonzero(grown)
    di, dj = np.abs(rows - 32), np.abs(cols - 32)
    # one square + one cross step: |di|, |dj| <= 2 and |di| + |dj| <= 3, an octagon
    assert di.max() == 2 and dj.max() == 2 and (di + dj).max() == 3
    assert len(rows) == 25 - 4


@pytest.mark.parametrize("resolution", [65, 100, 128])
def test_two_word_growth_equals_generic_growth(resolution):
    """The specialised W = 2 growth kernel is bit-identical to the generic one."""
    rng = np.random.default_rng(resolution)
    w = raster.n_words(resolution)
    assert w == 2
    vertices = geometry.polygon_vertices(random_polygon(40, 15, seed=resolution))
    free = raster.free_bits_kernel(vertices, resolution)
    real_passable = raster.passable_bits_kernel(vertices, free, resolution)
    everywhere = raster.pack_bits(np.ones((resolution, resolution), bool))
    for trial in range(40):
        if trial % 2:  # arbitrary bits, also where no real passable mask has any
            passable = rng.integers(0, 2**63, size=(4, resolution, w), dtype=np.int64).view(np.uint64)
            passable |= rng.integers(0, 2**63, size=passable.shape, dtype=np.int64).view(np.uint64) << np.uint64(1)
            reach = everywhere  # links may touch any pixel
        else:
            passable = real_passable
            reach = free
        density = rng.choice([0.0005, 0.01, 0.3])
        region = raster.pack_bits(rng.random((resolution, resolution)) < density) & reach
        if trial % 4 >= 2:  # full rows (the shortcut that skips them) between partial ones
            full_rows = rng.random(resolution) < 0.5
            region[full_rows] = reach[full_rows]
        if trial % 5 == 0:  # a few extreme row ranges: the first and last row only, and empty
            region[:] = 0
            region[0, 0] = region[-1, 1] = np.uint64(trial + 1) if trial % 10 else np.uint64(0)
        for n_steps in (1, 2, 5):
            fast = region.copy()
            slow = region.copy()
            raster._grow_bits_w2(fast, passable, reach, n_steps, resolution)
            raster._grow_bits_generic(slow, passable, n_steps, np.zeros_like(slow), resolution)
            assert (fast == slow).all(), (trial, n_steps)


@pytest.mark.parametrize("resolution", [64, 100, 128])
def test_clip_to_hidden_equals_region_and_hidden_bits(resolution):
    """The region update's row-clipped hidden mask gives region & hidden_bits exactly."""
    rng = np.random.default_rng(resolution)
    for seed in range(4):
        vertices = geometry.polygon_vertices(random_polygon(40, 15, seed=seed))
        free = raster.free_bits_kernel(vertices, resolution)
        beyond = raster.beyond_y_ranges(vertices)
        y_lo, y_hi = vertices[:, 1].min(), vertices[:, 1].max()
        for point in random_inside(vertices, rng, 3):
            hidden = np.zeros_like(free)
            raster.hidden_bits(vertices, beyond, point[0], point[1], free, y_lo, y_hi, 1.0, hidden)
            for density in (0.0, 0.002, 0.3):
                mask = rng.random((resolution, resolution)) < density
                mask[: rng.integers(0, resolution)] = False  # regions spanning some rows only
                region = raster.pack_bits(mask) & free
                expected = region & hidden
                raster.clip_to_hidden(
                    region, vertices, beyond, point[0], point[1], free, y_lo, y_hi, 1.0, np.zeros_like(region)
                )
                assert (region == expected).all()


@pytest.mark.parametrize("n_vertices, n_reflex", [(12, 0), (40, 15), (70, 30)])
def test_beyond_ranges_hold_all_of_w_beyond_each_edge(n_vertices, n_reflex):
    """Every point of W strictly beyond an edge's line has its y in the edge's range; an
    empty range is an edge of the convex hull (a hull edge with a vertex beyond its line by
    a rounding error keeps a range)."""
    rng = np.random.default_rng(n_vertices)
    for seed in range(3):
        polygon = random_polygon(n_vertices, n_reflex, seed=seed)
        vertices = geometry.polygon_vertices(polygon)
        beyond = raster.beyond_y_ranges(vertices)
        points = np.concatenate([np.array(random_inside(vertices, rng, 3000)), vertices])
        hull = shapely.convex_hull(polygon)
        assert (beyond[:, 0] > beyond[:, 1]).any()
        for k in range(len(vertices)):
            a, b = vertices[k], vertices[(k + 1) % len(vertices)]
            side = (b[0] - a[0]) * (points[:, 1] - a[1]) - (b[1] - a[1]) * (points[:, 0] - a[0])
            far = points[side < 0.0]
            lo, hi = beyond[k]
            assert ((far[:, 1] >= lo) & (far[:, 1] <= hi)).all(), (seed, k)
            if lo > hi:
                assert hull.exterior.buffer(1e-12).covers(shapely.LineString([a, b])), (seed, k)


@pytest.mark.parametrize("resolution", [64, 128])
def test_hidden_mask_cut_to_beyond_ranges_equals_the_uncut_mask(resolution):
    """Cutting each shadow to the rows of W beyond its edge (the hot path) changes no free
    pixel of the hidden mask."""
    rng = np.random.default_rng(resolution + 1)
    for seed in range(6):
        vertices = geometry.polygon_vertices(random_polygon(40, 15, seed=seed))
        free = raster.free_bits_kernel(vertices, resolution)
        y_lo, y_hi = vertices[:, 1].min(), vertices[:, 1].max()
        uncut = np.tile([-np.inf, np.inf], (len(vertices), 1))
        for point in random_inside(vertices, rng, 4):
            cut_mask = np.zeros_like(free)
            uncut_mask = np.zeros_like(free)
            raster.hidden_bits(
                vertices, raster.beyond_y_ranges(vertices), point[0], point[1], free, y_lo, y_hi, 1.0, cut_mask
            )
            raster.hidden_bits(vertices, uncut, point[0], point[1], free, y_lo, y_hi, 1.0, uncut_mask)
            assert (cut_mask == uncut_mask).all(), seed
            assert cut_mask.any()


@pytest.mark.parametrize("closed", [False, True])
def test_simd_two_word_fill_equals_the_general_fill(closed):
    """The branch-free SIMD row loop for R = 128 sets the same bits as the general loop
    (reached here through a three-word mask), for random constraints of every kind."""
    rng = np.random.default_rng(int(closed))
    resolution = 128
    kinds = np.empty(4, dtype=np.int64)
    alphas = np.empty(4)
    betas = np.empty(4)
    spans = np.empty((2, resolution + 8), dtype=np.uint64)
    for trial in range(2000):
        kinds[:3] = rng.integers(0, 3, size=3)
        alphas[:3] = rng.uniform(-1.5, 2.5, size=3)
        betas[:3] = rng.uniform(-3.0, 3.0, size=3) * (rng.random(3) < 0.8)
        if trial % 7 == 0:  # interval ends exactly on pixel centres
            alphas[:3] = (rng.integers(-4, 132, size=3) + 0.5) / resolution
            betas[:3] = 0.0
        i0 = int(rng.integers(0, resolution))
        i1 = int(rng.integers(i0, resolution))
        two = np.zeros((resolution, 2), dtype=np.uint64)
        three = np.zeros((resolution, 3), dtype=np.uint64)
        raster._fill_convex(two, kinds, alphas, betas, spans, i0, i1, resolution, closed)
        raster._fill_convex(three, kinds, alphas, betas, spans, i0, i1, resolution, closed)
        assert (three[:, :2] == two).all() and not three[:, 2].any(), trial
