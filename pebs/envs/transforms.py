"""Transforms that turn the env's compact state into the players' images (SPEC §3).

:class:`BeliefImages` writes ``(agent, "pixels")`` uint8 ``[B, 3, R, R]`` with values in
{0, 1}, channels ``[free space I(W), own position I(self), contaminated region I(C)]``,
pixel (row i, column j) centred at ``x = (j + .5) / R``, ``y = (i + .5) / R``.

It reads ``"polygon_index"``, ``(agent, "observation")`` (own position in columns 0-1)
and ``(agent, "contaminated")``, so it can run inside the env *or* on a replay-buffer
sample (``forward`` renders the root and ``"next"``) -- the buffer keeps kilobytes per
transition, not two 3 x R x R images.

Two backends of the same computation: a numba kernel for CPU tensors (the hot path, R a
multiple of 64) and a torch one for other devices and resolutions; a test pins them to each
other.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs import TransformedEnv
from torchrl.envs.transforms import Compose, Transform

from pebs.envs.dynamics import render_kernel
from pebs.envs.polygon_bank import PolygonBank

AGENTS = ("pursuer", "evader")
_BIT_INDEX_CACHE: dict[str, torch.Tensor] = {}


def unpack_bits_torch(bits: torch.Tensor, resolution: int) -> torch.Tensor:
    """``[..., R, W]`` int64 bit words -> ``[..., R, R]`` bool (column j = bit j%64 of word j//64)."""
    key = str(bits.device)
    if key not in _BIT_INDEX_CACHE:
        _BIT_INDEX_CACHE[key] = torch.arange(64, device=bits.device, dtype=torch.int64)
    shifts = _BIT_INDEX_CACHE[key]
    unpacked = (bits.unsqueeze(-1) >> shifts) & 1  # arithmetic shift; "& 1" keeps the bit
    return unpacked.flatten(-2)[..., :resolution].bool()


def disk_mask_torch(centres: torch.Tensor, radius_px: float, resolution: int) -> torch.Tensor:
    """``[..., 2]`` (x, y) points -> ``[..., R, R]`` bool disks, own pixel always set."""
    coords = torch.arange(resolution, device=centres.device, dtype=torch.float64) + 0.5
    cj = centres[..., 0:1].double() * resolution - 0.5  # column coordinate of the centre
    ci = centres[..., 1:2].double() * resolution - 0.5  # row coordinate
    dj = (coords - 0.5 - cj).unsqueeze(-2)  # [..., 1, R]
    di = (coords - 0.5 - ci).unsqueeze(-1)  # [..., R, 1]
    disk = di.square() + dj.square() <= radius_px * radius_px
    own_i = (centres[..., 1].double() * resolution).long().clamp(0, resolution - 1)
    own_j = (centres[..., 0].double() * resolution).long().clamp(0, resolution - 1)
    flat = disk.flatten(-2)
    flat.scatter_(-1, (own_i * resolution + own_j).unsqueeze(-1), True)
    return flat.view(disk.shape)


def render_images_torch(free_bits, contaminated, own_positions, self_radius_px, resolution):
    """Torch backend of the images: inputs ``[B, R, W]``, ``[B, R, W]``, ``[B, 2]`` -> uint8 ``[B, 3, R, R]``."""
    free = unpack_bits_torch(free_bits, resolution)
    own = disk_mask_torch(own_positions, self_radius_px, resolution)
    region = unpack_bits_torch(contaminated, resolution)
    return torch.stack([free, own, region], dim=-3).to(torch.uint8)


def render_images(bank: PolygonBank, polygon_index, contaminated, own_positions, self_radius_px):
    """Images of one player for a batch: ``[B]``, ``[B, R, W]``, ``[B, 2]`` -> uint8 ``[B, 3, R, R]``.

    Any leading batch shape is accepted; CPU tensors use the numba kernel.
    """
    resolution = bank.resolution
    batch_shape = polygon_index.shape
    flat_index = polygon_index.reshape(-1)
    flat_region = contaminated.reshape(-1, *contaminated.shape[-2:])
    flat_pos = own_positions.reshape(-1, 2)
    images = None
    if flat_region.device.type == "cpu" and resolution % 64 == 0:
        # torch allocates CPU tensors 64-byte aligned, as the kernel's 64-pixel stores need
        images = torch.empty((flat_index.shape[0], 3, resolution, resolution), dtype=torch.uint8)
        if images.data_ptr() % 64 == 0:
            render_kernel(
                bank.free,
                flat_index.cpu().numpy(),
                flat_region.contiguous().numpy().view(np.uint64),
                flat_pos.double().numpy(),
                float(self_radius_px),
                images.numpy(),
            )
        else:  # not seen; the torch backend below is always right
            images = None
    if images is None:
        free = bank.free_bits_torch(flat_region.device)[flat_index.to(flat_region.device)]
        images = render_images_torch(free, flat_region, flat_pos, self_radius_px, resolution)
    return images.reshape(*batch_shape, 3, resolution, resolution)


class BeliefImages(Transform):
    """Render ``(agent, "pixels")`` for both players from the compact env state."""

    def __init__(self, bank: PolygonBank, self_radius_px: float = 2.0, agents=AGENTS):
        in_keys = ["polygon_index"] + [(a, k) for a in agents for k in ("observation", "contaminated")]
        super().__init__(in_keys=in_keys, out_keys=[(a, "pixels") for a in agents])
        self.bank = bank
        self.self_radius_px = self_radius_px
        self.agents = tuple(agents)
        # False when the env renders after merging a partial reset (ImageEnv): rendering the
        # reset output first would be thrown away
        self.render_on_reset = True

    def render(self, td: TensorDictBase) -> TensorDictBase:
        index = td.get("polygon_index")
        for agent in self.agents:
            images = render_images(
                self.bank,
                index,
                td.get((agent, "contaminated")),
                td.get((agent, "observation"))[..., 0:2],
                self.self_radius_px,
            )
            td.set((agent, "pixels"), images)
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.render(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self.render(tensordict_reset) if self.render_on_reset else tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Render a stored batch (e.g. a replay-buffer sample): the root and ``"next"``."""
        if "polygon_index" in tensordict.keys():
            self.render(tensordict)
        nxt = tensordict.get("next", None)
        if nxt is not None and "polygon_index" in nxt.keys():
            self.render(nxt)
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        r = self.bank.resolution
        for agent in self.agents:
            group = observation_spec[agent]
            group["pixels"] = Bounded(
                low=0, high=1, shape=(*group.shape, 3, r, r), dtype=torch.uint8, device=group.device
            )
        return observation_spec


class ImageEnv(TransformedEnv):
    """The env with its :class:`BeliefImages` transform, with TorchRL's generic passes cut
    where this env makes them no-ops.

    Per step, TorchRL's generic path cost about as much Python as the env's own step
    (measured at B = 256 with the kernels stubbed out: 1.29-1.38 ms a step through it,
    0.90-0.95 ms with the shortcuts below). They apply while the only transform is the
    ``BeliefImages`` this class made; once a user appends others, every call takes
    TorchRL's path (other transforms' reset outputs hold no running state, and they may
    read the images in their own ``_reset``).

    - ``_step``: the base env's step, then the images. The generic inverse pass, done-key
      completion, reward reshaping and partial-step handling have nothing to do:
      ``BeliefImages`` has no inverse and the base env writes every reward and done key in
      its spec's shape.
    - ``maybe_reset``: restarts the done sub-envs directly (``PursuitEvasionEnv.reset_rows``).
      After a step the sub-envs not restarted are not done, so their done flags are the
      reset output's (False) and no flag needs merging.
    - partial resets (both above and ``reset`` with a ``"_reset"`` key): TorchRL merges the
      reset output with the running state key by key (``torch.where`` over every key, the
      two uint8 ``[B, 3, R, R]`` image stacks included), which cost more than a step. The
      base env's reset output already holds the current state of *every* sub-env (its
      tensors are built from the env's own state arrays), so keys the env writes are taken
      from it (done flags excepted, see above), keys only the caller has (actions, policy
      outputs) are zeroed on the reset rows, as TorchRL's merge (``pad=0``) does, and the
      images are rendered once, from the merged compact state.

    Tests pin every key of both outputs of ``step_and_maybe_reset``, and of a manual
    partial reset, to TorchRL's generic ``TransformedEnv``, with and without an appended
    transform.
    """

    _DONE_LEAVES = ("done", "terminated", "truncated")

    def __init__(self, env, images: BeliefImages, **kwargs):
        super().__init__(env, images, **kwargs)
        self._images = images
        images.render_on_reset = False  # rendered once, after the merge (below); see _reset
        self._pixel_keys = [(agent, "pixels") for agent in images.agents]
        self._env_keys = None  # leaf keys of the base env's reset output, set at the first merge

    def _only_images(self) -> bool:
        transform = self.transform  # the transform itself, or a Compose once others are appended
        if isinstance(transform, Compose):
            return len(transform) == 1 and transform[0] is self._images
        return transform is self._images

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._only_images() or "_step" in tensordict.keys() or "next" in tensordict.keys():
            return super()._step(tensordict)
        return self._images.render(self.base_env._step(tensordict))

    def _step_proc_data(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self._only_images() and not self.run_type_checks:
            return next_tensordict  # rewards and done keys already in their spec's shapes
        return super()._step_proc_data(next_tensordict)

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._only_images():
            return super().maybe_reset(tensordict)
        done = None
        for key in self.done_keys:  # all [B, 1]
            value = tensordict.get(key)
            done = value if done is None else done | value
        if not done.any():
            return tensordict
        reset = done.reshape(-1)
        return self._merge_reset(
            tensordict, self.base_env.reset_rows(reset.cpu().numpy().copy()), reset, merge_done=False
        )

    def _reset(self, tensordict=None, **kwargs):
        # with other transforms, TorchRL's path throughout: they may read the images in theirs
        self._images.render_on_reset = not self._only_images()
        return super()._reset(tensordict, **kwargs)

    def _reset_proc_data(self, tensordict, tensordict_reset):
        if not self._only_images():  # other transforms' reset keys hold no running state
            return super()._reset_proc_data(tensordict, tensordict_reset)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:  # no root reset signal: TorchRL's generic merge
            if tensordict is not None:
                tensordict = tensordict.exclude(*self._pixel_keys)
            merged = super()._reset_proc_data(tensordict, tensordict_reset.exclude(*self._pixel_keys))
            return self._images.render(merged)
        self._reset_check_done(tensordict, tensordict_reset)
        return self._merge_reset(tensordict, tensordict_reset, reset.reshape(-1), merge_done=True)

    def _merge_reset(self, tensordict, tensordict_reset, reset: torch.Tensor, merge_done: bool):
        """The running state ``tensordict`` with rows ``reset`` (bool ``[B]``) restarted, from
        the base env's reset output; images rendered. ``merge_done``: keep the running done
        flags of the rows not restarted (False when they are known to be False)."""
        merged = tensordict_reset
        if self._env_keys is None:  # the base env's reset output has the same keys every time
            self._env_keys = tuple(merged.keys(include_nested=True, leaves_only=True))
        if merge_done:
            for key in self._env_keys:
                if (key if isinstance(key, str) else key[-1]) not in self._DONE_LEAVES:
                    continue
                old = tensordict.get(key, None)
                if old is not None:
                    rows = reset.reshape(-1, *([1] * (old.ndim - 1)))
                    merged.set(key, torch.where(rows, merged.get(key), old))
        # keys only the caller has (actions, policy outputs); the reset signals are no state
        caller_keys = tensordict.exclude(*self._env_keys, *self._pixel_keys, *self.reset_keys)
        for key, value in caller_keys.items(include_nested=True, leaves_only=True):
            value = value.clone()
            value[reset] = 0
            merged.set(key, value)
        return self._images.render(merged)
