"""``pebs-demo``: one short episode with random players; saves the image channels (Fig. 3)."""
from __future__ import annotations

import hydra
import torch
from omegaconf import DictConfig

import pebs.config  # noqa: F401  (registers the schemas)
from pebs.cli.common import CONFIG_PATH, run_dir, user_errors_are_one_line
from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.plots import image_channels_figure


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="demo")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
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


if __name__ == "__main__":
    main()
