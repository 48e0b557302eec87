"""``pebs-train``: self-play training; see :mod:`pebs.training` and ``conf/train.yaml``."""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

import pebs.config  # noqa: F401  (registers the schemas)
import pebs.players  # noqa: F401  (registers the players' and algorithms' schemas)
from pebs.cli.common import CONFIG_PATH, reuse_freed_image_buffers, run_dir, user_errors_are_one_line


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="train")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
    from pebs.training import run_training

    reuse_freed_image_buffers()
    directory = run_dir()
    trainer = run_training(cfg, directory)
    if trainer is not None:
        print(f"trained {trainer.epoch} epochs, {trainer.env_steps} env-steps; results in {directory}")
    else:
        print(f"every stage had finished earlier; results in {directory}")
    print(f"  checkpoints: {directory / 'checkpoints'}   logs: {directory / 'logs'}")
    plots = sorted(str(path) for path in directory.glob("*.png"))  # learning curves, an algorithm's figures
    if plots:
        print(f"  plots: {', '.join(plots)}")


if __name__ == "__main__":
    main()
