"""``pebs-maps``: import real floor plans as a map set (SPEC §4, Table IV).

    pebs-maps source=image path=plan.png out=runs/maps/mine     # one plan (PNG, or ROS .pgm + .yaml)
    pebs-maps source=image path=plans/ out=runs/maps/mine       # every image in a folder
    pebs-maps source=gibson out=runs/maps/gibson                # the 190 Gibson maps

Writes ``out/<name>.json`` polygons, ``out/index.json`` and ``out/contact_sheet.png``
(:mod:`pebs.world.floorplans` describes the pipeline and the files). A single plan that
cannot be imported, a bad config value or a missing package is reported as one sentence on
stderr (``error: ...``) with a non-zero exit status; a bulk import lists its discarded plans
in the index and fails only when no plan survives.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from pebs.cli.common import CONFIG_PATH, user_errors_are_one_line
from pebs.world.floorplans import (
    ImportSettings,
    MapSetReport,
    gibson_plans,
    import_plans,
    plan_files,
)

_DEFAULTS = ImportSettings()


@dataclass
class MapsConfig:
    """``pebs-maps`` options; the import settings mirror :class:`ImportSettings`."""

    source: str = "image"  # "image": path is a plan image or a folder of them; "gibson": the Gibson maps
    path: str | None = None  # source=image: the plan (or folder); source=gibson: optional data folder
    out: str = MISSING  # the map-set directory to write
    # the import settings; meaning and unit of each: ImportSettings, conf/maps.yaml
    max_vertices: int = _DEFAULTS.max_vertices
    gap_close_px: int = _DEFAULTS.gap_close_px
    wall_threshold: float = _DEFAULTS.wall_threshold
    min_component_fraction: float = _DEFAULTS.min_component_fraction
    min_region_px: int = _DEFAULTS.min_region_px
    start_tolerance_px: float = _DEFAULTS.start_tolerance_px
    tolerance_growth: float = _DEFAULTS.tolerance_growth
    min_iou: float = _DEFAULTS.min_iou
    margin: float = _DEFAULTS.margin
    check_resolutions: list[int] = field(default_factory=lambda: list(_DEFAULTS.check_resolutions))
    min_width_px: float = _DEFAULTS.min_width_px
    metres_per_pixel: float | None = _DEFAULTS.metres_per_pixel
    contact_sheet: bool = True  # draw out/contact_sheet.png
    progress: bool = True  # tqdm progress bar for a bulk import


ConfigStore.instance().store(name="maps_schema", node=MapsConfig)


class MapsConfigError(ValueError):
    """A ``pebs-maps`` option that cannot work; one sentence naming it and the fix."""


SOURCES = ("image", "gibson")


def import_settings(cfg) -> ImportSettings:
    """The :class:`ImportSettings` of a ``MapsConfig`` (a dataclass or a DictConfig)."""
    values = {f.name: getattr(cfg, f.name) for f in fields(ImportSettings)}
    values["check_resolutions"] = tuple(int(r) for r in values["check_resolutions"])
    settings = ImportSettings(**values)
    if settings.max_vertices < 3:
        raise MapsConfigError(f"max_vertices={settings.max_vertices} is below 3, the fewest a polygon has.")
    if settings.gap_close_px < 0 or settings.min_region_px < 1:
        raise MapsConfigError("gap_close_px must be >= 0 and min_region_px >= 1 (pixels).")
    if not 0.0 < settings.wall_threshold < 1.0:
        raise MapsConfigError(f"wall_threshold={settings.wall_threshold} must lie between 0 (black) and 1 (white).")
    if settings.tolerance_growth <= 1.0 or settings.start_tolerance_px <= 0.0:
        raise MapsConfigError("tolerance_growth must exceed 1 and start_tolerance_px must be positive.")
    if not 0.0 <= settings.margin < 0.5:
        raise MapsConfigError(f"margin={settings.margin} must lie in [0, 0.5).")
    if any(r < 8 for r in settings.check_resolutions):
        raise MapsConfigError(f"check_resolutions={list(settings.check_resolutions)} must hold raster sizes >= 8.")
    return settings


def _plans(cfg) -> tuple[list, bool]:
    """The plans to import and whether this is a single-plan (strict) import."""
    if cfg.source not in SOURCES:
        raise MapsConfigError(f"source={cfg.source!r} is not a map source; use one of: {', '.join(SOURCES)}.")
    if cfg.source == "gibson":
        try:
            return gibson_plans(cfg.path), False
        except FileNotFoundError as err:
            raise MapsConfigError(f"{err}.") from None
    if not cfg.path:
        raise MapsConfigError(
            "source=image needs path=FILE (a plan image or ROS map .yaml) or path=DIR (a folder of images)."
        )
    path = Path(cfg.path)
    if path.is_dir():
        files = plan_files(path)
        if not files:
            raise MapsConfigError(f"path={path} is a folder without plan images (.png, .pgm, ...).")
        return files, False
    return [path], True


def run_maps(cfg) -> MapSetReport:
    """Run an import described by ``cfg`` (a ``MapsConfig`` or its DictConfig); the CLI's body."""
    out = cfg.out if not (OmegaConf.is_config(cfg) and OmegaConf.is_missing(cfg, "out")) else MISSING
    if out in (MISSING, None, ""):
        raise MapsConfigError("out=DIR is required: the map-set directory to write.")
    settings = import_settings(cfg)
    plans, single = _plans(cfg)
    progress = None
    if cfg.progress and not single:
        from tqdm import tqdm

        def progress(items):
            return tqdm(items, desc=f"pebs-maps {cfg.source}", unit="plan", file=sys.stderr)

    return import_plans(
        plans, out, settings, source=cfg.source, strict=single, contact_sheet=cfg.contact_sheet, progress=progress
    )


def _summary(report: MapSetReport) -> str:
    lines = [f"imported {len(report.maps)} maps, discarded {len(report.discarded)}: {report.index_path}"]
    if report.contact_sheet_path is not None:
        lines.append(f"contact sheet: {report.contact_sheet_path}")
    lines += [f"discarded {d.name}: {d.reason}" for d in report.discarded]
    return "\n".join(lines)


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="maps")
@user_errors_are_one_line
def main(cfg: MapsConfig) -> None:
    report = run_maps(cfg)
    print(_summary(report))
    if not report.maps:
        raise MapsConfigError(f"no plan survived the import into {report.index_path.parent}; see its index.json.")


if __name__ == "__main__":
    main()
