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

``steering="straight"`` is the policy's target as the env's action, as in training.
Steering is a way of playing, not of learning: it changes nothing in training
(``train.play_steering`` says how the trained players play;
docs/notes/2026-12-16-what-makes-the-pursuer-learn.md measured it).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pebs.config import EnvConfig
from pebs.envs.polygon_bank import PolygonBank
from pebs.world.navigation import STUCK_TOLERANCE, PolygonCache, geodesic_step

__all__ = ["STEERINGS", "GeodesicSteering", "check_steering"]

#: the ways a learned player's target point is played (see the module docstring)
STEERINGS = ("straight", "geodesic")


def check_steering(value, key: str) -> str:
    """``value`` if it names a steering, else a one-sentence error naming ``key``."""
    if value not in STEERINGS:
        raise ValueError(f"{key}={value!r} is not a steering; use {' or '.join(STEERINGS)}.")
    return value


class GeodesicSteering(TensorDictModuleBase):
    """Rewrites ``(agent, "action")`` ``[B, 2]`` (a target point ``p`` as ``2 p - 1``) into the
    step along the geodesic towards ``p`` (same form), for each sub-env of a batch.

    Reads ``(agent, "observation")`` (own position, unit-square units), ``"polygon_index"``
    and ``"is_init"``; keeps, per sub-env, the own position at the previous call and whether
    its waypoint lay away from it (then a position that did not change is stuck: against a
    wall, or on a corner the path starts on).
    Call it once per move, after the policy (and after any holding of the target).
    """

    def __init__(self, agent: str, bank: PolygonBank, env_config: EnvConfig):
        super().__init__()
        self.agent = agent
        self.cache = PolygonCache.for_bank(bank)
        # one env.step moves env.action_repeat steps towards the same target: plan that far
        self.step_length = float(env_config.step_length) * int(env_config.action_repeat)
        self.in_keys = [(agent, "action"), (agent, "observation"), "polygon_index", "is_init"]
        self.out_keys = [(agent, "action")]
        self._last_position: np.ndarray | None = None  # (B, 2)
        self._wanted_move: np.ndarray | None = None  # (B,) bool

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        action = td.get((self.agent, "action"))
        targets = (action.detach().cpu().numpy().astype(np.float64).reshape(-1, 2) + 1.0) / 2.0
        own = td.get((self.agent, "observation")).detach().cpu().numpy().astype(np.float64).reshape(-1, 5)[:, 0:2]
        index = td.get("polygon_index").cpu().numpy().reshape(-1)
        fresh = td.get("is_init").cpu().numpy().reshape(-1).astype(bool)
        n = targets.shape[0]
        if self._last_position is None or self._last_position.shape[0] != n:
            self._last_position, self._wanted_move = own.copy(), np.zeros(n, bool)
        stuck = self._wanted_move & ~fresh & (np.hypot(*(own - self._last_position).T) < STUCK_TOLERANCE)
        steps = targets.copy()
        for b in range(n):
            if np.hypot(*(targets[b] - own[b])) > 1e-6:
                steps[b] = geodesic_step(
                    self.cache.get(int(index[b])), own[b], targets[b], self.step_length, stuck=bool(stuck[b])
                )
        self._last_position = own
        # the waypoint, not the step: a step that goes nowhere (a corner the path starts on) is
        # stuck too, and the next move aims back into W
        self._wanted_move = np.hypot(*(targets - own).T) > 1e-6
        out = np.clip(2.0 * steps - 1.0, -1.0, 1.0).astype(np.float32)
        td.set((self.agent, "action"), torch.from_numpy(out).reshape(action.shape).to(action.device))
        return td
