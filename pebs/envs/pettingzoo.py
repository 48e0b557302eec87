"""The game as a PettingZoo environment: ``parallel_env`` (a ``ParallelEnv``) and ``env`` (AEC).

One game (batch size 1) of the TorchRL env :func:`pebs.envs.pursuit_evasion.make_env`
underneath, with its defaults (:class:`~pebs.config.EnvConfig`, ``conf/env/default.yaml``);
``env_overrides`` are EnvConfig fields. Agents ``"pursuer"`` and ``"evader"``, acting at once:

- observation, per agent, a ``Dict``: ``"observation"`` float32 ``(5,)`` in [0, 1], [own x,
  own y, visible flag, opponent x, opponent y], the opponent's coordinates zero when not
  visible (unit-square units); ``"pixels"`` uint8 ``(3, R, R)`` in {0, 255}, channels [free
  space I(W), own position I(self), contaminated region I(C)] (the env's images, 0/1 there,
  scaled by 255 as image observations usually are), pixel (row i, column j) centred at
  ``x = (j + .5) / R``, ``y = (i + .5) / R`` (rows follow y: row 0 is the bottom);
- action ``Box(-1, 1, (2,), float32)``: a target point ``p`` as ``2 p - 1``; the player
  steps ``min(v, distance)`` towards it. An action outside the box is clipped to it, each
  coordinate on its own, as the TorchRL env does (a target beyond the square moves to the
  square's nearest point; refusing it would break agents that sample an unbounded Gaussian
  and rely on the env's clip); a NaN or infinite one is refused;
- reward: zero-sum, the pursuer ``capture_reward`` on the capture step and
  ``-time_penalty`` on every other one, the evader the negative;
- both agents leave ``agents`` together, terminated at capture (the pursuer won) or
  truncated at ``max_steps`` (the evader won);
- ``state()`` float32 ``(5,)``: [pursuer x, y, evader x, y, t / T], the true state;
- ``reset(seed=s)`` seeds the polygon draws and start positions (a later ``reset()``
  continues that stream); ``render_mode="rgb_array"``: ``render()`` returns a uint8
  ``(H, W, 3)`` picture (:meth:`~pebs.envs.pursuit_evasion.PursuitEvasionEnv.render`);
  ``"human"``: every reset and step shows it in a matplotlib window.

A pebs player, scripted or learned, plays a side through :class:`ParallelPlayer`. Playing
the committed learned pursuer against random evader moves (``examples/pettingzoo_loop.py``,
run from the repository root)::

    from pebs.envs.pettingzoo import ParallelPlayer, parallel_env

    env = parallel_env(resolution=64)  # the resolution the player was trained at
    pursuer = ParallelPlayer(env, "pursuer", "results/quick/players/sac_pebs_seed0")
    observations, infos = env.reset(seed=0)
    while env.agents:
        actions = {"pursuer": pursuer.act(), "evader": env.action_space("evader").sample()}
        observations, rewards, terminations, truncations, infos = env.step(actions)
    print("the pursuer won" if terminations["pursuer"] else "the evader won")
"""

from __future__ import annotations

import os
import sys

import gymnasium
import numpy as np
import torch
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from pebs.envs.pursuit_evasion import AGENTS, as_env_config, make_env

__all__ = ["PursuitEvasionParallelEnv", "ParallelPlayer", "parallel_env", "env", "RENDER_MODES", "PIXEL_SCALE"]

#: the render modes there are (``"human"`` only where a window can open: :func:`render_modes`)
RENDER_MODES = ("rgb_array", "human")
#: the observation's pixels are the env's 0/1 images times this
PIXEL_SCALE = 255
# matplotlib backends that open a window, tried in this order when pyplot's draws to files only
_WINDOW_BACKENDS = ("macosx", "qtagg", "gtk4agg", "gtk3agg", "tkagg", "wxagg")


def display_missing() -> bool:
    """Whether no window can open here: Linux and the BSDs without X11 or Wayland (neither
    ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set); macOS and Windows always have a display."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return False


def render_modes() -> tuple[str, ...]:
    """The render modes this machine supports: ``"human"`` needs a display."""
    return RENDER_MODES if not display_missing() else ("rgb_array",)


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode={render_mode!r} is not a render mode of this env; use None, "
            f"{' or '.join(repr(m) for m in RENDER_MODES)}."
        )
    if render_mode == "human" and display_missing():
        raise ValueError(
            "render_mode='human' opens a matplotlib window but this machine has no display "
            "(neither DISPLAY nor WAYLAND_DISPLAY is set); use render_mode='rgb_array'."
        )


def _window_backend() -> None:
    """Make pyplot draw in windows: keep its backend if it opens them, else switch to the first
    window backend that loads (pyplot may be on a file-only one: :mod:`pebs.plots` picks Agg)."""
    import matplotlib
    import matplotlib.pyplot as plt

    if matplotlib.get_backend().lower() in _WINDOW_BACKENDS:
        return
    for name in _WINDOW_BACKENDS:
        try:
            plt.switch_backend(name)
            return
        except (ImportError, RuntimeError):
            continue
    raise ValueError(
        "render_mode='human' needs a matplotlib window backend (Qt, GTK, Tk, wx or macOS) and none "
        "loads here; install one (e.g. PyQt6) or use render_mode='rgb_array'."
    )


class PursuitEvasionParallelEnv(ParallelEnv):
    """The game for PettingZoo (the module docstring gives its spaces, rewards and ends).

    Args:
        render_mode: None, ``"rgb_array"`` or ``"human"`` (needs a display and a matplotlib
            window backend); anything else is refused here.
        **env_overrides: :class:`~pebs.config.EnvConfig` fields (``resolution=64``,
            ``max_steps=50``, ``full_visibility=True``, ...), except ``batch_size`` (one game).

    Attributes:
        torchrl_env: the TorchRL env underneath (batch size 1), with its image transform.
    """

    metadata = {
        "name": "pebs_pursuit_evasion_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, **env_overrides):
        _check_render_mode(render_mode)
        if env_overrides.get("batch_size", 1) != 1:
            raise ValueError(
                f"batch_size={env_overrides['batch_size']} does not apply: the PettingZoo env plays one "
                f"game; use pebs.envs.pursuit_evasion.make_env for a batch of games."
            )
        config = as_env_config(**{**env_overrides, "batch_size": 1})
        if render_mode == "human":
            _window_backend()
        self.metadata = {**type(self).metadata, "render_modes": list(render_modes())}
        self.render_mode = render_mode
        self.torchrl_env = make_env(config)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        r = config.resolution
        self.observation_spaces = {
            agent: gymnasium.spaces.Dict(
                {
                    "observation": gymnasium.spaces.Box(0.0, 1.0, (5,), np.float32),
                    "pixels": gymnasium.spaces.Box(0, PIXEL_SCALE, (3, r, r), np.uint8),
                }
            )
            for agent in AGENTS
        }
        self.action_spaces = {agent: gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32) for agent in AGENTS}
        self.state_space = gymnasium.spaces.Box(0.0, 1.0, (5,), np.float32)
        self._td = None
        self._window = None  # (figure, image) of render_mode="human"

    def observation_space(self, agent: str) -> gymnasium.spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    @property
    def tensordict(self):
        """The TorchRL tensordict of the current observation (batch size 1; None before the
        first reset): what the pebs players read, and where :meth:`step` writes the actions."""
        return self._td

    def reset(self, seed: int | None = None, options: dict | None = None):
        """A new game: ``(observations, infos)``. ``seed`` seeds the env's generator (polygon
        draws, start positions; a sequential pool restarts at its first polygon); ``options``
        is accepted and unused."""
        if seed is not None:
            self.torchrl_env.set_seed(int(seed))
            self.torchrl_env.base_env.restart_sequential_order()
        self._td = self.torchrl_env.reset()
        self.agents = list(self.possible_agents)
        self._show()
        return self._observations(self._td), {agent: {} for agent in self.agents}

    def step(self, actions: dict):
        """Both agents move at once: ``(observations, rewards, terminations, truncations, infos)``
        keyed by agent (float rewards, bool flags); ``actions`` maps each agent to its target
        point, clipped to ``[-1, 1]^2`` (see the module docstring)."""
        if self._td is None:
            raise ValueError("call reset() before step().")
        if not self.agents:
            raise ValueError("the game is over (capture or timeout); call reset() to start another.")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"step() needs an action for every agent in env.agents; {', '.join(missing)} got none.")
        for agent in self.agents:
            action = np.asarray(actions[agent], dtype=np.float32)
            if action.shape != (2,):
                raise ValueError(
                    f"the {agent}'s action has shape {action.shape}; give a target point of shape (2,) in [-1, 1]."
                )
            self._td.set((agent, "action"), torch.from_numpy(action.copy()).unsqueeze(0))
        nxt = self.torchrl_env.step(self._td)["next"]
        self._td = nxt
        rewards = {agent: float(nxt[agent, "reward"].item()) for agent in self.agents}
        terminated, truncated = bool(nxt["terminated"].item()), bool(nxt["truncated"].item())
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        infos = {agent: {} for agent in self.agents}
        observations = self._observations(nxt)
        if terminated or truncated:
            self.agents = []
        self._show()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """float32 ``(5,)``: [pursuer x, y, evader x, y, t / T], the true state now."""
        if self._td is None:
            raise ValueError("call reset() before state().")
        return self._td["state"][0].cpu().numpy().copy()

    def render(self) -> np.ndarray | None:
        """``"rgb_array"``: the game now as a uint8 ``(H, W, 3)`` picture, north up (see
        :meth:`~pebs.envs.pursuit_evasion.PursuitEvasionEnv.render`); ``"human"``: shown in
        the window, returns None; no render mode: a warning, None."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() was called without a render mode; pass render_mode='rgb_array' or 'human' to the env."
            )
            return None
        if self._td is None:
            raise ValueError("call reset() before render().")
        if self.render_mode == "human":
            self._show()
            return None
        return self.torchrl_env.render("rgb_array")

    def _show(self) -> None:
        """render_mode="human": draw the game now in the window (opened, or reopened when closed)."""
        if self.render_mode != "human":
            return
        import matplotlib.pyplot as plt

        picture = self.torchrl_env.render("rgb_array")
        if self._window is None or not plt.fignum_exists(self._window[0].number):
            figure, axes = plt.subplots(num="pebs: pursuit-evasion")
            axes.set_axis_off()
            self._window = (figure, axes.imshow(picture))
            plt.show(block=False)
        else:
            self._window[1].set_data(picture)
        plt.pause(1.0 / self.metadata["render_fps"])

    def close(self) -> None:
        """Close the window of render_mode="human" (the env itself holds nothing to release)."""
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None

    def _observations(self, td) -> dict:
        return {
            agent: {
                "observation": td[agent, "observation"][0].cpu().numpy().copy(),
                "pixels": td[agent, "pixels"][0].cpu().numpy() * np.uint8(PIXEL_SCALE),
            }
            for agent in self.agents
        }


class ParallelPlayer:
    """A pebs player, scripted or learned, playing one side of a :class:`PursuitEvasionParallelEnv`.

    It acts from the env's current TorchRL tensordict (:attr:`~PursuitEvasionParallelEnv.tensordict`),
    not from the PettingZoo observation, and needs the env for that: the players act on
    tensordicts (as in ``pebs-eval``), and besides the agent's own observation and images,
    which the PettingZoo observation holds too, they read the map (``"polygon_index"``,
    public: the scripted players and a learned player's geodesic steering walk shortest
    paths in the exact polygon, which the free-space pixels only approximate) and the
    episode-start flag (``"is_init"``; players with memory reset there). Nothing else: no
    opponent key, no ``"state"``. So it plays exactly as in ``pebs-eval``.

    Args:
        env: the env it plays in.
        agent: ``"pursuer"`` or ``"evader"``.
        player: a registered scripted player of that side (``"rls"``, ``"rash"``, ...) or a
            learned player's directory (exported by pebs-export, or a pebs-train run dir);
            a learned player needs the env's ``resolution`` to be the one it was trained at.
        seed: seed of its randomness (a scripted player's generator; a learned player samples
            its actions from a torch generator of its own, so the caller's stream is untouched).
        **params: the player's parameters (a scripted player's ``Params`` fields; for a learned
            one :class:`~pebs.baselines.learned.LearnedPlayer` keywords, e.g. ``deterministic``).

    Build it before the env's first reset (a recurrent player adds a transform to the env),
    and call :meth:`act` once per step.
    """

    def __init__(self, env: PursuitEvasionParallelEnv, agent: str, player: str, seed: int = 0, **params):
        from pebs.baselines.scripted import ScriptedPlayer
        from pebs.players import add_player_transforms, player_from_name

        self.env, self.agent, self.name, self.params = env, agent, str(player), params
        self.player = player_from_name(agent, self.name, env.torchrl_env, seed=seed, **params)
        self._scripted = isinstance(self.player, ScriptedPlayer)
        if self.player.env_transforms():
            if env.tensordict is not None:
                raise ValueError(
                    f"the {agent} {self.name!r} adds a transform to the env; build it before the env's first reset()."
                )
            add_player_transforms(env.torchrl_env, self.player)
        self._torch_state = torch.Generator().manual_seed(int(seed)).get_state()

    def seed(self, seed: int) -> None:
        """Restart its randomness, as if it were built with ``seed`` (at a reset)."""
        from pebs.players import player_from_name

        self._torch_state = torch.Generator().manual_seed(int(seed)).get_state()
        if self._scripted:  # a new one: its generator seeded, its memory empty (reset at is_init anyway)
            self.player = player_from_name(self.agent, self.name, self.env.torchrl_env, seed=seed, **self.params)

    def act(self) -> np.ndarray:
        """Its action for the env's current observation: float32 ``(2,)`` in ``[-1, 1]``, a
        target point as ``2 p - 1``."""
        td = self.env.tensordict
        if td is None:
            raise ValueError(f"the {self.agent} has no observation to act on; call env.reset() first.")
        if self.agent not in self.env.agents:
            raise ValueError("the game is over (capture or timeout); call env.reset() to start another.")
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self._torch_state)
            td = self.player(td)
            self._torch_state = torch.get_rng_state()
        return td.get((self.agent, "action"))[0].detach().cpu().numpy().astype(np.float32)


def parallel_env(render_mode: str | None = None, **env_overrides) -> PursuitEvasionParallelEnv:
    """The game as a PettingZoo ``ParallelEnv`` (see :class:`PursuitEvasionParallelEnv`)."""
    return PursuitEvasionParallelEnv(render_mode=render_mode, **env_overrides)


def env(**kwargs):
    """The game as a PettingZoo AEC env (``parallel_to_aec`` of :func:`parallel_env`): the
    pursuer acts, then the evader, and both move once the evader has acted."""
    return parallel_to_aec(parallel_env(**kwargs))
