"""The two-step expert schedule (paper §VI-C) as one run: ``train.schedule=two_step``.

1. **evader vs expert**: the evader learns against the scripted ``expert_pursuer`` (RLS);
2. **pursuer vs frozen evader**: a new pursuer learns against that evader, frozen;
3. **together**: both continue from stage 2's players, both learning.

Stage k runs ``train.stage_shares[k] * train.epochs`` epochs with the curriculum compressed
into its length (``curriculum_every`` scaled by the same share), so each stage meets every
polygon difficulty. Stages 1 and 2 live in ``RUN/stages/1_evader_vs_expert`` and
``RUN/stages/2_pursuer_vs_frozen_evader``, stage 3 in ``RUN`` itself (so ``pebs-eval
pursuer.checkpoint=RUN`` plays the final players); each keeps its own checkpoints, logs and
plots. With ``resume=true`` a finished stage is skipped and a killed one resumes from its
last checkpoint. Any per-side algorithm works (``algo=sac_cnn`` gives a two-step CNN) except
one that trains both sides in one learner (``maddpg``).
"""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from pebs.losses.base import algorithm_class
from pebs.players import is_learned, side_algorithm_config

STAGES = ("1_evader_vs_expert", "2_pursuer_vs_frozen_evader", "3_together")


def stage_dirs(run_dir: Path) -> list[Path]:
    """Where each stage of a two-step run lives (the last one is the run dir)."""
    run_dir = Path(run_dir)
    return [run_dir / "stages" / STAGES[0], run_dir / "stages" / STAGES[1], run_dir]


def finished(run_dir: Path, epochs: int | None = None) -> bool:
    """Whether a training run dir reached ``epochs`` (default: the epochs its ``progress.json``
    names) and holds a checkpoint."""
    try:
        progress = json.loads((Path(run_dir) / "progress.json").read_text())
    except (OSError, ValueError):
        return False
    target = int(progress.get("epochs", 1 << 30)) if epochs is None else epochs
    return int(progress.get("epoch", -1)) >= target and any((Path(run_dir) / "checkpoints").glob("*/manifest.json"))


def stage_configs(cfg: DictConfig, run_dir: Path) -> list[DictConfig]:
    """The three stages' configs (see the module docstring)."""
    t = cfg.train
    shares = [float(s) for s in t.stage_shares]
    if len(shares) != 3 or min(shares) <= 0:
        raise ValueError(
            f"train.stage_shares={shares} must be three positive shares of train.epochs "
            f"(evader vs expert, pursuer vs frozen evader, together), e.g. [0.25,0.25,0.5]."
        )
    if not (is_learned(cfg.pursuer) and is_learned(cfg.evader)):
        raise ValueError("train.schedule=two_step trains both players in turn; set pursuer=learned evader=learned.")
    for agent in ("pursuer", "evader"):
        config = side_algorithm_config(cfg, agent)
        if algorithm_class(config["name"], config.get("_target_")).owns_both_sides:
            raise ValueError(
                f"train.schedule=two_step trains one player at a time, but {config['name']} trains both "
                f"together; use train.schedule=self_play or a per-player algorithm."
            )
    if cfg.get("expert_pursuer") is None:
        raise ValueError(
            "train.schedule=two_step needs an expert_pursuer for its first stage "
            "(pursuer@expert_pursuer=rls in the defaults)."
        )
    dirs = stage_dirs(run_dir)
    base = OmegaConf.to_container(cfg, resolve=True)
    stages = []
    for k, share in enumerate(shares):
        stage = json.loads(json.dumps(base))  # a deep copy of plain containers
        stage["train"]["schedule"] = "self_play"
        stage["train"]["epochs"] = max(1, round(t.epochs * share))
        stage["train"]["curriculum_every"] = max(1, round(t.curriculum_every * share))
        if k == 0:  # the evader against the scripted expert
            stage["pursuer"] = dict(base["expert_pursuer"])
        elif k == 1:  # a new pursuer against the stage-1 evader, frozen
            stage["evader"].update(checkpoint=str(dirs[0]), frozen=True)
        else:  # both from stage 2 (which saved its frozen evader too), both learning
            stage["pursuer"].update(checkpoint=str(dirs[1]))
            stage["evader"].update(checkpoint=str(dirs[1]), frozen=False)
        stages.append(OmegaConf.create(stage))
    return stages


def run_two_step(cfg: DictConfig, run_dir: Path, train_stage):
    """Run the stages in turn; ``train_stage(stage_cfg, stage_dir)`` trains one (the trainer's
    ``run_training``). Returns the last stage's trainer (``None`` if every stage was found finished)."""
    trainer = None
    for name, stage, directory in zip(STAGES, stage_configs(cfg, run_dir), stage_dirs(run_dir)):
        if cfg.resume and finished(directory, stage.train.epochs):
            print(f"two-step stage {name}: finished earlier ({directory}); skipped")
            continue
        print(f"two-step stage {name}: {stage.train.epochs} epochs in {directory}")
        directory.mkdir(parents=True, exist_ok=True)
        stage.start_fresh_if_missing = True  # a stage not begun yet starts on resume=true
        trainer = train_stage(stage, directory)
    return trainer


__all__ = ["STAGES", "stage_dirs", "stage_configs", "run_two_step", "finished"]
