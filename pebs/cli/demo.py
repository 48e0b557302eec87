"""``pebs-demo``: one short episode with random players; saves the image channels (Fig. 3)."""
from __future__ import annotations

import hydra
import torch
from omegaconf import DictConfig

import pebs.players  # noqa: F401  (registers the players' and algorithms' schemas)
import pebs.config  # noqa: F401  (registers the schemas)
from pebs.cli.common import CONFIG_PATH, reuse_freed_image_buffers, run_dir, user_errors_are_one_line
from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.plots import image_channels_figure


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="demo")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
    reuse_freed_image_buffers()
    env = make_env(cfg.env)
    generator = torch.Generator().manual_seed(cfg.env.seed)
    td = env.reset()
    for step in range(cfg.demo.steps):
        for agent in AGENTS:
            td[agent, "action"] = torch.rand(env.batch_size[0], 2, generator=generator) * 2 - 1
        td = env.step(td)
        if td["next", "done"][0].item():
            td = td["next"]
            break
        td = td["next"]
    base = env.base_env
    positions = {agent: tuple(td[agent, "observation"][0, 0:2].tolist()) for agent in AGENTS}
    images = {agent: td[agent, "pixels"][0].numpy() for agent in AGENTS}
    path = image_channels_figure(base.polygon(0), positions, images, run_dir() / cfg.demo.out,
                                 title=f"step {step + 1}, random players")
    print(f"wrote {path}")
    if cfg.demo.train:
        train_and_evaluate(cfg, run_dir())


def train_and_evaluate(cfg: DictConfig, directory) -> None:
    """The smoke preset's training in ``directory/train``, then its pursuer against rash."""
    from hydra import compose

    from pebs.baselines.learned import LearnedPlayer
    from pebs.baselines.scripted import make_player
    from pebs.evaluation import play_episodes, summarize
    from pebs.io import atomic_write_json
    from pebs.players import add_player_transforms
    from pebs.trainer import run_training

    train_cfg = compose(config_name="train", overrides=[f"experiment={cfg.demo.train_preset}"])
    train_dir = directory / "train"
    trainer = run_training(train_cfg, train_dir)
    env = make_env(train_cfg.env, batch_size=min(cfg.demo.eval_episodes, 20), split="test", n_vertices=40,
                   n_reflex=15, n_reflex_max=20, pool_size=cfg.demo.eval_episodes, polygon_order="sequential")
    config = env.base_env.config
    pursuer = LearnedPlayer("pursuer", env.base_env.bank, config, checkpoint=str(train_dir))
    evader = make_player("evader", "rash", env.base_env.bank, config, seed=1)
    add_player_transforms(env, pursuer, evader)
    episodes, _ = play_episodes(env, pursuer, evader, cfg.demo.eval_episodes, seed=0, progress=False)
    summary = summarize(episodes)
    summary["pursuer_belief_iou"] = pursuer.belief_iou
    atomic_write_json(directory / "eval_learned_vs_rash.json", summary)
    print(f"trained {trainer.epoch} epochs ({trainer.env_steps} env-steps); learned pursuer vs rash on "
          f"{summary['episodes']} unseen polygons: SR {summary['success_rate']:.2f}, CT {summary['capture_time']:.2f}")
    print(f"results: {directory}")
    print(f"  Fig. 3 images: {directory / cfg.demo.out}")
    print(f"  training: {train_dir} (checkpoints/, logs/ as CSV, learning_curves.png, belief_*.png)")
    print(f"  evaluation: {directory / 'eval_learned_vs_rash.json'}")


if __name__ == "__main__":
    main()
