"""Tests of pebs.world.polygons: random workspaces, normalisation, polygon files.

Checks of generated polygons are made independently of ``polygon_problems`` where it is
cheap (shapely distances, scipy labels), so a bug in the generator's own validator
cannot hide a bad polygon.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from pebs.world.geometry import free_mask, polygon_vertices, reflex_vertex_mask
from pebs.world.polygons import (
    InvalidPolygonError,
    interior_angles,
    load_polygon,
    normalize_polygon,
    polygon_pool,
    polygon_problems,
    random_polygon,
    reflex_count,
    save_polygon,
)

CURRICULUM = range(5, 21)  # SPEC §4: r = 5, 10, 15, 20 at n = 40; every value in between too
SEEDS = range(12)
L_SHAPE = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0), (1.0, 2.0), (0.0, 2.0)]  # CCW, 1 reflex
WITH_HOLE = shapely.Polygon(shapely.box(0, 0, 3, 3).exterior, [shapely.box(1, 1, 2, 2).exterior])


@pytest.fixture(scope="module")
def curriculum_polygons() -> dict[tuple[int, int], shapely.Polygon]:
    """``{(n_reflex, seed): polygon}`` for 40-vertex polygons over the curriculum range."""
    return {(r, s): random_polygon(40, r, s) for r in CURRICULUM for s in SEEDS}


def _components(mask: np.ndarray) -> int:
    return ndimage.label(mask)[1]  # default structure: 4-connectivity


def _min_nonadjacent_distance_shapely(vertices: np.ndarray) -> float:
    """Smallest distance between edges sharing no vertex, computed by shapely."""
    n = len(vertices)
    edges = shapely.linestrings(np.stack([vertices, np.roll(vertices, -1, axis=0)], axis=1))
    dist = shapely.distance(edges[:, None], edges[None, :])
    gap = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    return float(dist[(gap > 1) & (gap < n - 1)].min())


def _kernel(polygon: shapely.Polygon) -> shapely.Geometry:
    """Kernel (points that see all of W): the intersection of the edges' inner half-planes."""
    kernel = shapely.box(-1.0, -1.0, 2.0, 2.0)
    vertices = polygon_vertices(polygon)
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0)):
        d = (b - a) / np.linalg.norm(b - a)
        left = np.array([-d[1], d[0]])  # interior side of a CCW edge
        far_a, far_b = a - 9 * d, b + 9 * d
        half_plane = shapely.Polygon([far_a, far_b, far_b + 9 * left, far_a + 9 * left])
        kernel = kernel.intersection(half_plane)
        if kernel.is_empty:
            break
    return kernel


# --------------------------------------------------------------------------------------
# random_polygon
# --------------------------------------------------------------------------------------


def test_curriculum_counts_and_validity(curriculum_polygons):
    width = 3.0 / 128
    for (r, seed), polygon in curriculum_polygons.items():
        where = f"n_reflex={r} seed={seed}"
        assert isinstance(polygon, shapely.Polygon), where
        assert polygon.is_valid and polygon.exterior.is_simple, where
        assert len(polygon.interiors) == 0, where
        assert polygon.exterior.is_ccw, where
        vertices = polygon_vertices(polygon)
        assert len(vertices) == 40, where
        assert int(reflex_vertex_mask(vertices).sum()) == r == reflex_count(polygon), where
        angles = interior_angles(vertices)
        assert np.all(np.abs(angles - 180.0) >= 2.0), where  # no nearly collinear vertex
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        assert lo.min() >= 0.0 and hi.max() <= 1.0, where
        assert np.isclose(max(hi - lo), 0.9) and np.allclose(0.5 * (lo + hi), 0.5), where
        assert _min_nonadjacent_distance_shapely(vertices) >= width, where
        assert isinstance(polygon.buffer(-0.5 * width), shapely.Polygon), where
        assert polygon_problems(polygon, 40, r) == [], where


def test_free_raster_one_component_at_128_and_64(curriculum_polygons):
    for key, polygon in curriculum_polygons.items():
        for resolution in (128, 64):
            mask = free_mask(polygon, resolution)
            assert _components(mask) == 1, (key, resolution)


def test_generated_at_resolution_64():
    # A 64-pixel preset generating its own polygons: 3 px corridors at R = 64.
    for r in (5, 10, 15, 20):
        for seed in (0, 1):
            polygon = random_polygon(40, r, seed, resolution=64)
            assert polygon_problems(polygon, 40, r, resolution=64) == []
            assert _min_nonadjacent_distance_shapely(polygon_vertices(polygon)) >= 3.0 / 64
            assert _components(free_mask(polygon, 64)) == 1


def test_determinism_and_variety(curriculum_polygons):
    for r in (5, 12, 20):
        again = random_polygon(40, r, 3)
        first = curriculum_polygons[(r, 3)]
        assert np.array_equal(polygon_vertices(again), polygon_vertices(first))
    shapes = [polygon_vertices(p) for p in curriculum_polygons.values()]
    for i in range(len(shapes)):
        for j in range(i):
            assert not np.allclose(shapes[i], shapes[j])
    # Different seeds also give different areas, not just a relabelled start vertex.
    areas = [curriculum_polygons[(15, s)].area for s in SEEDS]
    assert len(set(np.round(areas, 9))) == len(areas)


def test_polygons_are_not_star_shaped(curriculum_polygons):
    # Pursuit-evasion needs hiding places: no single point should see the whole map.
    hard = [p for (r, _), p in curriculum_polygons.items() if r >= 10]
    star_shaped = sum(not _kernel(p).is_empty for p in hard)
    assert star_shaped <= 0.05 * len(hard)


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_any_feasible_counts(data):
    n = data.draw(st.integers(3, 30), label="n_vertices")
    r = data.draw(st.integers(0, n - 3), label="n_reflex")
    seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
    polygon = random_polygon(n, r, seed)
    vertices = polygon_vertices(polygon)
    assert len(vertices) == n and int(reflex_vertex_mask(vertices).sum()) == r
    assert polygon_problems(polygon, n, r) == []


def test_every_reflex_count_at_40_vertices():
    # Beyond the curriculum too: from convex (r = 0) to three convex tips (r = 37).
    for r in range(0, 38):
        polygon = random_polygon(40, r, 7)
        assert polygon_problems(polygon, 40, r) == [], r


@pytest.mark.parametrize("n, r", [(40, 38), (40, 40), (40, -1), (2, 0), (3, 1), (10, 8)])
def test_impossible_counts_raise(n, r):
    with pytest.raises(ValueError, match="n_reflex|n_vertices"):
        random_polygon(n, r, 0)


def test_speed_guard():
    # Target: 1,000 polygons (n = 40, r = 5..20) in under 30 s, i.e. 30 ms each. The bound
    # here is twice that, to stay quiet on a busy machine while catching regressions.
    start = time.perf_counter()
    polygons = polygon_pool(40, 5, range(100, 110)) + [
        random_polygon(40, r, s) for r in (10, 15, 20) for s in range(100, 110)
    ]
    elapsed = time.perf_counter() - start
    assert len(polygons) == 40
    assert elapsed < 40 * 0.060, f"{elapsed:.2f} s for 40 polygons"


def test_polygon_problems_catches_defects():
    # A U whose slot is 1 px wide at R = 128: the walls are closer than 3 px.
    slot = 1.0 / 128
    u_shape = shapely.Polygon(
        [(0.05, 0.05), (0.95, 0.05), (0.95, 0.95), (0.5 + slot, 0.95), (0.5 + slot, 0.3),
         (0.5 - slot, 0.3), (0.5 - slot, 0.95), (0.05, 0.95)]
    )  # fmt: skip
    assert any("narrower" in p for p in polygon_problems(u_shape))
    nearly_flat = shapely.Polygon([(0.05, 0.05), (0.5, 0.051), (0.95, 0.05), (0.95, 0.95), (0.05, 0.95)])
    assert any("collinear" in p for p in polygon_problems(nearly_flat))
    square = normalize_polygon(shapely.box(0, 0, 1, 1))
    assert polygon_problems(square, 4, 0) == []
    assert polygon_problems(square, 5, 1) != []


# --------------------------------------------------------------------------------------
# normalize_polygon, reflex_count
# --------------------------------------------------------------------------------------


def test_reflex_count_basic():
    assert reflex_count(shapely.box(0, 0, 1, 1)) == 0
    assert reflex_count(shapely.Polygon(L_SHAPE)) == 1
    assert reflex_count(shapely.Polygon(L_SHAPE[::-1])) == 1  # orientation does not matter


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    scale=st.floats(1e-3, 1e3),
    shift=st.tuples(st.floats(-100, 100), st.floats(-100, 100)),
    mirror=st.booleans(),
    duplicate=st.integers(0, 11),
)
def test_normalize_properties(seed, scale, shift, mirror, duplicate):
    vertices = polygon_vertices(random_polygon(12, 4, seed))
    moved = vertices * scale + np.asarray(shift)
    if mirror:  # a reflection turns the ring clockwise
        moved = moved * np.array([-1.0, 1.0])
    moved = np.insert(moved, duplicate, moved[duplicate], axis=0)  # a repeated vertex
    polygon = normalize_polygon(shapely.Polygon(moved))
    out = np.asarray(polygon.exterior.coords)[:-1]
    assert polygon.exterior.is_ccw
    assert len(out) == 12  # the duplicate is gone
    assert np.all(np.linalg.norm(out - np.roll(out, 1, axis=0), axis=1) > 0)
    lo, hi = out.min(axis=0), out.max(axis=0)
    assert math.isclose(max(hi - lo), 0.9, rel_tol=1e-9)
    assert np.allclose(0.5 * (lo + hi), 0.5, atol=1e-9)
    assert reflex_count(polygon) == 4
    # Idempotent, exactly.
    again = normalize_polygon(polygon)
    assert np.array_equal(np.asarray(again.exterior.coords), np.asarray(polygon.exterior.coords))
    if not mirror:  # the same shape as the original generated polygon
        assert polygon.symmetric_difference(shapely.Polygon(vertices)).area < 1e-9


def test_normalize_margin_and_aspect():
    polygon = normalize_polygon(shapely.box(10, 20, 14, 22), margin=0.1)
    assert np.allclose(polygon.bounds, (0.1, 0.3, 0.9, 0.7))
    with pytest.raises(ValueError):
        normalize_polygon(WITH_HOLE)
    with pytest.raises(ValueError):
        normalize_polygon(shapely.Polygon())


# --------------------------------------------------------------------------------------
# load_polygon / save_polygon
# --------------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path, curriculum_polygons):
    for key in [(5, 0), (13, 1), (20, 2)]:
        polygon = curriculum_polygons[key]
        path = save_polygon(polygon, tmp_path / "maps" / f"map_{key[0]}.json")
        assert path.exists()
        loaded = load_polygon(path)
        # Normalised input: exactly the same coordinates come back.
        assert np.array_equal(np.asarray(loaded.exterior.coords), np.asarray(polygon.exterior.coords))
        assert list(json.loads(path.read_text())) == ["vertices"]
    names = sorted(p.name for p in (tmp_path / "maps").iterdir())
    assert names == ["map_13.json", "map_20.json", "map_5.json"]  # no temporary files


def test_save_is_atomic_overwrite(tmp_path):
    path = tmp_path / "room.json"
    path.write_text("old content")
    save_polygon(shapely.Polygon(L_SHAPE), path)
    assert reflex_count(load_polygon(path)) == 1
    assert os.listdir(tmp_path) == ["room.json"]  # no temporary file left behind
    with pytest.raises(ValueError):
        save_polygon(WITH_HOLE, path)
    assert reflex_count(load_polygon(path)) == 1  # a failed save leaves the old file
    assert os.listdir(tmp_path) == ["room.json"]


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-6, 1e6), clockwise=st.booleans())
def test_save_load_round_trip_unnormalised(seed, scale, clockwise):
    vertices = polygon_vertices(random_polygon(16, 6, seed)) * scale - 3.0
    polygon = shapely.Polygon(vertices[::-1] if clockwise else vertices)
    with tempfile.TemporaryDirectory() as folder:
        loaded = load_polygon(save_polygon(polygon, Path(folder) / "p.json"))
    expected = np.asarray(normalize_polygon(polygon).exterior.coords)
    assert np.array_equal(np.asarray(loaded.exterior.coords), expected)


def _l_geojson() -> dict:
    ring = [list(p) for p in L_SHAPE] + [list(L_SHAPE[0])]
    return {"type": "Polygon", "coordinates": [ring]}


GOOD_FILES = {
    "list.json": json.dumps([list(p) for p in L_SHAPE]),
    "closed_cw.json": json.dumps([list(p) for p in L_SHAPE[::-1]] + [list(L_SHAPE[-1])]),
    "vertices.json": json.dumps({"vertices": [list(p) for p in L_SHAPE]}),
    "geometry.geojson": json.dumps(_l_geojson()),
    "feature.json": json.dumps({"type": "Feature", "properties": {}, "geometry": _l_geojson()}),
    "collection.geojson": json.dumps(
        {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": _l_geojson()}]}
    ),
    "with_z.geojson": json.dumps({"type": "Polygon", "coordinates": [[[x, y, 7.0] for x, y in L_SHAPE]]}),
    "room.wkt": "POLYGON ((0 0, 2 0, 2 1, 1 1, 1 2, 0 2, 0 0))\n",
    "room.txt": "  polygon ((0 0, 2 0, 2 1, 1 1, 1 2, 0 2, 0 0))",
}


@pytest.mark.parametrize("name", sorted(GOOD_FILES))
def test_load_formats(tmp_path, name):
    path = tmp_path / name
    path.write_text(GOOD_FILES[name])
    polygon = load_polygon(path)
    expected = normalize_polygon(shapely.Polygon(L_SHAPE))
    assert polygon.exterior.is_ccw
    assert np.allclose(polygon.bounds, (0.05, 0.05, 0.95, 0.95))
    assert polygon.symmetric_difference(expected).area < 1e-12
    assert len(polygon.exterior.coords) == 7 and reflex_count(polygon) == 1


def _bowtie():
    return [[0, 0], [1, 1], [1, 0], [0, 1]]


BAD_FILES = {
    # name: (content or None for "do not create", words expected in the message)
    "missing.json": (None, "does not exist"),
    "empty.json": ("", "not valid JSON"),
    "garbage.json": ("this is not a polygon", "not valid JSON"),
    "truncated.json": ('{"vertices": [[0, 0], [1, 0]', "not valid JSON"),
    "number.json": ("42", "describes no polygon"),
    "other_keys.json": (json.dumps({"points": [[0, 0], [1, 0], [0, 1]]}), "describes no polygon"),
    "bad_pair.json": (json.dumps([[0, 0], [1, "a"], [0, 1]]), "vertex 1"),
    "bool_pair.json": (json.dumps([[0, 0], [1, True], [0, 1]]), "vertex 1"),
    "triple.json": (json.dumps([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), "vertex 0"),
    "two_vertices.json": (json.dumps([[0, 0], [1, 0], [0, 0]]), "only 2 distinct"),
    "one_point.json": (json.dumps([[0.5, 0.5]] * 4), "only 1 distinct vertex"),
    "nan.json": ("[[0, 0], [1, 0], [NaN, 1]]", "NaN or infinite"),
    "inf.json": ('{"vertices": [[0, 0], [Infinity, 0], [0, 1]]}', "NaN or infinite"),
    "bowtie.json": (json.dumps(_bowtie()), "intersects itself"),
    "figure8.json": (  # two squares touching at the corner (1, 1)
        json.dumps([[0, 0], [1, 0], [1, 1], [2, 1], [2, 2], [1, 2], [1, 1], [0, 1]]),
        "intersects itself",
    ),
    "collinear.json": (json.dumps([[0, 0], [1, 1], [2, 2]]), "zero area"),
    "hole.geojson": (
        json.dumps(
            {
                "type": "Polygon",
                "coordinates": [[[0, 0], [3, 0], [3, 3], [0, 3], [0, 0]], [[1, 1], [2, 1], [2, 2], [1, 2], [1, 1]]],
            }
        ),
        "1 hole (interior rings)",
    ),  # fmt: skip
    "line.geojson": (
        json.dumps({"type": "LineString", "coordinates": [[0, 0], [1, 1]]}),
        "LineString, not a Polygon",
    ),
    "multi.geojson": (
        json.dumps({"type": "MultiPolygon", "coordinates": [[[[0, 0], [1, 0], [0, 1], [0, 0]]]]}),
        "not a Polygon",
    ),
    "two_features.geojson": (
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {"type": "Feature", "geometry": _l_geojson()},
                    {"type": "Feature", "geometry": _l_geojson()},
                ],
            }
        ),
        "2 features",
    ),  # fmt: skip
    "no_features.geojson": (
        json.dumps({"type": "FeatureCollection", "features": []}),
        "0 features",
    ),
    "null_geometry.geojson": (json.dumps({"type": "Feature", "geometry": None}), "no geometry"),
    "no_coords.geojson": (json.dumps({"type": "Polygon", "coordinates": []}), "no coordinates"),
    "bad.wkt": ("POLYGON ((0 0, 1 0, oops))", "not valid WKT"),
    "holes.wkt": (
        "POLYGON ((0 0, 9 0, 9 9, 0 9, 0 0), (1 1, 2 1, 2 2, 1 2, 1 1), (5 5, 6 5, 6 6, 5 6, 5 5))",
        "2 holes",
    ),
    "multi.wkt": ("MULTIPOLYGON (((0 0, 1 0, 0 1, 0 0)))", "MultiPolygon, not a Polygon"),
    "line.txt": ("LINESTRING (0 0, 1 1)", "LineString, not a Polygon"),
    "bowtie.wkt": ("POLYGON ((0 0, 1 1, 1 0, 0 1, 0 0))", "intersects itself"),
    "empty.wkt": ("POLYGON EMPTY", "only 0 distinct vertices"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_files_raise_one_sentence(tmp_path, name):
    content, words = BAD_FILES[name]
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    with pytest.raises(InvalidPolygonError) as info:
        load_polygon(path)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith(f"polygon file '{path}': ")
    assert words in message
    assert "\n" not in message and message.endswith(".") and message.count(";") == 1


def test_unreadable_files(tmp_path):
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    folder = tmp_path / "folder.json"
    folder.mkdir()
    for path, words in [(binary, "not UTF-8"), (folder, "could not be read")]:
        with pytest.raises(InvalidPolygonError, match=words) as info:
            load_polygon(path)
        assert str(path) in str(info.value)
