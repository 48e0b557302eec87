"""The game as single-agent Gymnasium envs: one side learns, a pebs player plays the other.

``import pebs.envs.gymnasium`` registers

- ``pebs/Evader-v0``: you play the evader against a scripted pursuer (``"rls"`` by default);
- ``pebs/Pursuer-v0``: you play the pursuer against a scripted evader (``"rash"`` by default).

``gymnasium.make("pebs/Evader-v0", opponent=..., **env_overrides)``; or, without the import,
``gymnasium.make("pebs.envs.gymnasium:pebs/Evader-v0")``, which imports this module first.
Registration is on import: Gymnasium 1.x loads no ``gymnasium.envs`` entry points (its
``gymnasium.envs`` registers its own envs only), so a packaging entry point would register
nothing.

The observation, action, reward, ends, seeding and rendering are the PettingZoo env's for your
side (:mod:`pebs.envs.pettingzoo`, whose docstring gives them: a ``Dict`` of the float32
5-vector and the uint8 ``(3, R, R)`` images, a ``Box(-1, 1, (2,))`` target point clipped to
the box, the zero-sum reward as a Python float, terminated at capture and truncated at
``max_steps`` as Python bools). The opponent acts through
:class:`~pebs.envs.pettingzoo.ParallelPlayer` on the same observation step as you, as in
``pebs-eval``; ``reset(seed=s)`` seeds the game and, from the env's ``np_random``, the
opponent, so a seeded episode repeats move for move.
"""

from __future__ import annotations

import gymnasium
import numpy as np

from pebs.envs.pettingzoo import RENDER_MODES, ParallelPlayer, PursuitEvasionParallelEnv

__all__ = ["SingleAgentEnv", "EVADER_ID", "PURSUER_ID", "DEFAULT_OPPONENTS", "register_envs"]

EVADER_ID = "pebs/Evader-v0"
PURSUER_ID = "pebs/Pursuer-v0"
#: the opponent when none is given, by the side you play (the evader meets RLS, the pursuer the rash evader)
DEFAULT_OPPONENTS = {"evader": "rls", "pursuer": "rash"}
_OTHER = {"pursuer": "evader", "evader": "pursuer"}


class SingleAgentEnv(gymnasium.Env):
    """One side of the game (``agent``) against a pebs player on the other.

    Args:
        agent: the side you play, ``"evader"`` (``pebs/Evader-v0``) or ``"pursuer"``
            (``pebs/Pursuer-v0``).
        opponent: the other side's player: a registered scripted player of that side
            (:data:`~pebs.baselines.scripted.PURSUERS` / :data:`~pebs.baselines.scripted.EVADERS`)
            or a learned player's directory (exported by pebs-export, e.g.
            ``results/quick/players/sac_pebs_seed0``, or a pebs-train run dir; set the
            ``resolution`` it was trained at). None: :data:`DEFAULT_OPPONENTS`.
        opponent_params: the opponent's parameters (a scripted player's ``Params`` fields;
            :class:`~pebs.baselines.learned.LearnedPlayer` keywords for a learned one).
        render_mode: None, ``"rgb_array"`` or ``"human"``.
        **env_overrides: :class:`~pebs.config.EnvConfig` fields except ``batch_size``.

    ``metadata["render_modes"]`` lists ``"human"`` only where a window can open
    (:func:`~pebs.envs.pettingzoo.render_modes`; the class lists every mode there is).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": PursuitEvasionParallelEnv.metadata["render_fps"]}

    def __init__(
        self,
        agent: str = "evader",
        opponent: str | None = None,
        opponent_params: dict | None = None,
        render_mode: str | None = None,
        **env_overrides,
    ):
        if agent not in _OTHER:
            raise ValueError(f"agent={agent!r} is not a side; use 'pursuer' or 'evader'.")
        self.agent, self.opponent_agent = agent, _OTHER[agent]
        self.game = PursuitEvasionParallelEnv(render_mode=render_mode, **env_overrides)
        opponent = DEFAULT_OPPONENTS[agent] if opponent is None else opponent
        self.opponent = ParallelPlayer(self.game, self.opponent_agent, opponent, **(opponent_params or {}))
        self.observation_space = self.game.observation_space(agent)
        self.action_space = self.game.action_space(agent)
        self.metadata = self.game.metadata
        self.render_mode = render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new game: ``(observation, info)``. ``seed`` seeds the game's polygon draws and
        start positions and the opponent's randomness; ``options`` is accepted and unused."""
        super().reset(seed=seed)
        if seed is not None:
            self.opponent.seed(int(self.np_random.integers(np.iinfo(np.int64).max)))
        observations, infos = self.game.reset(seed=seed, options=options)
        return observations[self.agent], infos[self.agent]

    def step(self, action):
        """Your move and the opponent's, at once: ``(observation, reward, terminated, truncated,
        info)``, reward a float, terminated (capture) and truncated (timeout) bools."""
        actions = {self.opponent_agent: self.opponent.act(), self.agent: action}
        observations, rewards, terminations, truncations, infos = self.game.step(actions)
        return (
            observations[self.agent],
            rewards[self.agent],
            terminations[self.agent],
            truncations[self.agent],
            infos[self.agent],
        )

    def render(self):
        """See :meth:`~pebs.envs.pettingzoo.PursuitEvasionParallelEnv.render`."""
        return self.game.render()

    def close(self) -> None:
        self.game.close()


def register_envs() -> None:
    """Register :data:`EVADER_ID` and :data:`PURSUER_ID` (once; a second call does nothing)."""
    for env_id, agent in ((EVADER_ID, "evader"), (PURSUER_ID, "pursuer")):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"{__name__}:SingleAgentEnv", kwargs={"agent": agent})


register_envs()
