"""Helpers shared by the scripted-player tests: hand-made banks, observations, the env's step,
a player built from its config."""

import hydra
import numpy as np
import shapely
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from pebs.config import EnvConfig
from pebs.envs.polygon_bank import PolygonBank
from pebs.world.motion import move_point

V = EnvConfig().step_length  # the env's default step length

# a comb of five teeth; shortest paths run along walls between reflex corners on y = 0.3
COMB = np.array(
    [
        (0.05, 0.05),
        (0.95, 0.05),
        (0.95, 0.9),
        (0.85, 0.9),
        (0.85, 0.3),
        (0.7, 0.3),
        (0.7, 0.8),
        (0.6, 0.8),
        (0.6, 0.3),
        (0.45, 0.3),
        (0.45, 0.95),
        (0.35, 0.95),
        (0.35, 0.3),
        (0.2, 0.3),
        (0.2, 0.7),
        (0.05, 0.7),
    ]
)


def hand_bank(*polygons):
    bank = PolygonBank(64)
    return bank, [bank.add(shapely.Polygon(p)) for p in polygons]


def observe(agent, own, visible, opponent, index, first):
    """One sub-env's tensordict as a player sees it (the opponent only when visible)."""
    obs = np.zeros((1, 5), dtype=np.float32)
    obs[0, 0:2] = own
    if visible:
        obs[0, 2] = 1.0
        obs[0, 3:5] = opponent
    return TensorDict(
        {
            (agent, "observation"): torch.from_numpy(obs),
            "polygon_index": torch.tensor([index]),
            "is_init": torch.tensor([[first]]),
        },
        batch_size=[1],
    )


def env_move(vertices, position, action, step_length=V):
    """The env's step for a float32 action ``[-1, 1]^2``."""
    target = (np.asarray(action, dtype=np.float64) + 1.0) * 0.5
    return np.array(move_point(vertices, float(position[0]), float(position[1]), target[0], target[1], step_length))


def instantiate_player(cfg, side, name, env):
    """The player that ``cfg``'s ``side`` group (composed from ``+<side>=<name>``) builds through
    Hydra for ``env``, as the apps build it."""
    params = OmegaConf.to_container(cfg[side], resolve=True)
    assert params.pop("name") == name
    return hydra.utils.instantiate(params, agent=side, bank=env.bank, env_config=env.config, seed=0, _convert_="all")
