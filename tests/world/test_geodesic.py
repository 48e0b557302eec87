"""Tests of pebs.world.geodesic: triangulation, dual tree, geodesic distances and paths.

The geodesic reference is independent of the module under test: a brute-force visibility
graph over *all* polygon vertices and the query points, with sight decided by shapely
(``covers`` on a 1e-9 buffer of W, so that segments along walls count as inside), and
Dijkstra from scipy.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from pebs.world import geometry
from pebs.world.geodesic import PolygonPaths, path_length, point_along_path

# --------------------------------------------------------------------------------------
# Fixture polygons (CCW, inside the unit square)
# --------------------------------------------------------------------------------------

SQUARE = np.array([(0.1, 0.1), (0.9, 0.1), (0.9, 0.9), (0.1, 0.9)])
L_SHAPE = np.array([(0.1, 0.1), (0.9, 0.1), (0.9, 0.4), (0.4, 0.4), (0.4, 0.9), (0.1, 0.9)])
U_SHAPE = np.array([(0.1, 0.1), (0.9, 0.1), (0.9, 0.9), (0.7, 0.9), (0.7, 0.3), (0.3, 0.3), (0.3, 0.9), (0.1, 0.9)])
# A notch whose two upper reflex corners see each other only *through the exterior*: the
# shared line_of_sight predicate alone accepts that segment (both ends on the boundary).
V_NOTCH = np.array(
    [
        (0.1, 0.1),
        (0.5, 0.1),
        (0.9, 0.1),
        (0.9, 0.9),
        (0.6, 0.9),
        (0.6, 0.5),
        (0.5, 0.4),
        (0.4, 0.5),
        (0.4, 0.9),
        (0.1, 0.9),
    ]
)  # (0.5, 0.1) is a flat vertex
# Orthogonal comb: teeth up from a base whose reflex corners are all on y = 0.3, so that
# shortest paths run along walls and graze several reflex corners in a row.
COMB = np.array(
    [
        (0.05, 0.05),
        (0.95, 0.05),
        (0.95, 0.9),
        (0.85, 0.9),
        (0.85, 0.3),
        (0.7, 0.3),
        (0.7, 0.8),
        (0.6, 0.8),
        (0.6, 0.3),
        (0.45, 0.3),
        (0.45, 0.95),
        (0.35, 0.95),
        (0.35, 0.3),
        (0.2, 0.3),
        (0.2, 0.7),
        (0.05, 0.7),
    ]
)


def _spiral() -> np.ndarray:
    centre_line = shapely.LineString(
        [
            (0.1, 0.1),
            (0.9, 0.1),
            (0.9, 0.9),
            (0.1, 0.9),
            (0.1, 0.3),
            (0.7, 0.3),
            (0.7, 0.7),
            (0.3, 0.7),
            (0.3, 0.5),
            (0.5, 0.5),
        ]
    )
    poly = centre_line.buffer(0.04, cap_style="flat", join_style="mitre").simplify(0.0)
    return geometry.polygon_vertices(poly)


SPIRAL = _spiral()

HAND = {
    "square": SQUARE,
    "L": L_SHAPE,
    "U": U_SHAPE,
    "v_notch": V_NOTCH,
    "comb": COMB,
    "spiral": SPIRAL,
}


def star_polygon(n: int, seed: int) -> np.ndarray:
    """Random star-shaped polygon (always simple), n vertices, many reflex ones."""
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(0.3, 1.0, n)
    ang = np.cumsum(gaps) / gaps.sum() * 2 * np.pi + rng.uniform(0, 2 * np.pi)
    r = rng.uniform(0.08, 0.45, n)
    return np.c_[0.5 + r * np.cos(ang), 0.5 + r * np.sin(ang)]


def comb_polygon(n_teeth: int, seed: int) -> np.ndarray:
    """Random orthogonal comb: teeth of random widths and heights on a base at y = 0.25."""
    rng = np.random.default_rng(seed)
    m = 2 * n_teeth - 1
    widths = rng.uniform(0.5, 1.0, m)
    xs = 0.05 + 0.9 * np.concatenate([[0.0], np.cumsum(widths)]) / widths.sum()
    xs[-1] = 0.95
    base = 0.25
    pts = [(0.05, 0.05), (0.95, 0.05)]
    for idx in range(m - 1, -1, -1):
        y = rng.uniform(0.4, 0.95) if idx % 2 == 0 else base
        pts += [(xs[idx + 1], y), (xs[idx], y)]
    return np.asarray(pts)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def triangle_areas(tri: np.ndarray) -> np.ndarray:
    """Signed areas ``(T,)`` of triangles ``(T, 3, 2)`` (> 0: counter-clockwise)."""
    u = tri[:, 1] - tri[:, 0]
    w = tri[:, 2] - tri[:, 0]
    return 0.5 * (u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])


def sample_inside(vertices: np.ndarray, k: int, rng) -> np.ndarray:
    poly = shapely.Polygon(vertices)
    out = np.zeros((0, 2))
    while out.shape[0] < k:
        q = rng.uniform(0.0, 1.0, (4 * k, 2))
        out = np.concatenate([out, q[shapely.contains_xy(poly, q[:, 0], q[:, 1])]])
    return out[:k]


def sample_boundary(vertices: np.ndarray, k: int, rng) -> np.ndarray:
    """Points on edges (within float rounding) and a few exact vertices."""
    v = vertices.shape[0]
    e = rng.integers(0, v, k)
    t = rng.uniform(0.0, 1.0, k)
    pts = vertices[e] + t[:, None] * (np.roll(vertices, -1, axis=0)[e] - vertices[e])
    pts[: max(1, k // 3)] = vertices[rng.integers(0, v, max(1, k // 3))]
    return pts


def shapely_sees(vertices: np.ndarray, a: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Reference sight: the segment lies in W grown by 1e-9 (``(K,)`` bool)."""
    grown = shapely.Polygon(vertices).buffer(1e-9)
    shapely.prepare(grown)
    segs = np.stack([np.broadcast_to(a, points.shape), points], axis=1)
    return shapely.covers(grown, shapely.linestrings(segs))


def reference_distances(vertices: np.ndarray, a: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Dijkstra on the visibility graph over all polygon vertices and the query points."""
    nodes = np.concatenate([a[None], vertices, points])
    n = nodes.shape[0]
    i, j = np.triu_indices(n, 1)
    grown = shapely.Polygon(vertices).buffer(1e-9)
    shapely.prepare(grown)
    visible = shapely.covers(grown, shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1)))
    length = np.hypot(*(nodes[i] - nodes[j]).T)
    visible |= length == 0.0  # shapely does not cover degenerate segments
    # Sparse input keeps explicit zero weights (a dense one drops weights below 1e-8).
    w = scipy.sparse.csr_matrix((length[visible], (i[visible], j[visible])), shape=(n, n))
    dist = dijkstra(w, directed=False, indices=0)
    return dist[1 + vertices.shape[0] :]


def check_against_reference(vertices: np.ndarray, seed: int, k: int = 8) -> None:
    rng = np.random.default_rng(seed)
    paths = PolygonPaths(vertices)
    pts = np.concatenate([sample_inside(vertices, k, rng), sample_boundary(vertices, 4, rng)])
    for a in pts[[0, 1, k, k + 2]]:
        ref = reference_distances(vertices, a, pts)
        got = paths.geodesic_distances(a, pts)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-8)


def polyomino_polygon(seed: int, n: int = 8, cells: int = 25) -> np.ndarray | None:
    """Random simply connected union of grid cells: every coordinate on one grid, so many
    vertices are aligned (segments along walls, through several corners) and the outline
    keeps flat (collinear) vertices. None when the union has a hole."""
    rng = np.random.default_rng(seed)
    occ = {(n // 2, n // 2)}
    steps = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    while len(occ) < cells:
        c = sorted(occ)[rng.integers(len(occ))]
        d = steps[rng.integers(4)]
        nc = (c[0] + d[0], c[1] + d[1])
        if 0 <= nc[0] < n and 0 <= nc[1] < n:
            occ.add(nc)
    h = 0.9 / n
    union = shapely.union_all(
        [shapely.box(0.05 + i * h, 0.05 + j * h, 0.05 + (i + 1) * h, 0.05 + (j + 1) * h) for i, j in occ]
    )
    if not isinstance(union, shapely.Polygon) or len(union.interiors):
        return None
    return geometry.polygon_vertices(shapely.Polygon(union.exterior))


def all_polygons():
    polys = dict(HAND)
    for seed in range(3):
        polys[f"star{seed}"] = star_polygon(40, seed)
        polys[f"comb{seed}"] = comb_polygon(3 + 2 * seed, seed)
    polys["star100"] = star_polygon(100, 7)
    polys["polyomino"] = polyomino_polygon(1)
    return polys


POLYS = all_polygons()


# --------------------------------------------------------------------------------------
# Triangulation and dual tree
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["cdt", "earclip"])
@pytest.mark.parametrize("name", sorted(POLYS))
def test_triangles_tile_polygon(name, method):
    v = POLYS[name]
    paths = PolygonPaths(v, triangulation=method)
    poly = shapely.Polygon(v)
    tri = paths.triangles
    assert tri.shape == (v.shape[0] - 2, 3, 2)
    assert paths.triangle_vertex_ids.shape == (v.shape[0] - 2, 3)
    np.testing.assert_array_equal(tri, paths.vertices[paths.triangle_vertex_ids])
    area = triangle_areas(tri)
    assert np.all(area > 0.0)  # CCW and non-degenerate
    assert area.sum() == pytest.approx(poly.area, rel=1e-12)
    c = paths.centroids
    np.testing.assert_allclose(c, tri.mean(axis=1))
    assert np.all(shapely.contains_xy(poly, c[:, 0], c[:, 1]))
    union = shapely.union_all(shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1)))
    assert union.symmetric_difference(poly).area < 1e-12
    # Each triangle lies in W.
    assert np.all(shapely.covers(poly.buffer(1e-12), shapely.polygons(tri)))


@pytest.mark.parametrize("name", sorted(POLYS))
def test_dual_graph_is_tree(name):
    paths = PolygonPaths(POLYS[name])
    nb = paths.neighbours
    t = paths.n_triangles
    assert len(nb) == t
    assert sum(len(x) for x in nb) == 2 * (t - 1)
    for a, lst in enumerate(nb):
        assert len(set(lst)) == len(lst) <= 3
        for b in lst:
            assert a in nb[b]
            shared = set(paths.triangle_vertex_ids[a]) & set(paths.triangle_vertex_ids[b])
            assert len(shared) == 2
    seen = {0}
    stack = [0]
    while stack:
        for u in nb[stack.pop()]:
            if u not in seen:
                seen.add(u)
                stack.append(u)
    assert len(seen) == t  # connected with T-1 edges: a tree
    leaves = paths.leaves()
    assert leaves == [i for i in range(t) if len(nb[i]) == 1]
    assert len(leaves) >= 2
    root = leaves[0]
    parent, children = paths.root_tree(root)
    assert parent[root] == -1 and np.sum(parent == -1) == 1
    counts = paths.subtree_leaf_counts(root)
    assert counts[root] == len(leaves) - 1
    path = paths.tree_path(leaves[-1], root)
    assert path[0] == leaves[-1] and path[-1] == root
    assert all(b in nb[a] for a, b in zip(path[:-1], path[1:]))


@pytest.mark.parametrize("name", sorted(POLYS))
def test_locate(name):
    v = POLYS[name]
    paths = PolygonPaths(v)
    np.testing.assert_array_equal(paths.locate(paths.centroids), np.arange(paths.n_triangles))
    rng = np.random.default_rng(3)
    pts = np.concatenate([sample_inside(v, 50, rng), sample_boundary(v, 20, rng)])
    t = paths.locate(pts)
    tri_polys = shapely.polygons(np.concatenate([paths.triangles, paths.triangles[:, :1]], axis=1))
    assert np.all(shapely.distance(tri_polys[t], shapely.points(pts)) < 1e-12)
    # Points outside W go to the nearest triangle.
    out = rng.uniform(0.0, 1.0, (40, 2))
    t = paths.locate(out)
    d_all = shapely.distance(tri_polys[None, :], shapely.points(out)[:, None])
    np.testing.assert_allclose(d_all[np.arange(40), t], d_all.min(axis=1), atol=1e-12)


# --------------------------------------------------------------------------------------
# Geodesics
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(POLYS))
def test_geodesic_matches_reference(name):
    check_against_reference(POLYS[name], seed=11)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(5, 60))
def test_geodesic_matches_reference_random_star(seed, n):
    check_against_reference(star_polygon(n, seed), seed, k=6)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), teeth=st.integers(2, 9))
def test_geodesic_matches_reference_random_comb(seed, teeth):
    check_against_reference(comb_polygon(teeth, seed), seed, k=6)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_geodesic_matches_reference_random_polyomino(seed):
    v = polyomino_polygon(seed)
    if v is None:
        return
    paths = PolygonPaths(v)
    assert triangle_areas(paths.triangles).sum() == pytest.approx(shapely.Polygon(v).area, rel=1e-12)
    assert sum(len(x) for x in paths.neighbours) == 2 * (paths.n_triangles - 1)
    check_against_reference(v, seed, k=6)


def test_geodesic_on_generated_polygons():
    """The project's generator (pebs.world.polygons), 40 vertices, test-set reflex counts."""
    from pebs.world.polygons import random_polygon

    for seed, n_reflex in [(0, 15), (1, 18), (2, 20), (3, 5)]:
        polygon = random_polygon(40, n_reflex, seed)
        paths = PolygonPaths(polygon)
        v = paths.vertices
        assert paths.n_triangles == 38 and int(paths.reflex_mask.sum()) == n_reflex
        assert triangle_areas(paths.triangles).sum() == pytest.approx(polygon.area, rel=1e-12)
        check_against_reference(v, seed, k=6)
        if seed == 0:
            _check_paths(v, seed)


def _check_paths(v: np.ndarray, seed: int) -> None:
    paths = PolygonPaths(v)
    rng = np.random.default_rng(seed)
    pts = np.concatenate([sample_inside(v, 6, rng), sample_boundary(v, 3, rng)])
    dist = np.stack([paths.geodesic_distances(a, pts) for a in pts])  # (K, K)
    np.testing.assert_allclose(dist, dist.T, rtol=1e-9, atol=1e-12)  # symmetric
    np.testing.assert_allclose(np.diag(dist), 0.0, atol=1e-12)
    # Triangle inequality on all triples.
    assert np.all(dist[:, None, :] <= dist[:, :, None] + dist[None, :, :] + 1e-9)
    euclid = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    assert np.all(dist >= euclid - 1e-12)
    for i, a in enumerate(pts):
        vis = shapely_sees(v, a, pts)
        np.testing.assert_allclose(dist[i, vis], euclid[i, vis], rtol=1e-12, atol=1e-9)
        for j in range(0, len(pts), 2):
            path = paths.shortest_path(a, pts[j])
            assert path.ndim == 2 and path.shape[1] == 2 and path.shape[0] >= 2
            np.testing.assert_array_equal(path[0], a)
            np.testing.assert_array_equal(path[-1], pts[j])
            assert path_length(path) == pytest.approx(dist[i, j], rel=1e-9, abs=1e-12)
            assert paths.geodesic_distance(a, pts[j]) == pytest.approx(dist[i, j], abs=1e-12)
            if vis[j] and i < 6 and j < 6:  # two interior points in sight: straight
                assert path.shape[0] == 2
            # Every segment is a line of sight, for the shared predicate and for shapely
            # (the <= 1e-9 hops from a boundary point to its pushed-in copy aside);
            # every other bend is a reflex (or flat) vertex.
            for p, q in zip(path[:-1], path[1:]):
                assert shapely_sees(v, p, q[None])[0]
                if np.hypot(*(p - q)) > 1e-9:
                    assert geometry.line_of_sight(paths.vertices, p[0], p[1], q[0], q[1])
            for b in path[1:-1]:
                if min(np.hypot(*(b - path[0])), np.hypot(*(b - path[-1]))) <= 1e-9:
                    continue
                hit = np.nonzero(np.all(paths.vertices == b, axis=1))[0]
                assert hit.size == 1 and hit[0] in paths.graph_ids


@pytest.mark.parametrize("name", sorted(POLYS))
def test_path_properties(name):
    _check_paths(POLYS[name], seed=5)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(6, 50))
def test_path_properties_random(seed, n):
    _check_paths(star_polygon(n, seed), seed)


def test_notch_not_crossed_through_exterior():
    paths = PolygonPaths(V_NOTCH)
    a, b = np.array([0.3, 0.8]), np.array([0.7, 0.8])
    path = paths.shortest_path(a, b)
    expected = np.array([a, (0.4, 0.5), (0.5, 0.4), (0.6, 0.5), b])
    np.testing.assert_allclose(path, expected)
    assert paths.geodesic_distance(a, b) == pytest.approx(path_length(expected))
    # The two upper notch corners do not see each other.
    i, j = (np.nonzero(np.all(paths.graph_points == p, axis=1))[0][0] for p in [(0.6, 0.5), (0.4, 0.5)])
    assert not paths.graph_visible[i, j]


def test_grazing_aligned_reflex_corners():
    paths = PolygonPaths(COMB)
    a, b = np.array([0.1, 0.3]), np.array([0.9, 0.3])  # on the base line y = 0.3
    assert paths.geodesic_distance(a, b) == pytest.approx(0.8, abs=1e-12)
    a2, b2 = np.array([0.1, 0.5]), np.array([0.9, 0.8])
    path = paths.shortest_path(a2, b2)
    assert path_length(path) == pytest.approx(paths.geodesic_distance(a2, b2))
    assert path[1].tolist() == [0.2, 0.3] and path[-2].tolist() == [0.85, 0.3]


def test_convex_polygon_is_euclidean():
    paths = PolygonPaths(SQUARE)
    assert paths.graph_ids.size == 0
    rng = np.random.default_rng(0)
    pts = sample_inside(SQUARE, 20, rng)
    np.testing.assert_allclose(paths.geodesic_distances(pts[0], pts), np.hypot(*(pts - pts[0]).T), atol=1e-15)
    assert paths.shortest_path(pts[0], pts[1]).shape == (2, 2)


def test_same_point_and_vertices():
    paths = PolygonPaths(U_SHAPE)
    a = np.array([0.2, 0.8])
    path = paths.shortest_path(a, a)
    np.testing.assert_array_equal(path, [a, a])
    assert paths.geodesic_distance(a, a) == 0.0
    # Between two polygon vertices (convex corners at the tops of the prongs).
    d = paths.geodesic_distance(U_SHAPE[6], U_SHAPE[3])
    assert d == pytest.approx(0.6 + 0.4 + 0.6)
    # Along an edge, from a vertex to a point on that edge.
    assert paths.geodesic_distance(U_SHAPE[4], [0.7, 0.6]) == pytest.approx(0.3)


def test_batched_equals_single_and_field():
    v = POLYS["star1"]
    paths = PolygonPaths(v)
    rng = np.random.default_rng(2)
    pts = sample_inside(v, 65, rng)
    batch = paths.geodesic_distances(pts[0], pts)
    assert batch.shape == (65,) and batch.dtype == np.float64
    single = np.array([paths.geodesic_distance(pts[0], p) for p in pts])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-15)
    field = paths.distance_field(pts[0])
    np.testing.assert_allclose(field(pts), batch, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(field.path_to(pts[3]), paths.shortest_path(pts[0], pts[3]))
    # paths to prepared points (a player's fixed viewpoints), the source among them too
    targets = np.concatenate([pts[1:40], pts[:1]])
    which = [0, 5, 17, 38, 39]
    query = field.query(paths.prepare_points(targets))
    np.testing.assert_array_equal(query.distances, field(targets))
    for k, path in zip(which, query.paths(which)):
        np.testing.assert_array_equal(path, field.path_to(targets[k]))
        assert path_length(path) == pytest.approx(query.distances[k], rel=1e-9, abs=1e-12)


def test_points_slightly_outside_are_snapped():
    paths = PolygonPaths(L_SHAPE)
    a = np.array([0.1 - 1e-9, 0.8])  # just outside the left wall
    b = np.array([0.8, 0.1 - 2e-9])  # just outside the bottom wall
    d = paths.geodesic_distance(a, b)
    d_in = paths.geodesic_distance([0.1, 0.8], [0.8, 0.1])
    assert d == pytest.approx(d_in + 3e-9, abs=1e-12)
    path = paths.shortest_path(a, b)
    np.testing.assert_array_equal(path[0], a)
    np.testing.assert_array_equal(path[-1], b)
    assert path_length(path) == pytest.approx(d, abs=1e-12)
    assert np.isfinite(paths.geodesic_distances(a, sample_inside(L_SHAPE, 10, np.random.default_rng(0)))).all()


def test_point_along_path():
    path = np.array([(0.0, 0.0), (0.3, 0.0), (0.3, 0.0), (0.3, 0.4)])
    np.testing.assert_allclose(point_along_path(path, -1.0), (0.0, 0.0))
    np.testing.assert_allclose(point_along_path(path, 0.0), (0.0, 0.0))
    np.testing.assert_allclose(point_along_path(path, 0.1), (0.1, 0.0))
    np.testing.assert_allclose(point_along_path(path, 0.3), (0.3, 0.0))
    np.testing.assert_allclose(point_along_path(path, 0.5), (0.3, 0.2))
    np.testing.assert_allclose(point_along_path(path, 0.7), (0.3, 0.4))
    np.testing.assert_allclose(point_along_path(path, 5.0), (0.3, 0.4))
    np.testing.assert_allclose(point_along_path(path[:1], 0.2), (0.0, 0.0))
    assert path_length(path) == pytest.approx(0.7)
    # Along a real geodesic: the point at s is at geodesic distance s from the start.
    paths = PolygonPaths(U_SHAPE)
    a, b = np.array([0.2, 0.8]), np.array([0.8, 0.8])
    gp = paths.shortest_path(a, b)
    for s in np.linspace(0.0, path_length(gp), 7):
        q = paths.point_along_path(gp, s)
        assert paths.geodesic_distance(a, q) == pytest.approx(s, abs=1e-9)


def test_channel_path_fallback_stays_inside():
    """The fallback used only if float trouble left no visibility-graph route."""
    for name in ["spiral", "comb", "star1"]:
        v = POLYS[name]
        paths = PolygonPaths(v)
        pts = sample_inside(v, 6, np.random.default_rng(4))
        for a, b in zip(pts[:-1], pts[1:]):
            path = paths._channel_path(a, b)
            np.testing.assert_array_equal(path[0], a)
            np.testing.assert_array_equal(path[-1], b)
            for p, q in zip(path[:-1], path[1:]):
                assert shapely_sees(v, p, q[None])[0]
            assert path_length(path) >= paths.geodesic_distance(a, b) - 1e-12


def test_accepts_shapely_and_clockwise_input():
    cw = L_SHAPE[::-1]
    p1 = PolygonPaths(cw)
    p2 = PolygonPaths(shapely.Polygon(cw))
    assert geometry.polygon_vertices(shapely.Polygon(p1.vertices)).shape == L_SHAPE.shape
    a, b = np.array([0.2, 0.8]), np.array([0.8, 0.2])
    expected = np.hypot(0.2, 0.4) + np.hypot(0.4, 0.2)
    assert p1.geodesic_distance(a, b) == pytest.approx(expected)
    assert p2.geodesic_distance(a, b) == pytest.approx(expected)
