"""How a learned player's target point becomes the env's action when it plays.

The env (SPEC §2) moves a player straight towards its target point and a wall stops the
step, so a sampled target behind a wall costs a move spent against it. With
``steering="geodesic"`` the policy's target point is a *waypoint* instead: each move the
player steps along the shortest path in W towards it, with the controller the scripted
players walk their own goals with (:func:`~pebs.world.navigation.geodesic_step`: corners
rounded, a player stuck against a wall aimed back into W). The player still reads only its
own observation and the map (``"polygon_index"``), as the scripted players do; a waypoint
in sight within a step is the env's action unchanged, so an expert's step (always in sight)
means the same to both.

``steering="straight"`` is the policy's target as the env's action. The env can walk the
same way inside its own moves (``env.steering=geodesic``, SPEC §2's game unchanged: the
controller reads only the player's observation and the map), so that a player trained there
learns waypoints, not straight-line targets (``sac_pebs_waypoint``); both use one
:class:`~pebs.world.navigation.GeodesicController`. Otherwise steering is a way of playing,
not of learning (``train.play_steering`` says how the trained players play;
docs/notes/2026-12-16-what-makes-the-pursuer-learn.md measured it).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pebs.config import EnvConfig
from pebs.envs.polygon_bank import PolygonBank
from pebs.world.navigation import GeodesicController, PolygonCache

__all__ = ["GeodesicSteering"]


class GeodesicSteering(TensorDictModuleBase):
    """Rewrites ``(agent, "action")`` ``[B, 2]`` (a target point ``p`` as ``2 p - 1``) into the
    step along the geodesic towards ``p`` (same form), for each sub-env of a batch, with a
    :class:`~pebs.world.navigation.GeodesicController` (which keeps, per sub-env, what tells a
    stuck player).

    Reads ``(agent, "observation")`` (own position, unit-square units), ``"polygon_index"``
    and ``"is_init"`` (an episode's first move). Call it once per move, after the policy (and
    after any holding of the target).
    """

    def __init__(self, agent: str, bank: PolygonBank, env_config: EnvConfig):
        super().__init__()
        self.agent = agent
        # one env.step moves env.action_repeat steps towards the same target: plan that far
        step_length = float(env_config.step_length) * int(env_config.action_repeat)
        self.controller = GeodesicController(PolygonCache.for_bank(bank), step_length)
        self.in_keys = [(agent, "action"), (agent, "observation"), "polygon_index", "is_init"]
        self.out_keys = [(agent, "action")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        action = td.get((self.agent, "action"))
        targets = (action.detach().cpu().numpy().astype(np.float64).reshape(-1, 2) + 1.0) / 2.0
        own = td.get((self.agent, "observation")).detach().cpu().numpy().astype(np.float64).reshape(-1, 5)[:, 0:2]
        index = td.get("polygon_index").cpu().numpy().reshape(-1)
        episode_start = td.get("is_init").cpu().numpy().reshape(-1).astype(bool)
        steps = self.controller.steps(targets, own, index, episode_start)
        out = np.clip(2.0 * steps - 1.0, -1.0, 1.0).astype(np.float32)
        td.set((self.agent, "action"), torch.from_numpy(out).reshape(action.shape).to(action.device))
        return td
