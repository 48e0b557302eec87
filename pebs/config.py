"""Structured config schemas (Hydra ConfigStore).

Every YAML group file in ``conf/`` starts from one of these dataclasses, so a misspelt key
fails at start-up with Hydra's message naming the key. Units are in the field comments;
docs/game.md and the other docs/ pages document the defaults and why they were chosen.
"""

from __future__ import annotations

import typing
from dataclasses import MISSING as DATACLASS_MISSING
from dataclasses import dataclass, field, fields, make_dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class EnvConfig:
    """The batched pursuit-evasion env (SPEC §1-4)."""

    batch_size: int = 64  # number of sub-envs B stepped together
    n_vertices: int = 40  # vertices of each random polygon
    n_reflex: int = 15  # reflex vertices of each random polygon (curriculum stage)
    n_reflex_max: int | None = None  # if set, each polygon draws its reflex count in [n_reflex, n_reflex_max]
    split: str = "train"  # polygon seed stream: "train" or "test" (disjoint)
    pool_size: int = 64  # random polygons generated per stage; sub-envs draw from this pool
    polygon_order: str = "random"  # "random": each reset draws a pool polygon; "sequential": cycle in order
    polygon_file: str | None = None  # a polygon file (JSON / GeoJSON / WKT) used by every sub-env
    map_set: str | None = None  # a directory written by pebs-maps; sub-envs cycle over its polygons
    resolution: int = 128  # raster size R (pixels per side of the unit square)
    step_length: float = 0.025  # maximum step v per time step (unit-square units); calibrated, see docs/players.md
    capture_radius: float = 0.03  # capture distance c (unit-square units), c >= v
    max_steps: int = 150  # episode timeout T (steps)
    action_repeat: int = 1  # moves per env.step: each action (a target point) is held this many moves
    steering: str = "straight"  # each move towards the target: straight (SPEC §2) or geodesic (in W)
    full_visibility: bool = False  # each player always observes the other (Table I rows 2, 4)
    hidden_start: bool = True  # players start out of each other's sight
    min_start_distance: float = 0.2  # minimum start distance (Euclidean, so geodesic too), units
    reveal_radius_px: float = 2.0  # radius of the contaminated disk around a seen opponent (pixels)
    self_radius_px: float = 2.0  # radius of the own-position disk in the image (pixels)
    window_halo_px: float = 1.0  # pixels along windows (sight lines past reflex corners) kept contaminated (pixels)
    growth_margin_px: float = 1.0  # extra growth per step beyond v*R, keeps the region conservative (pixels)
    capture_reward: float = 1.0  # pursuer reward on capture (the evader gets its negative)
    time_penalty: float = 0.006666666666666667  # pursuer reward per step without capture is -time_penalty (1/T)
    clearing_reward: float = 0.0  # pursuer reward per share of the free space its region shrank by this step
    exploration_reward: float = (
        0.0  # pursuer reward per share of the free space out of its region for the first time this episode
    )
    seed: int = 0  # seed of the polygon stream and of the start positions
    device: str = "cpu"  # device of the env's output tensors ("cpu" or "cuda")


@dataclass
class BenchConfig:
    """``pebs-bench``: throughput measurements."""

    target: str = "env"  # what to measure: "env" (the batched env), "train" (collection + updates), "player"
    train_epochs: int = 3  # target=train: timed epochs (after filling the buffer to train.min_buffer)
    train_warmup_epochs: int = 1  # target=train: untimed epochs before them (compilation, caches)
    steps: int = 200  # batched env steps timed (after warm-up)
    warmup: int = 10  # batched steps run before timing (numba compilation, caches)
    repeats: int = 5  # timed repeats (env and naive loop in turn); medians are reported
    naive_env_steps: int = 256  # naive-loop env-steps per repeat, timed in turn with the env (0: skip)
    turns: int = 8  # slices a repeat: env and naive loop alternate, so both see the machine as it is
    out: str | None = None  # also write the JSON result to this file
    player_batch: int = 64  # target=player: sub-envs (decisions per call of the player)
    opponent: str = "rash"  # target=player: the scripted evader it plays against
    baseline: str | None = "rls"  # target=player: the pursuer timed in turn with it (null: none)


@dataclass
class DemoConfig:
    """``pebs-demo``: the committed PEBS pursuer, RLS and the planner against an evader."""

    player: str = "results/quick/players/sac_pebs_seed0"  # the learned pursuer (exported player or run dir; relative: to the cwd, else the repository)
    pursuers: list[str] = field(
        default_factory=lambda: ["learned", "rls", "planner"]
    )  # "learned" is demo.player; others: conf/pursuer names
    evader: str = "rash"  # conf/evader name
    games: int = 24  # games per pursuer on unseen polygons, and as many on Gibson maps
    seed: int = 7  # eval seed (the benchmark's)
    resolution: int = 64  # raster size every pursuer plays at (the committed player's)
    frame_every: int = 2  # GIF: one frame every this many moves
    fps: int = 6  # GIF frames per second
    steps: int = 30  # Fig. 3: moves of random players before the snapshot
    out: str = "fig3_images.png"  # Fig. 3's file name inside the Hydra run dir
    train: bool = False  # also train the smoke preset and evaluate its pursuer against the rash evader
    train_preset: str = "smoke"  # demo.train=true: the conf/experiment preset trained
    eval_episodes: int = 20  # demo.train=true: episodes of its pursuer's evaluation (unseen test polygons)


@dataclass
class DemoAppConfig:
    env: EnvConfig = field(default_factory=lambda: EnvConfig(batch_size=1))
    demo: DemoConfig = field(default_factory=DemoConfig)


@dataclass
class EvalConfig:
    """``pebs-eval``: episodes, seeds, outputs."""

    episodes: int = 200  # episodes played (rounds of env.batch_size sub-envs)
    seed: int = 0  # seed of the start positions and the players' randomness
    out: str | None = None  # JSON results file (default: eval.json in the run dir)
    record: int = 0  # episodes written as GIFs and Fig. 5-style strips
    record_snapshots: int = 5  # snapshots per strip
    progress: bool = True  # show a progress bar
    wandb: bool = False  # log the results to a W&B run (one per job)
    wandb_project: str = "pebs"  # W&B project name
    wandb_mode: str = "offline"  # W&B mode: offline (no network) | online | disabled
    paper_table: str | None = None  # a multirun's pooled rows show this table's paper numbers beside ours (I-IV)
    pool_ignore: list[str] = field(
        default_factory=list
    )  # a multirun also pools learned runs whose setups differ in these config keys (e.g. [train.demonstration_games]: added after some runs, no effect on theirs)


#: The SPEC §4 test set, as ``EnvConfig`` fields: unseen 40-vertex polygons with 15 to 20 reflex
#: vertices, played in a fixed order; ``pebs-eval``'s default env, the trainer's evaluations, the demo.
TEST_SET = {"split": "test", "n_vertices": 40, "n_reflex": 15, "n_reflex_max": 20, "polygon_order": "sequential"}


def _eval_env() -> EnvConfig:
    return EnvConfig(batch_size=50, pool_size=100, **TEST_SET)


@dataclass
class EvalAppConfig:
    env: EnvConfig = field(default_factory=_eval_env)
    pursuer: Any = MISSING
    evader: Any = MISSING
    eval: EvalConfig = field(default_factory=EvalConfig)


@dataclass
class TrainConfig:
    """``pebs-train``: schedule, curriculum, evaluation, checkpoints, logging."""

    epochs: int = 600  # epochs; one epoch = frames_per_epoch env-steps + updates_per_epoch updates
    frames_per_epoch: int = 2048  # env-steps collected per epoch (multiple of env.batch_size)
    updates_per_epoch: int = 64  # gradient updates per learner per epoch
    batch_size: int = 128  # replay batch size
    buffer_size: int = 200000  # replay capacity (transitions) per learner
    min_buffer: int = 2048  # transitions collected before the first update
    curriculum_start: int = 5  # reflex vertices at the start
    curriculum_increment: int = 5  # added every curriculum_every epochs
    curriculum_every: int = 200  # epochs per curriculum stage
    curriculum_max: int = 20  # final reflex count
    eval_every: int = 20  # epochs between evaluations (0: never)
    eval_episodes: int = 50  # episodes per evaluation (learned vs learned, test polygons)
    checkpoint_every: int = 20  # epochs between checkpoints
    keep_checkpoints: int = 3  # newest checkpoints kept
    expert_share: float = (
        0.0  # share of the sub-envs where each learner plays the scripted expert_* opponent (0: pure self-play)
    )
    demonstration_games: bool = True  # a cloning learner whose opponent does not learn: its own expert plays its side in expert_share of the sub-envs
    expert_labels: bool = False  # DAgger: in the games a cloning learner plays itself, its expert (expert_<side>) labels each state with its own action, cloned too
    imitation_anneal_from: float | None = (
        None  # share of epochs after which the cloning weight (algo.imitation_weight) falls linearly to 0 at the last epoch; null: constant
    )
    play_action_repeat: int | None = (
        None  # moves per decision of the trained players when they play (pebs-eval, pebs-tables, pebs-demo; saved in the checkpoints); null: env.action_repeat
    )
    play_steering: str = "straight"  # how the trained players' target points are played (saved in the checkpoints): straight (the env's action, as trained) | geodesic (a waypoint walked to along the shortest path)
    seed: int = 0  # seed of torch, numpy and the env
    compile: bool = False  # torch.compile the part of each learner's update that a learner declares (Learner.compile_updates; SAC-PEBS: its belief encoder); the others have none
    csv: bool = True  # CSV logger (always on in presets)
    wandb: bool = True  # W&B logger (offline by default: no network)
    wandb_mode: str = "offline"  # offline | online | disabled
    wandb_project: str = "pebs"  # W&B project
    tensorboard: bool = True  # TensorBoard logger (tensorboard --logdir runs)
    progress: bool = True  # progress bar with ETA
    plots: bool = True  # learning curves and belief figure at the end
    schedule: str = "self_play"  # self_play | two_step (paper §VI-C: evader vs expert, pursuer vs it frozen, both)
    stage_shares: list[float] = field(
        default_factory=lambda: [0.25, 0.25, 0.5]
    )  # two_step: share of train.epochs per stage


@dataclass
class TablesAppConfig:
    """``pebs-tables``: train and evaluate every row of one of the paper's tables (pebs.tables)."""

    table: str = "III"  # I | II | III | IV | crossplay | all (every table in one run, the trainings shared)
    scale: str = "quick"  # smoke (tests) | quick (this CPU) | paper (a GPU or a cluster)
    seeds: int = 1  # training seeds per method (0 .. seeds-1); crossplay uses seed 0
    methods: list[str] | None = None  # a subset of the table's methods (null: all of them)
    sac_method: str = "sac_mlp"  # Table I's SAC row (the paper's best SAC state representation)
    eval_seed: int = 7  # evaluation seed of every row (the same episodes for every method)
    episodes: int | None = None  # episodes per evaluation job (null: the scale's, 186 Gibson maps for IV)
    map_set: str = "runs/maps/gibson"  # Table IV's imported maps (pebs-maps source=gibson out=...)
    launcher: str = "joblib"  # Hydra launcher of the jobs: joblib | basic | submitit_slurm | submitit_local
    parallel_jobs: int = 1  # joblib: jobs at once (each gets cores / parallel_jobs numba and torch threads)
    launcher_overrides: list[str] = field(
        default_factory=list
    )  # e.g. "launcher_overrides=['hydra.launcher.partition=gpu']" (quoted: each holds an =)
    phases: list[str] = field(
        default_factory=lambda: ["train", "eval"]
    )  # the phases to run; []: only write the tables (and publish) from what is finished
    results: str | None = (
        None  # a folder to publish into as jobs finish (players, curves, evaluations, tables, manifest, report); its players and evaluations count as finished
    )


@dataclass
class ExploitAppConfig:
    """``pebs-exploit``: a best-response evader trained against a frozen pursuer (pebs.cli.exploit)."""

    pursuer: Any = None  # the pursuer exploited: a pursuer group entry (pursuer=planner, pursuer=learned ...)
    algo: Any = None  # the best response's algorithm (an algo group entry)
    scale: str = "quick"  # the best response's training preset: smoke | quick | paper (as pebs-tables)
    train_seed: int = 0  # the best response's training seed
    eval_seed: int = 7  # evaluation seed: the same episodes against every evader
    episodes: int | None = None  # episodes per evaluation (null: the scale's, 200 at quick)
    opponents: list[str] = field(default_factory=lambda: ["best_response", "rash", "random"])  # evaders played
    train_overrides: list[str] = field(default_factory=list)  # more pebs-train overrides for the best response


@dataclass
class TablesJobAppConfig:
    """``pebs-tables-job``: one job of a pebs-tables run (a Hydra multirun sweeps ``job``)."""

    run: str = MISSING  # the pebs-tables run dir (its jobs.json)
    job: str = MISSING  # the job's name


def _train_env() -> EnvConfig:
    return EnvConfig(batch_size=32, n_reflex=5, pool_size=64)


@dataclass
class TrainAppConfig:
    env: EnvConfig = field(default_factory=_train_env)
    algo: Any = None  # the algo group: a registered algorithm's schema (pebs.losses), both sides' default
    pursuer: Any = MISSING
    evader: Any = MISSING
    train: TrainConfig = field(default_factory=TrainConfig)
    expert_pursuer: Any = None  # scripted pursuer the evader learner meets in train.expert_share of the sub-envs
    expert_evader: Any = None  # scripted evader the pursuer learner meets in train.expert_share of the sub-envs
    device: str = "cpu"  # device of the models and updates: cpu | cuda
    resume: bool = False  # continue from the latest checkpoint in the run dir
    start_fresh_if_missing: bool = False  # with resume=true and no checkpoint: start fresh instead of failing


@dataclass
class BenchAppConfig(TrainAppConfig):
    """``pebs-bench``: the env and, for ``bench.target=train``, a whole training setup."""

    env: EnvConfig = field(default_factory=EnvConfig)
    pursuer: Any = None
    evader: Any = None
    player: str = "rls"  # target=player: the registered scripted pursuer timed (player=planner)
    player_params: dict = field(default_factory=dict)  # target=player: its parameters, e.g. player_params.lookahead=2
    bench: BenchConfig = field(default_factory=BenchConfig)


def params_schema(cls: type, name: str) -> type:
    """The Hydra schema of a registered class: ``_target_`` (the class), ``name`` and the fields
    of its ``Params`` dataclass, with their types and defaults (players, algorithms)."""
    hints = typing.get_type_hints(cls.Params)
    spec = [
        ("_target_", str, field(default=f"{cls.__module__}.{cls.__qualname__}")),
        ("name", str, field(default=name)),
    ]
    for f in fields(cls.Params):
        default = (
            field(default_factory=f.default_factory) if f.default is DATACLASS_MISSING else field(default=f.default)
        )
        spec.append((f.name, hints[f.name], default))
    return make_dataclass(f"{cls.__name__}Schema", spec)


def register_configs() -> None:
    """Store the schemas; each group file lists its schema first in its defaults."""
    cs = ConfigStore.instance()
    cs.store(group="env", name="env_schema", node=EnvConfig)
    cs.store(group="bench", name="bench_schema", node=BenchConfig)
    cs.store(name="bench_app_schema", node=BenchAppConfig)
    cs.store(name="demo_app_schema", node=DemoAppConfig)
    cs.store(group="eval", name="eval_schema", node=EvalConfig)
    cs.store(name="eval_app_schema", node=EvalAppConfig)
    cs.store(group="train", name="train_schema", node=TrainConfig)
    cs.store(name="train_app_schema", node=TrainAppConfig)
    cs.store(name="tables_app_schema", node=TablesAppConfig)
    cs.store(name="tables_job_app_schema", node=TablesJobAppConfig)
    cs.store(name="exploit_app_schema", node=ExploitAppConfig)


register_configs()

__all__ = [
    "EnvConfig",
    "TEST_SET",
    "BenchConfig",
    "BenchAppConfig",
    "DemoConfig",
    "DemoAppConfig",
    "EvalConfig",
    "EvalAppConfig",
    "TrainConfig",
    "TrainAppConfig",
    "TablesAppConfig",
    "TablesJobAppConfig",
    "register_configs",
    "params_schema",
]
