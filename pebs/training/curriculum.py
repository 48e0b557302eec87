"""The polygon curriculum (SPEC §4): the reflex vertices of the training polygons, stage by stage."""

from __future__ import annotations

from omegaconf import DictConfig

__all__ = ["stage_reflex", "enter_stage"]


def stage_reflex(cfg: DictConfig, epoch: int) -> int:
    """Reflex vertices of the curriculum stage at ``epoch``: ``train.curriculum_start``, plus
    ``curriculum_increment`` every ``curriculum_every`` epochs, at most ``curriculum_max``."""
    t = cfg.train
    stages = epoch // t.curriculum_every if t.curriculum_every > 0 else 0
    return min(t.curriculum_start + stages * t.curriculum_increment, t.curriculum_max)


def enter_stage(env, cfg: DictConfig, epoch: int) -> int:
    """Give the training env's polygon pool the stage of ``epoch`` (new polygons only when the
    stage changes); returns its reflex count."""
    reflex = stage_reflex(cfg, epoch)
    if reflex != env.base_env.pool_reflex:
        env.base_env.set_n_reflex(reflex)
    return reflex
