"""What a training run dir says it trained: its seed and setup, for pooling training seeds.

``pebs-eval``'s multirun summary and the benchmark's tables pool runs whose setups are equal
(they differ only in their training seed) into one row with the spread between those seeds.
"""

from __future__ import annotations

import json
from pathlib import Path

from pebs.checkpoints import is_export, read_player, run_of

__all__ = ["training_setup", "tables_job_config", "player_training_setup"]


#: config keys that say how a run was driven, not what it trained
_RUN_ONLY_KEYS = ("resume", "start_fresh_if_missing")
# train.play_action_repeat and play_steering too: they set how the trained players play, not what they learn;
# train.compile how fast the updates run
_RUN_ONLY_TRAIN_KEYS = (
    "seed",
    "progress",
    "plots",
    "csv",
    "wandb",
    "wandb_mode",
    "wandb_project",
    "tensorboard",
    "play_action_repeat",
    "play_steering",
    "compile",
)


#: config keys added after runs were trained, with the value those runs had: a run that has the
#: old value is the same setup as one from before the key (their training seeds pool)
_ADDED_KEYS = {("env", "steering"): "straight"}


def training_setup(run: Path) -> tuple[int | None, str | None]:
    """``(train.seed, what the run trained without its seed)`` from a pebs-train run dir's
    saved config (``config.yaml``, written by the training; ``.hydra/config.yaml`` for runs
    from before it); ``(None, None)`` for a run without one.

    Two runs with equal setups differ only in their training seed: ``pebs-eval``'s multirun
    summary pools them into one row with the spread between those seeds. The setup is the
    run's config as JSON, without the training seed, the keys that only drive the run
    (resume, progress bars, loggers) and ``train.play_action_repeat`` / ``play_steering`` (how its
    players play).
    """
    config_file = Path(run) / "config.yaml"
    if not config_file.exists():
        config_file = Path(run) / ".hydra" / "config.yaml"
    if not config_file.exists():
        return None, None
    from omegaconf import OmegaConf

    config = OmegaConf.to_container(OmegaConf.load(config_file), resolve=False)
    if set(config) == {"run", "job"}:  # a pebs-tables job from before config.yaml: composed from jobs.json
        config = tables_job_config(Path(config["run"]), config["job"])
        if config is None:
            return None, None
    train = dict(config.get("train") or {})
    seed = train.get("seed")
    for key in _RUN_ONLY_TRAIN_KEYS:
        train.pop(key, None)
    setup = {k: v for k, v in config.items() if k not in _RUN_ONLY_KEYS and k != "train"}
    setup["train"] = train
    for (group, key), old in _ADDED_KEYS.items():
        if isinstance(setup.get(group), dict) and setup[group].get(key, old) == old:
            setup[group] = {k: v for k, v in setup[group].items() if k != key}
    if isinstance(setup.get("algo"), dict):  # algo.compile (before train.compile): how fast, not what
        setup["algo"] = {k: v for k, v in setup["algo"].items() if k != "compile"}
    return (None if seed is None else int(seed)), json.dumps(setup, sort_keys=True, default=str)


def tables_job_config(run: Path, job: str) -> dict | None:
    """The training config of pebs-tables job ``job`` of ``run``, composed from its overrides in
    ``run/jobs.json`` as the job composed it (``None`` when the plan or the job is gone)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    try:
        planned = json.loads((Path(run) / "jobs.json").read_text())
        overrides = next(j["overrides"] for j in planned["train"] if j["name"] == job)
    except (OSError, ValueError, KeyError, StopIteration):
        return None
    if GlobalHydra.instance().is_initialized():  # inside a Hydra app: compose with its search path
        config = compose(config_name="train", overrides=overrides)
    else:
        conf = str(Path(__file__).resolve().parents[1] / "conf")
        with initialize_config_dir(config_dir=conf, version_base=None):
            config = compose(config_name="train", overrides=overrides)
    return OmegaConf.to_container(config, resolve=False)


def player_training_setup(path: Path) -> tuple[int | None, str | None]:
    """:func:`training_setup` of the run a checkpoint or an exported player came from."""
    path = Path(path)
    if is_export(path):
        meta = read_player(path)
        return meta.get("train_seed"), meta.get("training_setup")
    return training_setup(run_of(path))
