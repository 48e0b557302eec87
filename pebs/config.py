"""Structured config schemas (Hydra ConfigStore).

Every YAML group file in ``conf/`` starts from one of these dataclasses, so a misspelt key
fails at start-up with Hydra's message naming the key. Units are in the field comments;
the README's configuration table documents the defaults and why they were chosen.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from hydra.core.config_store import ConfigStore


@dataclass
class EnvConfig:
    """The batched pursuit-evasion env (SPEC §1-4)."""

    batch_size: int = 64  # number of sub-envs B stepped together
    n_vertices: int = 40  # vertices of each random polygon
    n_reflex: int = 15  # reflex vertices of each random polygon (curriculum stage)
    n_reflex_max: Optional[int] = None  # if set, each polygon draws its reflex count in [n_reflex, n_reflex_max]
    split: str = "train"  # polygon seed stream: "train" or "test" (disjoint)
    pool_size: int = 64  # random polygons generated per stage; sub-envs draw from this pool
    polygon_order: str = "random"  # "random": each reset draws a pool polygon; "sequential": cycle in order
    polygon_file: Optional[str] = None  # a polygon file (JSON / GeoJSON / WKT) used by every sub-env
    map_set: Optional[str] = None  # a directory written by pebs-maps; sub-envs cycle over its polygons
    resolution: int = 128  # raster size R (pixels per side of the unit square)
    step_length: float = 0.03  # maximum step v per time step (unit-square units)
    capture_radius: float = 0.04  # capture distance c (unit-square units), c >= v
    max_steps: int = 150  # episode timeout T (steps)
    full_visibility: bool = False  # each player always observes the other (Table I rows 2, 4)
    hidden_start: bool = True  # players start out of each other's sight
    min_start_distance: float = 0.2  # minimum start distance (Euclidean, so geodesic too), units
    reveal_radius_px: float = 2.0  # radius of the contaminated disk around a seen opponent (pixels)
    self_radius_px: float = 2.0  # radius of the own-position disk in the image (pixels)
    window_halo_px: float = 1.0  # pixels along windows (sight lines past reflex corners) kept contaminated (pixels)
    growth_margin_px: float = 1.0  # extra growth per step beyond v*R, keeps the region conservative (pixels)
    capture_reward: float = 1.0  # pursuer reward on capture (the evader gets its negative)
    time_penalty: float = 0.006666666666666667  # pursuer reward per step without capture is -time_penalty (1/T)
    seed: int = 0  # seed of the polygon stream and of the start positions
    device: str = "cpu"  # device of the env's output tensors ("cpu" or "cuda")


@dataclass
class BenchConfig:
    """``pebs-bench``: throughput measurements."""

    target: str = "env"  # what to measure: "env"
    steps: int = 200  # batched env steps timed (after warm-up)
    warmup: int = 10  # batched steps run before timing (numba compilation, caches)
    repeats: int = 3  # timed repeats; the median is reported
    naive_env_steps: int = 256  # env-steps of the naive shapely/skimage/scipy loop (0: skip)
    out: Optional[str] = None  # also write the JSON result to this file


@dataclass
class BenchAppConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    bench: BenchConfig = field(default_factory=BenchConfig)


@dataclass
class DemoConfig:
    """``pebs-demo``: one short episode with random players, pictures of the images."""

    steps: int = 30  # steps played before the snapshot
    out: str = "fig3_images.png"  # file name inside the Hydra run dir


@dataclass
class DemoAppConfig:
    env: EnvConfig = field(default_factory=lambda: EnvConfig(batch_size=1))
    demo: DemoConfig = field(default_factory=DemoConfig)


def register_configs() -> None:
    """Store the schemas; each group file lists its schema first in its defaults."""
    cs = ConfigStore.instance()
    cs.store(group="env", name="env_schema", node=EnvConfig)
    cs.store(group="bench", name="bench_schema", node=BenchConfig)
    cs.store(name="bench_app_schema", node=BenchAppConfig)
    cs.store(name="demo_app_schema", node=DemoAppConfig)


register_configs()

__all__ = [
    "EnvConfig",
    "BenchConfig",
    "BenchAppConfig",
    "DemoConfig",
    "DemoAppConfig",
    "register_configs",
]
