"""Floor-plan import (pebs.world.floorplans, pebs-maps): synthetic plans drawn here, ROS maps, bad input."""

from __future__ import annotations

import json
import os
from importlib.util import find_spec
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import shapely
import shapely.affinity

from pebs.cli.maps import MapsConfig, MapsConfigError, run_maps
from pebs.world.floorplans import (
    CONTACT_SHEET_NAME,
    INDEX_NAME,
    FloorPlanError,
    ImportSettings,
    InvalidMapSetError,
    gibson_plans,
    import_plan,
    import_plans,
    load_map_set,
    read_plan,
)
from pebs.world.geometry import free_mask
from pebs.world.polygons import load_polygon, reflex_count

REPO = Path(__file__).resolve().parents[2]
SIZE = 240  # synthetic plan images are SIZE x SIZE pixels
WALL = 3.0  # wall thickness of the synthetic plans, pixels


# --------------------------------------------------------------------------------------
# Drawing synthetic plans (plan coordinates: pixels, x right, y up from the bottom edge)
# --------------------------------------------------------------------------------------


def rasterize(geometry, size: int = SIZE) -> np.ndarray:
    """``(size, size)`` bool: pixel centre inside ``geometry``; row 0 is the image's top."""
    coords = np.arange(size) + 0.5
    xs, ys = np.meshgrid(coords, size - coords)  # row r has y = size - r - 0.5
    return shapely.contains_xy(geometry, xs, ys)


def wall_band(line, thickness: float = WALL):
    return line.buffer(thickness / 2, cap_style="flat", join_style="mitre")


def plan_image(*geometries, size: int = SIZE) -> np.ndarray:
    """Walls (any shapely geometries) drawn black on white, as uint8."""
    wall = np.zeros((size, size), dtype=bool)
    for geometry in geometries:
        wall |= rasterize(geometry, size)
    return np.where(wall, 0, 255).astype(np.uint8)


def house(window_px: float = 0.0):
    """An L-shaped house: rooms behind inner walls with doors, furniture outlines, a pillar.

    Returns ``(image, footprint)``; the footprint is the polygon of the outer wall's centre line.
    """
    footprint = shapely.Polygon([(30, 30), (210, 30), (210, 120), (130, 120), (130, 210), (30, 210)])
    outer = wall_band(footprint.exterior)
    if window_px:  # a window: a gap in the bottom wall, to be sealed by gap closing
        outer = outer.difference(shapely.box(100, 20, 100 + window_px, 40))
    inner = [
        shapely.LineString([(30, 120), (60, 120)]),  # wall with a door from x=60 to x=80
        shapely.LineString([(80, 120), (130, 120)]),
        shapely.LineString([(100, 30), (100, 70)]),  # wall with a door from y=70 to y=90
        shapely.LineString([(100, 90), (100, 120)]),
        shapely.LineString([(160, 30), (160, 80)]),  # a half wall, open at its end
    ]
    furniture = [
        shapely.box(40, 140, 70, 160).exterior.buffer(1.0),  # a free-standing table (outline)
        shapely.box(31.5, 180, 60, 208.5).exterior.buffer(1.0),  # a bed against two walls (outline)
        shapely.box(170, 40, 200, 60).exterior.buffer(1.0),  # a sofa
    ]
    pillar = shapely.Point(150, 100).buffer(5)
    image = plan_image(outer, *(wall_band(w) for w in inner), *furniture, pillar)
    return image, footprint


def irregular_house():
    """A non-orthogonal footprint (slanted walls, a bay) with an inner wall and clutter."""
    footprint = shapely.Polygon([(40, 40), (200, 25), (215, 150), (160, 150), (150, 215), (60, 200), (25, 120)])
    walls = [wall_band(footprint.exterior), wall_band(shapely.LineString([(60, 120), (150, 120)]))]
    clutter = [shapely.Point(x, y).buffer(2) for x, y in [(90, 80), (120, 60), (180, 100), (100, 170)]]
    return plan_image(*walls, *clutter), footprint


def two_buildings():
    a = shapely.box(20, 40, 110, 200)
    b = shapely.box(130, 40, 220, 200)
    return plan_image(wall_band(a.exterior), wall_band(b.exterior))


def write_png(path: Path, image: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, image)
    return path


def to_plan(record, polygon: shapely.Polygon) -> shapely.Polygon:
    """A saved (unit-square) polygon back in plan coordinates, through the index's ``plan_to_unit``."""
    scale = record["plan_to_unit"]["scale"] if isinstance(record, dict) else record.plan_to_unit["scale"]
    offset = record["plan_to_unit"]["offset"] if isinstance(record, dict) else record.plan_to_unit["offset"]
    return shapely.affinity.affine_transform(
        polygon, [1 / scale, 0, 0, 1 / scale, -offset[0] / scale, -offset[1] / scale]
    )


def iou(a, b) -> float:
    return a.intersection(b).area / a.union(b).area


def read_index(out: Path) -> dict:
    return json.loads((out / INDEX_NAME).read_text())


def assert_one_sentence(message: str, *names: str) -> None:
    assert "\n" not in message and "Traceback" not in message, message
    assert message.rstrip().endswith("."), message
    for name in names:
        assert name in message, (name, message)


# --------------------------------------------------------------------------------------
# Synthetic plans become their footprint
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "layout",
    ["house", "house_with_window", "irregular"],
)
def test_synthetic_plan_gives_its_footprint(tmp_path, layout):
    image, footprint = {
        "house": lambda: house(),
        "house_with_window": lambda: house(window_px=7.0),
        "irregular": irregular_house,
    }[layout]()
    plan = write_png(tmp_path / f"{layout}.png", image)
    out = tmp_path / "maps"
    report = import_plans([plan], out)
    assert not report.discarded, report.discarded
    (entry,) = read_index(out)["maps"]
    polygon = load_polygon(out / entry["file"])
    assert iou(to_plan(entry, polygon), footprint) >= 0.9
    # the saved polygon is a workspace: simple, CCW, in the unit square, at most 100 vertices
    assert polygon.is_valid and polygon.exterior.is_simple and not polygon.interiors
    assert polygon.exterior.is_ccw
    assert 0.0 <= min(polygon.bounds) and max(polygon.bounds) <= 1.0
    assert 3 <= entry["vertices"] == len(polygon.exterior.coords) - 1 <= 100
    assert entry["reflex_vertices"] == reflex_count(polygon)
    assert entry["area"] == pytest.approx(polygon.area)
    assert entry["image_size_px"] == [SIZE, SIZE]
    assert entry["metres_per_pixel"] is None and entry["area_m2"] is None


def test_house_keeps_its_reflex_corner_and_is_one_raster_piece(tmp_path):
    image, footprint = house()
    record = import_plan(write_png(tmp_path / "house.png", image), tmp_path / "maps")
    assert record.reflex_vertices >= 1  # the L's inner corner survives simplification
    for resolution in (128, 64):
        from scipy import ndimage

        assert ndimage.label(free_mask(record.polygon, resolution))[1] == 1


def test_window_wider_than_gap_closing_lets_the_outside_in(tmp_path):
    """A gap wider than 2 * gap_close_px + 1 is a way out: the footprint is lost."""
    image, footprint = house(window_px=7.0)
    plan = write_png(tmp_path / "house.png", image)
    try:
        record = import_plan(plan, tmp_path / "maps", ImportSettings(gap_close_px=1))
    except FloorPlanError:
        return
    assert iou(to_plan(record, record.polygon), footprint) < 0.5  # at best a pocket of furniture is traced


def test_metres_come_from_the_yaml_beside_the_png(tmp_path):
    image, footprint = house()
    plan = write_png(tmp_path / "house.png", image)
    (tmp_path / "house.yaml").write_text("origin: {x: 0, y: 0}\nscale: 0.05\n")  # Gibson-style metadata
    record = import_plan(plan, tmp_path / "maps")
    assert record.metres_per_pixel == pytest.approx(0.05)
    assert record.area_m2 == pytest.approx(footprint.area * 0.05**2, rel=0.1)
    assert record.metres_per_unit == pytest.approx(0.05 / record.plan_to_unit["scale"])


def test_vertex_budget_is_met_on_a_wiggly_outline(tmp_path):
    angles = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    radius = 90 + 6 * np.sin(17 * angles)
    footprint = shapely.Polygon(np.column_stack([120 + radius * np.cos(angles), 120 + radius * np.sin(angles)]))
    plan = write_png(tmp_path / "wiggly.png", plan_image(wall_band(footprint.exterior)))
    for budget in (100, 12):
        record = import_plan(plan, tmp_path / f"maps{budget}", ImportSettings(max_vertices=budget))
        assert record.vertices <= budget
        assert record.polygon.is_valid and record.polygon.exterior.is_simple
    assert iou(to_plan(record, record.polygon), footprint) >= 0.85


def test_stray_marks_outside_the_building_are_ignored(tmp_path):
    image, footprint = house()
    marks = plan_image(shapely.Point(10, 225).buffer(4), wall_band(shapely.LineString([(225, 150), (235, 230)])))
    plan = write_png(tmp_path / "house.png", np.minimum(image, marks))
    record = import_plan(plan, tmp_path / "maps")
    assert iou(to_plan(record, record.polygon), footprint) >= 0.9


def test_two_buildings_are_discarded(tmp_path):
    plan = write_png(tmp_path / "campus.png", two_buildings())
    out = tmp_path / "maps"
    report = import_plans([plan], out)
    assert not report.maps
    (entry,) = read_index(out)["discarded"]
    assert entry["name"] == "campus" and "2 separate components" in entry["reason"]
    assert_one_sentence(entry["reason"])
    with pytest.raises(FloorPlanError, match="2 separate components") as err:
        import_plan(plan, tmp_path / "single")
    assert_one_sentence(str(err.value), str(plan))


# --------------------------------------------------------------------------------------
# ROS map_server occupancy grids
# --------------------------------------------------------------------------------------


def ros_map(tmp_path: Path, with_yaml: bool = True, negate: bool = False) -> tuple[Path, shapely.Polygon]:
    """A ROS map: unknown (205) outside, free (254) inside, occupied (0) walls and furniture."""
    image, footprint = house()
    inside = rasterize(footprint)
    grid = np.where(image == 0, 0, np.where(inside, 254, 205)).astype(np.uint8)
    grid[rasterize(shapely.box(5, 100, 20, 140))] = 254  # laser rays that leaked through a window
    if negate:
        grid = 255 - grid
    pgm = tmp_path / "lab.pgm"
    iio.imwrite(pgm, grid)
    if with_yaml:
        (tmp_path / "lab.yaml").write_text(
            f"image: lab.pgm\nresolution: 0.05\norigin: [-6.0, -6.0, 0.0]\nnegate: {int(negate)}\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
        )
    return pgm, footprint


@pytest.mark.parametrize("given", ["pgm", "yaml", "negated"])
def test_ros_pgm_yaml_pair_imports(tmp_path, given):
    pgm, footprint = ros_map(tmp_path, negate=given == "negated")
    path = pgm if given == "pgm" else pgm.with_suffix(".yaml")
    plan = read_plan(path)
    assert plan.unknown.any() and plan.walls.any()
    record = import_plan(path, tmp_path / "maps")
    assert record.name == "lab" and record.metres_per_pixel == pytest.approx(0.05)
    assert iou(to_plan(record, record.polygon), footprint) >= 0.9
    assert record.area_m2 == pytest.approx(footprint.area * 0.05**2, rel=0.1)


# --------------------------------------------------------------------------------------
# Bad input: one sentence naming the file, never a traceback
# --------------------------------------------------------------------------------------


def _garbage(tmp_path):
    path = tmp_path / "garbage.png"
    path.write_bytes(b"\x89PNG not really an image")
    return path, "cannot be read as an image"


def _blank(tmp_path):
    return write_png(tmp_path / "blank.png", np.full((64, 64), 255, np.uint8)), "blank"


def _all_wall(tmp_path):
    return write_png(tmp_path / "all_wall.png", np.zeros((64, 64), np.uint8)), "all wall"


def _missing_yaml(tmp_path):
    pgm, _ = ros_map(tmp_path, with_yaml=False)
    return pgm, ".yaml is missing"


def _open_plan(tmp_path):
    u_shape = shapely.LineString([(60, 200), (60, 40), (180, 40), (180, 200)])  # no wall on top
    return write_png(tmp_path / "open.png", plan_image(wall_band(u_shape))), "enclose no region"


def _broken_yaml(tmp_path):
    image, _ = house()
    plan = write_png(tmp_path / "broken.png", image)
    (tmp_path / "broken.yaml").write_text("scale: [0.05\n")
    return plan, "not valid YAML"


BAD_PLANS = [_garbage, _blank, _all_wall, _missing_yaml, _open_plan, _broken_yaml]


@pytest.mark.parametrize("make", BAD_PLANS, ids=[f.__name__.strip("_") for f in BAD_PLANS])
def test_bad_plan_is_one_clear_sentence(tmp_path, make):
    path, expected = make(tmp_path)
    with pytest.raises(FloorPlanError) as err:
        import_plan(path, tmp_path / "single")
    assert expected in str(err.value)
    assert_one_sentence(str(err.value), path.name)
    # in a bulk import the same plan is listed as discarded with its reason, beside a good one
    good = write_png(tmp_path / "good" / "house.png", house()[0])
    report = import_plans([path, good], tmp_path / "bulk")
    assert [m.name for m in report.maps] == ["house"]
    (entry,) = read_index(tmp_path / "bulk")["discarded"]
    assert entry["name"] == path.stem and expected in entry["reason"]
    assert_one_sentence(entry["reason"])


# --------------------------------------------------------------------------------------
# Map sets on disk
# --------------------------------------------------------------------------------------


@pytest.fixture
def map_set(tmp_path) -> Path:
    plans = [
        write_png(tmp_path / "plans" / "house.png", house()[0]),
        write_png(tmp_path / "plans" / "irregular.png", irregular_house()[0]),
        write_png(tmp_path / "plans" / "campus.png", two_buildings()),
    ]
    out = tmp_path / "maps"
    import_plans(plans, out)
    return out


def test_map_set_round_trip(map_set):
    index = read_index(map_set)
    assert [m["name"] for m in index["maps"]] == ["house", "irregular"]
    assert [d["name"] for d in index["discarded"]] == ["campus"]
    assert index["settings"]["max_vertices"] == 100
    maps = load_map_set(map_set)
    assert [name for name, _ in maps] == ["house", "irregular"]
    for (_, polygon), entry in zip(maps, index["maps"]):
        assert isinstance(polygon, shapely.Polygon) and polygon.is_valid
        assert len(polygon.exterior.coords) - 1 == entry["vertices"]
    assert not [p for p in os.listdir(map_set) if p.endswith(".tmp")]  # atomic writes left nothing behind


def test_contact_sheet_is_written(map_set):
    sheet = iio.imread(map_set / CONTACT_SHEET_NAME)
    assert sheet.ndim == 3 and min(sheet.shape[:2]) > 100
    assert read_index(map_set)["contact_sheet"] == CONTACT_SHEET_NAME


@pytest.mark.parametrize("damage", ["no_dir", "no_index", "broken_json", "no_maps_key", "empty", "missing_polygon"])
def test_load_map_set_errors_name_the_directory(map_set, damage):
    target = map_set
    index_path = map_set / INDEX_NAME
    if damage == "no_dir":
        target = map_set / "nowhere"
    elif damage == "no_index":
        index_path.unlink()
    elif damage == "broken_json":
        index_path.write_text('{"maps": [')
    elif damage == "no_maps_key":
        index_path.write_text('{"format": "pebs-map-set"}')
    elif damage == "empty":
        index = read_index(map_set)
        index["maps"] = []
        index_path.write_text(json.dumps(index))
    elif damage == "missing_polygon":
        (map_set / "house.json").unlink()
    with pytest.raises(InvalidMapSetError) as err:
        load_map_set(target)
    assert isinstance(err.value, ValueError)
    assert str(target) in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------------------------
# Config and CLI
# --------------------------------------------------------------------------------------


def test_maps_yaml_matches_the_schema_and_the_import_defaults(compose_config):
    from dataclasses import asdict

    from omegaconf import OmegaConf

    cfg = compose_config("out=somewhere", config_name="maps")
    with pytest.raises(Exception, match="outt"):
        compose_config("outt=somewhere", config_name="maps")
    values = OmegaConf.to_container(cfg)
    for key, default in asdict(ImportSettings()).items():
        assert values[key] == (list(default) if isinstance(default, tuple) else default), key


def test_every_number_in_maps_yaml_is_explained():
    import re

    for line in (REPO / "conf" / "maps.yaml").read_text().splitlines():
        if re.match(r"^\s*\w+:\s*\[?[-+]?\d", line):
            assert "#" in line, f"uncommented number in conf/maps.yaml: {line!r}"


def test_unknown_source_lists_the_valid_ones(tmp_path):
    with pytest.raises(MapsConfigError, match="image, gibson") as err:
        run_maps(MapsConfig(source="osm", out=str(tmp_path)))
    assert_one_sentence(str(err.value), "osm")
    with pytest.raises(MapsConfigError, match="path="):
        run_maps(MapsConfig(source="image", out=str(tmp_path)))


def test_gibson_source_without_data_says_how_to_get_it(tmp_path):
    with pytest.raises(MapsConfigError, match="no Gibson maps") as err:
        run_maps(MapsConfig(source="gibson", path=str(tmp_path), out=str(tmp_path / "maps")))
    assert_one_sentence(str(err.value), str(tmp_path))


def test_run_maps_imports_a_folder(tmp_path):
    write_png(tmp_path / "plans" / "a.png", house()[0])
    write_png(tmp_path / "plans" / "b.png", two_buildings())
    report = run_maps(
        MapsConfig(source="image", path=str(tmp_path / "plans"), out=str(tmp_path / "maps"), progress=False)
    )
    assert [m.name for m in report.maps] == ["a"] and [d.name for d in report.discarded] == ["b"]


@pytest.mark.slow  # an app in a subprocess
def test_cli_single_plan_and_bad_file(tmp_path, run_cli):
    plan = write_png(tmp_path / "house.png", house()[0])
    ok = run_cli("pebs-maps", "source=image", f"path={plan}", f"out={tmp_path / 'maps'}", cwd=tmp_path, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert load_map_set(tmp_path / "maps")[0][0] == "house"
    assert not (tmp_path / "outputs").exists()  # Hydra writes no run folder
    blank = write_png(tmp_path / "blank.png", np.full((64, 64), 255, np.uint8))
    bad = run_cli("pebs-maps", "source=image", f"path={blank}", f"out={tmp_path / 'bad'}", cwd=tmp_path, timeout=120)
    assert bad.returncode != 0
    assert_one_sentence(bad.stderr.strip(), "blank.png")


# --------------------------------------------------------------------------------------
# Gibson (when the data package is installed)
# --------------------------------------------------------------------------------------


@pytest.mark.skipif(find_spec("gibson_env_utilities") is None, reason="gibson-env-utilities is not installed")
def test_gibson_sample(tmp_path):
    plans = {image.stem: (image, meta) for image, meta in gibson_plans()}
    assert len(plans) == 190
    report = import_plans([plans["house1_floor_0"], plans["house10_floor_2"]], tmp_path, contact_sheet=False)
    (record,) = report.maps
    assert record.name == "house1_floor_0" and record.vertices <= 100 and record.metres_per_pixel > 0
    assert 30 < record.area_m2 < 300  # a house floor, in square metres
    (discarded,) = report.discarded
    assert discarded.name == "house10_floor_2" and "separate components" in discarded.reason
