"""The batched pursuit-evasion env (TorchRL ``EnvBase``), SPEC §2-4.

Keys (B = batch size, R = resolution, W = ceil(R / 64)); ``agent`` is ``"pursuer"`` or
``"evader"``:

- ``(agent, "observation")`` float32 ``[B, 5]``: [own x, own y, visible flag, opponent x,
  opponent y], the opponent's coordinates zero when not visible (unit-square units).
- ``(agent, "contaminated")`` int64 ``[B, R, W]``: the bit-packed region where the opponent
  may be (bits as in :mod:`pebs.world.raster`). Compact on purpose: the
  :class:`~pebs.envs.transforms.BeliefImages` transform turns it into ``(agent, "pixels")``.
- ``(agent, "action")`` float32 ``[B, 2]`` in ``[-1, 1]``: a target point, mapped to
  ``[0, 1]^2``; the player steps ``min(v, distance)`` towards it.
- ``(agent, "reward")`` float32 ``[B, 1]``: zero-sum. The pursuer gets ``capture_reward``
  on the capture step and ``-time_penalty`` on every other step; the evader the negative.
  With the defaults a pursuer's return lies in [-1, 1]: -1 for a timeout. Optional
  shaping: ``clearing_reward`` times the share of the free space by which the pursuer's
  contaminated region shrank this step (it telescopes over an episode, so it adds at most
  ``clearing_reward`` in total). ``exploration_reward`` instead pays only for pixels of W
  that leave the pursuer's region for the first time in the episode (at most
  ``exploration_reward`` an episode, never negative: leaving a place costs nothing).
- ``action_repeat`` k > 1: one ``env.step`` holds the actions for k moves (each move is a
  full SPEC §2 time step: sight, capture, regions), stopping early at capture or timeout;
  the reward is the sum over those moves and T still counts moves. Learned players decide
  every k moves (their decision interval); k = 1 is the game of the SPEC.
- ``steering="geodesic"``: each move walks a player towards its target point along the shortest
  path in W (:class:`~pebs.world.navigation.GeodesicController`, the controller a learned
  player's ``steering="geodesic"`` plays with, reading only its observed float32 position and
  the map) instead of straight at it; the target is then a waypoint. The rules of a move are
  unchanged: a target in sight within a step is the move itself. ``"straight"`` is SPEC §2.
- ``(agent, "done" | "terminated" | "truncated")`` bool ``[B, 1]``, equal for both agents and
  the root: terminated on capture, truncated at ``max_steps``.
- ``"polygon_index"`` int64 ``[B]``: the sub-env's polygon in :attr:`PursuitEvasionEnv.bank`.
- ``"is_init"`` bool ``[B, 1]``: True on the first observation of an episode (players with
  memory, scripted or recurrent, reset there).
- ``"state"`` float32 ``[B, 5]``: [pursuer x, y, evader x, y, t / T], the true state, for
  centralised critics and analysis only; players must not read it.

:meth:`PursuitEvasionEnv.render` draws one sub-env as an RGB picture (the PettingZoo and
Gymnasium views' ``render_mode="rgb_array"``); it reads the env and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import shapely
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from pebs.config import EnvConfig
from pebs.envs.dynamics import observation_kernel, reset_kernel, step_kernel
from pebs.envs.polygon_bank import PolygonBank
from pebs.world.navigation import GeodesicController, PolygonCache, check_steering
from pebs.world.raster import n_words

AGENTS = ("pursuer", "evader")
# Candidate start points drawn per reset; acceptance is area(W) * P(hidden) ~ 0.2 at worst.
_START_CANDIDATES = 256
# Seed offsets keep the train and test polygon streams disjoint (index < 2**32).
_SPLIT_SEED_OFFSET = {"train": 0, "test": 1 << 40}
# render(): colours (RGB) and the smallest side of the picture (pixels); the players are
# matplotlib's tab:red / tab:blue, their colours in pebs.plots
RENDER_COLOURS = {
    "wall": (64, 64, 64),
    "free": (255, 255, 255),
    "contaminated": (253, 208, 162),
    "pursuer": (214, 39, 40),
    "evader": (31, 119, 180),
}
RENDER_MIN_SIDE = 256


def growth_steps(config: EnvConfig, resolution: int) -> int:
    """Pixel steps the contaminated region grows per move: the opponent moves at most v, i.e.
    v * R pixels, plus the config's safety margin."""
    return int(math.ceil(config.step_length * resolution + config.growth_margin_px))


def region_pixels(bits: np.ndarray) -> np.ndarray:
    """Pixels set in each bit-packed region ``(B, R, W)`` -> ``(B,)`` int64 (signed: differences)."""
    return np.bitwise_count(bits).sum(axis=(1, 2), dtype=np.int64)


def polygon_seed(split: str, seed: int, index: int) -> int:
    """Seed of the ``index``-th polygon of a split's stream (disjoint across splits)."""
    if split not in _SPLIT_SEED_OFFSET:
        raise ValueError(f"env.split={split!r} is not a polygon stream; use 'train' or 'test'.")
    return _SPLIT_SEED_OFFSET[split] + (seed << 32) + index


class PursuitEvasionEnv(EnvBase):
    """B sub-envs, each with its own polygon, stepped together by compiled kernels.

    Args:
        config: the env's :class:`~pebs.config.EnvConfig`.
        bank: a shared :class:`PolygonBank` (one is made if omitted).
    """

    batch_locked = True

    def __init__(self, config: EnvConfig, bank: PolygonBank | None = None):
        self.config = config
        super().__init__(device=config.device, batch_size=torch.Size([config.batch_size]))
        self.bank = bank if bank is not None else PolygonBank(config.resolution)
        if self.bank.resolution != config.resolution:
            raise ValueError("the polygon bank's resolution differs from env.resolution")
        if config.action_repeat < 1:
            raise ValueError(f"env.action_repeat={config.action_repeat} must be at least 1 (moves per env.step).")
        check_steering(config.steering, "env.steering")
        self.resolution = config.resolution
        b = config.batch_size
        self._rng = np.random.default_rng(config.seed)
        self._positions = np.zeros((b, 2, 2), dtype=np.float64)
        self._contaminated = np.zeros((b, 2, self.resolution, n_words(self.resolution)), dtype=np.uint64)
        self._sight = np.zeros(b, dtype=np.bool_)
        # pixels of W the pursuer has had out of its region at some step of this episode
        self._explored = np.zeros((b, self.resolution, n_words(self.resolution)), dtype=np.uint64)
        self._steps = np.zeros(b, dtype=np.int64)
        self._polygon_index = np.zeros(b, dtype=np.int64)
        # env.steering=geodesic: one controller per player, and the rows whose next move is an
        # episode's first (the "is_init" a steered player in play reads)
        self._controllers: list[GeodesicController] | None = None
        if config.steering == "geodesic":
            self._controllers = [
                GeodesicController(PolygonCache.for_bank(self.bank), config.step_length) for _ in AGENTS
            ]
            self._episode_start = np.ones(b, dtype=np.bool_)
        self._next_sequential = 0
        self.growth_steps = growth_steps(config, self.resolution)
        self.pool: np.ndarray = np.zeros(0, dtype=np.int64)
        self._pool_reflex: int | None = None
        self._make_specs()
        self._build_pool()

    # ------------------------------------------------------------------ polygons
    def _build_pool(self) -> None:
        cfg = self.config
        if cfg.polygon_file and cfg.map_set:
            raise ValueError("set env.polygon_file or env.map_set, not both")
        if cfg.polygon_file:
            from pebs.world.polygons import load_polygon

            self.pool = np.array([self.bank.add(load_polygon(cfg.polygon_file), name=str(cfg.polygon_file))])
        elif cfg.map_set:
            from pebs.world.floorplans import load_map_set

            self.pool = np.array([self.bank.add(p, name=n) for n, p in load_map_set(cfg.map_set)])
        else:
            self.set_n_reflex(cfg.n_reflex, cfg.n_reflex_max)

    def set_n_reflex(self, n_reflex: int, n_reflex_max: int | None = None) -> None:
        """Switch the random-polygon pool to another reflex count (the curriculum's knob).

        Sub-envs keep their polygon until their next reset.
        """
        from pebs.world.polygons import random_polygon

        cfg = self.config
        if cfg.polygon_file or cfg.map_set:
            raise ValueError("the curriculum needs random polygons, but env.polygon_file/map_set is set")
        hi = n_reflex if n_reflex_max is None else n_reflex_max
        if hi < n_reflex:
            raise ValueError(f"env.n_reflex_max={hi} is below env.n_reflex={n_reflex}")
        indices = []
        for k in range(cfg.pool_size):
            seed = polygon_seed(cfg.split, cfg.seed, k)
            reflex = n_reflex if hi == n_reflex else int(np.random.default_rng(seed).integers(n_reflex, hi + 1))
            polygon = random_polygon(cfg.n_vertices, reflex, seed=seed, resolution=cfg.resolution)
            indices.append(self.bank.add(polygon, name=f"{cfg.split}_{cfg.n_vertices}v_{reflex}r_{k}"))
        self.pool = np.array(indices, dtype=np.int64)
        self._pool_reflex = n_reflex
        self._next_sequential = 0

    def polygon(self, env_index: int) -> shapely.Polygon:
        """The polygon sub-env ``env_index`` plays in now."""
        return self.bank.polygons[int(self._polygon_index[env_index])]

    # ------------------------------------------------------------------ public state
    @property
    def positions(self) -> np.ndarray:
        """``(B, 2, 2)`` float64 true positions now, ``[sub-env, player (pursuer, evader), (x, y)]``
        (a copy; the players observe float32 roundings of these)."""
        return self._positions.copy()

    @property
    def polygon_indices(self) -> np.ndarray:
        """``(B,)`` int64: each sub-env's polygon in :attr:`bank` now (a copy)."""
        return self._polygon_index.copy()

    @property
    def pool_reflex(self) -> int | None:
        """Reflex vertices of the current random-polygon pool (the curriculum stage), or None."""
        return self._pool_reflex

    def render(self, mode: str = "rgb_array", env_index: int = 0) -> np.ndarray:
        """A picture of sub-env ``env_index`` now: uint8 ``(H, W, 3)`` RGB, ``H = W = s * R``
        with ``s = ceil(RENDER_MIN_SIDE / R)`` screen pixels per raster pixel.

        North up: picture row 0 is the top of the unit square (y = 1) and column 0 is x = 0,
        i.e. the raster (rows follow y) flipped upside down. Drawn from the players' own image
        channels (:func:`~pebs.envs.transforms.render_images`, so in their pixels): walls
        (outside W) dark grey, free space white, the *pursuer's* contaminated region (where
        the evader may be, as far as the pursuer knows) light orange, each player its own-
        position disk (``self_radius_px``), pursuer red, evader blue (drawn last).
        """
        if mode != "rgb_array":
            raise ValueError(f"render(mode={mode!r}) is not a render mode of the env; use mode='rgb_array'.")
        if not 0 <= env_index < self.batch_size[0]:
            raise ValueError(f"render(env_index={env_index}) is not a sub-env; use 0 to {self.batch_size[0] - 1}.")
        from pebs.envs.transforms import render_images

        n_players = len(AGENTS)
        # one batch of both players' images, [player, channel (free, own disk, contaminated), R, R];
        # the pursuer's region both times
        index = torch.from_numpy(np.repeat(self._polygon_index[env_index], n_players))
        regions = torch.from_numpy(
            np.repeat(self._contaminated[env_index : env_index + 1, 0], n_players, axis=0).view(np.int64)
        )
        positions = torch.from_numpy(self._positions[env_index].copy())
        images = render_images(self.bank, index, regions, positions, self.config.self_radius_px).numpy().astype(bool)
        colours = {name: np.array(rgb, dtype=np.uint8) for name, rgb in RENDER_COLOURS.items()}
        picture = np.where(images[0, 0, ..., None], colours["free"], colours["wall"])
        picture[images[0, 0] & images[0, 2]] = colours["contaminated"]
        for k, agent in enumerate(AGENTS):
            picture[images[k, 1]] = colours[agent]
        scale = math.ceil(RENDER_MIN_SIDE / self.resolution)
        return np.ascontiguousarray(picture[::-1].repeat(scale, axis=0).repeat(scale, axis=1))

    def restart_sequential_order(self) -> None:
        """With ``polygon_order="sequential"``: the next reset draws from the pool's first
        polygon again (episode k of an evaluation plays on pool polygon k % len(pool))."""
        self._next_sequential = 0

    def rng_state(self) -> dict:
        """The state of the start-position / polygon-draw generator (for checkpoints)."""
        return self._rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b = self.batch_size
        r, w = self.resolution, n_words(self.resolution)
        dev = self.device
        obs, act, rew, done = {}, {}, {}, {}
        for agent in AGENTS:
            obs[agent] = Composite(
                observation=Unbounded(shape=(*b, 5), dtype=torch.float32, device=dev),
                contaminated=Unbounded(shape=(*b, r, w), dtype=torch.int64, device=dev),
                shape=b,
            )
            act[agent] = Composite(
                action=Bounded(low=-1.0, high=1.0, shape=(*b, 2), dtype=torch.float32, device=dev), shape=b
            )
            rew[agent] = Composite(reward=Unbounded(shape=(*b, 1), dtype=torch.float32, device=dev), shape=b)
            done[agent] = Composite(
                {
                    key: Categorical(2, shape=(*b, 1), dtype=torch.bool, device=dev)
                    for key in ("done", "terminated", "truncated")
                },
                shape=b,
            )
        self.observation_spec = Composite(
            **obs,
            polygon_index=Unbounded(shape=b, dtype=torch.int64, device=dev),
            state=Unbounded(shape=(*b, 5), dtype=torch.float32, device=dev),
            is_init=Categorical(2, shape=(*b, 1), dtype=torch.bool, device=dev),
            shape=b,
        )
        self.action_spec = Composite(**act, shape=b)
        self.reward_spec = Composite(**rew, shape=b)
        self.done_spec = Composite(
            **done,
            **{
                key: Categorical(2, shape=(*b, 1), dtype=torch.bool, device=dev)
                for key in ("done", "terminated", "truncated")
            },
            shape=b,
        )

    # ------------------------------------------------------------------ TorchRL API
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        return self.reset_rows(self._reset_mask(tensordict))

    def reset_rows(self, mask: np.ndarray) -> TensorDictBase:
        """Restart the sub-envs with ``mask[b]`` (bool ``(B,)``); the reset output of all B.

        Rows not restarted hold their current state, done flags False (the TorchRL reset
        contract; :class:`~pebs.envs.transforms.ImageEnv` merges the running flags back).
        """
        n = int(mask.sum())
        if n:
            if self.config.polygon_order == "sequential":
                picks = self.pool[(self._next_sequential + np.arange(n)) % len(self.pool)]
                self._next_sequential += n
            elif self.config.polygon_order == "random":
                picks = self.pool[self._rng.integers(0, len(self.pool), size=n)]
            else:
                raise ValueError(
                    f"env.polygon_order={self.config.polygon_order!r} is unknown; use 'random' or 'sequential'."
                )
            self._polygon_index[mask] = picks
            # drawn for the reset rows only (a partial reset usually restarts one or two)
            candidates = np.empty((self.batch_size[0], _START_CANDIDATES, 2))
            candidates[mask] = self._rng.random((n, _START_CANDIDATES, 2))
            bank = self.bank
            reset_kernel(
                bank.vertices,
                bank.n_vertices,
                bank.beyond_y,
                bank.free,
                bank.y_range,
                self._polygon_index,
                mask,
                candidates,
                self.config.hidden_start,
                self.config.min_start_distance,
                self.config.full_visibility,
                self.config.reveal_radius_px,
                self.config.window_halo_px,
                self._positions,
                self._contaminated,
                self._sight,
            )
            self._steps[mask] = 0
            if self._controllers is not None:
                self._episode_start[mask] = True
            if self.config.exploration_reward:
                self._explored[mask] = bank.free[self._polygon_index[mask]] & ~self._contaminated[mask, 0]
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        return self._observation_td(done, done, done, rewards=None, is_init=torch.from_numpy(mask).unsqueeze(-1))

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray:
        b = self.batch_size[0]
        if tensordict is None:
            return np.ones(b, dtype=np.bool_)
        for key in ("_reset", ("pursuer", "_reset"), ("evader", "_reset")):
            value = tensordict.get(key, None)
            if value is not None:
                return value.reshape(b).cpu().numpy().astype(np.bool_)
        return np.ones(b, dtype=np.bool_)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = np.stack(
            [tensordict.get((agent, "action")).detach().cpu().numpy().astype(np.float64) for agent in AGENTS],
            axis=1,
        )
        if not np.isfinite(actions).all():
            raise ValueError("an action contains NaN or inf; the policy must output finite target points")
        bank = self.bank
        cfg = self.config
        actions = np.clip(actions, -1.0, 1.0)
        n_envs = self.batch_size[0]
        captured = np.zeros(n_envs, dtype=np.bool_)
        pursuer_reward = np.zeros(n_envs, dtype=np.float64)
        active = np.ones(n_envs, dtype=np.bool_)
        captured_now = np.zeros(n_envs, dtype=np.bool_)
        free_pixels = bank.free_pixels[self._polygon_index]
        free_bits = bank.free[self._polygon_index] if cfg.exploration_reward else None
        # action_repeat moves with the same target; a sub-env that ends stops moving
        for _ in range(cfg.action_repeat):
            if cfg.clearing_reward:
                region_before = region_pixels(self._contaminated[:, 0])
            captured_now[:] = False
            move_actions = actions if self._controllers is None else self._steered_actions(actions, active)
            step_kernel(
                bank.vertices,
                bank.n_vertices,
                bank.beyond_y,
                bank.free,
                bank.passable,
                bank.y_range,
                self._polygon_index,
                self._positions,
                move_actions,
                self._contaminated,
                cfg.step_length,
                cfg.capture_radius,
                cfg.full_visibility,
                self.growth_steps,
                cfg.reveal_radius_px,
                cfg.window_halo_px,
                active,
                self._sight,
                captured_now,
            )
            captured |= captured_now  # the kernel writes captures of active sub-envs only
            self._steps[active] += 1
            move_reward = np.where(captured_now, cfg.capture_reward, -cfg.time_penalty)
            if cfg.clearing_reward:
                cleared = region_before - region_pixels(self._contaminated[:, 0])
                move_reward = move_reward + cfg.clearing_reward * cleared / free_pixels
            if cfg.exploration_reward:
                first_time = free_bits & ~self._contaminated[:, 0] & ~self._explored
                self._explored |= first_time
                move_reward = move_reward + cfg.exploration_reward * region_pixels(first_time) / free_pixels
            pursuer_reward[active] += move_reward[active]
            active &= ~captured & (self._steps < cfg.max_steps)
            if not active.any():
                break
        terminated = torch.from_numpy(captured).unsqueeze(-1)
        truncated = torch.from_numpy(self._steps >= cfg.max_steps).unsqueeze(-1) & ~terminated
        pursuer_reward = pursuer_reward.astype(np.float32)
        is_init = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        return self._observation_td(terminated | truncated, terminated, truncated, pursuer_reward, is_init)

    def _steered_actions(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        """``env.steering=geodesic``: the actions ``(B, 2, 2)`` (target points as ``2 p - 1``;
        ``[sub-env, player, (x, y)]``) whose straight move takes each active sub-env's players one
        step along the geodesic towards their held targets ``actions`` (same form)."""
        steered = actions.copy()
        for k, controller in enumerate(self._controllers):
            own = self._positions[:, k].astype(np.float32).astype(np.float64)  # what the player observes
            targets = (actions[:, k] + 1.0) / 2.0
            steps = controller.steps(targets, own, self._polygon_index, self._episode_start, rows=active)
            # sent as a player's float32 action is, so that play with steering="geodesic" takes the same steps
            steered[:, k] = np.clip(2.0 * steps - 1.0, -1.0, 1.0).astype(np.float32)
        self._episode_start &= ~active
        return steered

    def _observation_td(self, done, terminated, truncated, rewards, is_init) -> TensorDictBase:
        b, n_players, r, w = self._contaminated.shape
        observations = np.empty((n_players, b, 5), dtype=np.float32)
        state = np.empty((b, 5), dtype=np.float32)
        regions = np.empty((n_players, b, r, w), dtype=np.uint64)
        observation_kernel(
            self._positions,
            self._sight,
            self.config.full_visibility,
            self._steps,
            self.config.max_steps,
            self._contaminated,
            observations,
            state,
            regions,
        )
        observations = torch.from_numpy(observations)
        regions = torch.from_numpy(regions.view(np.int64))
        out = {}
        for k, agent in enumerate(AGENTS):
            entry = {
                "observation": observations[k],
                "contaminated": regions[k],
                "done": done.clone(),
                "terminated": terminated.clone(),
                "truncated": truncated.clone(),
            }
            if rewards is not None:
                sign = 1.0 if agent == "pursuer" else -1.0
                entry["reward"] = torch.from_numpy(sign * rewards).unsqueeze(-1)
            out[agent] = self._tensordict(entry)
        return self._tensordict(
            {
                **out,
                "polygon_index": torch.from_numpy(self._polygon_index.copy()),
                "state": torch.from_numpy(state),
                "is_init": is_init,
                "done": done,
                "terminated": terminated,
                "truncated": truncated,
            },
        )

    def _tensordict(self, source: dict) -> TensorDictBase:
        """A TensorDict of batch size [B] on the env's device, from CPU tensors.

        Built on the device (moved there if needed): TorchRL would otherwise call
        ``.to(device)`` on every step and reset output, a walk over every key. On the CPU the
        tensors are already there and of the right batch size (this module makes them), so
        the constructor's checks are skipped (``_new_unsafe``, as TorchRL's own gym wrapper
        does; measured: 98 instead of 126 us for an observation TensorDict).
        """
        if self.device.type == "cpu":
            return TensorDict._new_unsafe(source, batch_size=self.batch_size, device=self.device)
        return TensorDict(source, batch_size=self.batch_size, device=self.device)


def make_env(
    config: EnvConfig | None = None, bank: PolygonBank | None = None, transform: bool = True, **overrides
) -> EnvBase:
    """The env with its :class:`~pebs.envs.transforms.BeliefImages` transform.

    ``overrides`` are :class:`~pebs.config.EnvConfig` fields (``batch_size``, ``n_vertices``,
    ``n_reflex``, ``resolution``, ``seed``, ``full_visibility``, ``polygon_file``, ...). A
    Hydra ``DictConfig`` for the ``env`` group is accepted as ``config``.
    """
    config = as_env_config(config, **overrides)
    env = PursuitEvasionEnv(config, bank=bank)
    if not transform:
        return env
    from pebs.envs.transforms import BeliefImages, ImageEnv

    return ImageEnv(env, BeliefImages(env.bank, self_radius_px=config.self_radius_px))


def as_env_config(config=None, **overrides) -> EnvConfig:
    """An :class:`EnvConfig` from a dataclass, a dict-like (Hydra node) and/or overrides."""
    names = {f.name for f in fields(EnvConfig)}
    if config is None:
        base = EnvConfig()
    elif isinstance(config, EnvConfig):
        base = config
    else:
        items = dict(config.items())
        unknown = set(items) - names
        if unknown:
            raise ValueError(f"unknown env config keys {sorted(unknown)}; valid keys: {sorted(names)}")
        base = EnvConfig(**items)
    unknown = set(overrides) - names
    if unknown:
        raise ValueError(f"unknown env config keys {sorted(unknown)}; valid keys: {sorted(names)}")
    return replace(base, **overrides)


__all__ = [
    "AGENTS",
    "RENDER_COLOURS",
    "PursuitEvasionEnv",
    "make_env",
    "as_env_config",
    "polygon_seed",
    "growth_steps",
    "region_pixels",
]
