"""What a training run writes as it goes: TorchRL loggers, per-episode returns, ``progress.json``.

Scalars are logged at the env-step count (``step``) to CSV (``RUN/logs/<name>/scalars/``),
TensorBoard and W&B (offline by default), as ``train.csv`` / ``train.tensorboard`` /
``train.wandb`` say; non-finite values are left out.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from pebs.envs.pursuit_evasion import AGENTS
from pebs.io import atomic_write_json

__all__ = ["make_loggers", "log_scalars", "close_loggers", "ReturnTracker", "write_progress"]


def make_loggers(cfg: DictConfig, run_dir: Path, name: str) -> list:
    """The run's TorchRL loggers, experiment ``name`` (e.g. ``sac_pebs``), in ``run_dir/logs``."""
    from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

    t = cfg.train
    loggers = []
    if t.csv:
        loggers.append(CSVLogger(exp_name=name, log_dir=str(run_dir / "logs")))
    if t.tensorboard:
        loggers.append(TensorboardLogger(exp_name=name, log_dir=str(run_dir / "logs" / "tensorboard")))
    if t.wandb and t.wandb_mode != "disabled":
        loggers.append(
            WandbLogger(
                exp_name=name,
                offline=t.wandb_mode == "offline",
                project=t.wandb_project,
                save_dir=str(run_dir / "logs"),
                config=OmegaConf.to_container(cfg, resolve=True),
            )
        )
    return loggers


def log_scalars(loggers: list, scalars: dict, step: int) -> None:
    for logger in loggers:
        for key, value in scalars.items():
            if value is not None and math.isfinite(value):
                logger.log_scalar(key, value, step=step)


def close_loggers(loggers: list) -> None:
    for logger in loggers:
        experiment = getattr(logger, "experiment", None)
        if hasattr(experiment, "finish"):
            experiment.finish()


class ReturnTracker:
    """Per-episode scalars of the collected batches: each side's return in self-play rows
    (``<agent>/average_return``), and in the rows where it meets the other side's expert its
    return and whether the game ended in a capture (``<agent>/average_return_vs_expert``,
    ``<agent>/capture_rate_vs_expert``; the expert's own are not logged).

    Args:
        batch_size: sub-envs B.
        expert_games: per side, the rows ``(B,)`` where it meets the other side's expert.
    """

    def __init__(self, batch_size: int, expert_games: dict[str, np.ndarray]):
        self.expert_games = expert_games
        self.in_expert_game = np.zeros(batch_size, dtype=bool)
        for rows in expert_games.values():
            self.in_expert_game |= rows
        self._running_return = np.zeros((batch_size, 2))
        self._finished: dict[str, list] = defaultdict(list)

    def track(self, data: TensorDictBase) -> None:
        """Add the episodes that end in a collected batch ``[B, T]`` (returns run on across batches)."""
        rewards = np.stack([data["next", a, "reward"].squeeze(-1).numpy() for a in AGENTS], axis=-1)
        done = data["next", "done"].squeeze(-1).numpy()
        captured = data["next", "terminated"].squeeze(-1).numpy()
        for t in range(rewards.shape[1]):
            self._running_return += rewards[:, t]
            for b in np.nonzero(done[:, t])[0]:
                for k, agent in enumerate(AGENTS):
                    if not self.in_expert_game[b]:
                        self._finished[f"{agent}/average_return"].append(self._running_return[b, k])
                    elif agent in self.expert_games and self.expert_games[agent][b]:
                        self._finished[f"{agent}/average_return_vs_expert"].append(self._running_return[b, k])
                        self._finished[f"{agent}/capture_rate_vs_expert"].append(float(captured[b, t]))
                self._running_return[b] = 0.0

    def pop(self) -> dict[str, float]:
        """The mean of each scalar over the episodes finished since the last call."""
        means = {name: float(np.mean(values)) for name, values in self._finished.items() if values}
        self._finished = defaultdict(list)
        return means


def write_progress(run_dir: Path, epoch: int, epochs: int, env_steps: int, updates: dict, n_reflex: int) -> None:
    """``RUN/progress.json``: where a run stands (read by the table runner and ``finished``)."""
    atomic_write_json(
        Path(run_dir) / "progress.json",
        {"epoch": epoch, "epochs": epochs, "env_steps": env_steps, "updates": dict(updates), "n_reflex": n_reflex},
    )
