"""The image transform: channels, the numba/torch backends pinned together, replay rendering."""

import numpy as np
import pytest
import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer

from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.envs.transforms import BeliefImages, render_images_torch
from pebs.world.raster import unpack_bits


def rollout(env, steps=12, seed=0):
    generator = torch.Generator().manual_seed(seed)

    def policy(td):
        for agent in AGENTS:
            td[agent, "action"] = torch.rand(td.batch_size[0], 2, generator=generator) * 2 - 1
        return td

    return env.rollout(steps, policy=policy, break_when_any_done=False)


def test_channels_are_free_self_contaminated():
    env = make_env(batch_size=4, pool_size=2, resolution=64, n_reflex=6)
    td = env.reset()
    base = env.base_env
    for k, agent in enumerate(AGENTS):
        pixels = td[agent, "pixels"].numpy()
        for b in range(4):
            free = unpack_bits(base.bank.free[base._polygon_index[b]], 64)
            assert (pixels[b, 0].astype(bool) == free).all()
            x, y = base._positions[b, k]
            assert pixels[b, 1, int(y * 64), int(x * 64)] == 1  # own pixel: row from y, column from x
            region = unpack_bits(base._contaminated[b, k], 64)
            assert (pixels[b, 2].astype(bool) == region).all()
        assert set(np.unique(pixels)) <= {0, 1}


def test_torch_backend_equals_numba_backend():
    env = make_env(batch_size=6, pool_size=3, resolution=128, n_reflex=10)
    data = rollout(env, 5)
    bank = env.base_env.bank
    free = bank.free_bits_torch("cpu")
    for agent in AGENTS:
        flat = data.reshape(-1)
        fast = flat[agent, "pixels"]
        slow = render_images_torch(
            free[flat["polygon_index"]], flat[agent, "contaminated"], flat[agent, "observation"][:, :2], 2.0, 128
        )
        assert torch.equal(fast, slow)


def test_replay_buffer_stores_compact_state_and_renders_at_sample_time():
    env = make_env(batch_size=4, pool_size=2, resolution=64, n_reflex=6)
    data = rollout(env, 10).reshape(-1)
    compact = data.exclude(*[(a, "pixels") for a in AGENTS], *[("next", a, "pixels") for a in AGENTS])
    buffer = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=16, transform=BeliefImages(env.base_env.bank))
    buffer.extend(compact)
    per_transition = sum(v.element_size() * v[0].numel() for v in compact.values(True, True))
    assert per_transition < 8 * 1024  # kilobytes, not two pairs of 3 x R x R images
    sample, info = buffer.sample(return_info=True)
    index = torch.as_tensor(info["index"])
    assert sample["pursuer", "pixels"].shape == (16, 3, 64, 64)
    for key in [(a, "pixels") for a in AGENTS] + [("next", a, "pixels") for a in AGENTS]:
        assert torch.equal(sample[key], data[index][key])  # rendered now == rendered in the env


def test_partial_reset_images_equal_a_fresh_render():
    env = make_env(batch_size=6, pool_size=3, resolution=64, n_reflex=6)
    td = env.reset()
    td = rollout_step(env, td)
    mask = torch.tensor([True, False, True, False, False, True]).unsqueeze(-1)
    td["_reset"] = mask
    out = env.reset(td)
    fresh = BeliefImages(env.base_env.bank).render(out.exclude(*[(a, "pixels") for a in AGENTS]).clone())
    for agent in AGENTS:
        assert torch.equal(out[agent, "pixels"], fresh[agent, "pixels"])
        # kept sub-envs keep their images
        assert torch.equal(out[agent, "pixels"][~mask.squeeze(-1)], td[agent, "pixels"][~mask.squeeze(-1)])


def rollout_step(env, td):
    generator = torch.Generator().manual_seed(7)
    for agent in AGENTS:
        td[agent, "action"] = torch.rand(td.batch_size[0], 2, generator=generator) * 2 - 1
    return env.step(td)["next"]


@pytest.mark.slow  # rollouts through TorchRL's generic path
def test_image_env_partial_reset_equals_torchrl_generic_merge():
    # ImageEnv's shortcuts (step, maybe_reset, partial-reset merge) must give what TorchRL's
    # generic TransformedEnv gives
    from torchrl.envs import TransformedEnv

    fast = make_env(**_SHORT_GAMES)
    generic = TransformedEnv(make_env(transform=False, **_SHORT_GAMES), BeliefImages(fast.base_env.bank))
    _assert_same_rollouts(fast, generic)


@pytest.mark.slow  # rollouts through TorchRL's generic path
def test_image_env_with_an_appended_transform_takes_torchrl_path_and_agrees():
    from torchrl.envs import Compose, StepCounter, TransformedEnv

    fast = make_env(**_SHORT_GAMES)
    fast.append_transform(StepCounter())
    assert not fast._only_images()
    generic = TransformedEnv(
        make_env(transform=False, **_SHORT_GAMES), Compose(BeliefImages(fast.base_env.bank), StepCounter())
    )
    _assert_same_rollouts(fast, generic)


_SHORT_GAMES = dict(batch_size=16, pool_size=3, resolution=64, n_reflex=6, max_steps=9, capture_radius=0.1)


def _assert_same_rollouts(fast, generic):
    """20 steps of ``step_and_maybe_reset`` plus a manual partial reset: every key of every
    output equal. The games are short (T = 9, a large capture radius), so partial resets
    happen."""
    generic.base_env.bank = fast.base_env.bank
    td_fast, td_generic = fast.reset(), generic.reset()
    generator = torch.Generator().manual_seed(3)
    partial = 0
    for t in range(20):
        if t == 3:  # a partial reset by hand, which also staggers the timeouts
            mask = (torch.arange(16) % 3 == 0).unsqueeze(-1)
            td_fast = fast.reset(td_fast.set("_reset", mask.clone()))
            td_generic = generic.reset(td_generic.set("_reset", mask.clone()))
            for key in td_generic.keys(True, True):
                assert torch.equal(td_fast[key], td_generic[key]), key
        for agent in AGENTS:
            action = torch.rand(16, 2, generator=generator) * 2 - 1
            td_fast[agent, "action"] = action
            td_generic[agent, "action"] = action.clone()
            td_fast[agent, "extra"] = torch.ones(16, 3)  # a policy output the env does not write
            td_generic[agent, "extra"] = torch.ones(16, 3)
        step_fast, td_fast = fast.step_and_maybe_reset(td_fast)
        step_generic, td_generic = generic.step_and_maybe_reset(td_generic)
        done = step_fast["next", "done"].squeeze(-1)
        partial += int(done.any() and not done.all())
        assert set(td_fast.keys(True, True)) == set(td_generic.keys(True, True))
        for key in td_generic.keys(True, True):
            assert torch.equal(td_fast[key], td_generic[key]), key
        assert set(step_fast.keys(True, True)) == set(step_generic.keys(True, True))
        for key in step_generic.keys(True, True):
            assert torch.equal(step_fast[key], step_generic[key]), key
    assert partial  # partial resets happened


def test_numba_render_equals_torch_render_for_any_position_and_radius():
    """The streaming-store kernel against the torch backend: own disks cut by the raster's
    borders, the own pixel outside a radius-0 disk, arbitrary region bits."""
    from pebs.envs.transforms import render_images

    rng = np.random.default_rng(3)
    for resolution in (64, 128):
        env = make_env(batch_size=2, pool_size=4, resolution=resolution, n_reflex=6)
        bank = env.base_env.bank
        n = 40
        index = torch.from_numpy(rng.integers(0, len(bank.polygons), size=n))
        words = bank.free.shape[-1]
        region = torch.from_numpy(rng.integers(-(2**63), 2**63 - 1, size=(n, resolution, words), dtype=np.int64))
        positions = torch.from_numpy(rng.uniform(-0.03, 1.03, size=(n, 2)))
        positions[:4] = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.999, 0.001], [0.5, 0.5]], dtype=torch.float64)
        for radius in (0.0, 2.0, 3.7):
            fast = render_images(bank, index, region, positions, radius)
            slow = render_images_torch(bank.free_bits_torch("cpu")[index], region, positions, radius, resolution)
            assert torch.equal(fast, slow), (resolution, radius)
