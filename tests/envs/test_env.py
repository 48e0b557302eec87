"""The batched env: specs, rules of SPEC §2, the contaminated-region invariant of §3."""

import numpy as np
import pytest
import shapely
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torchrl.envs.utils import check_env_specs

from pebs.envs.pursuit_evasion import AGENTS, make_env, polygon_seed
from pebs.world import geometry
from pebs.world.raster import unpack_bits


def small_env(**overrides):
    params = dict(batch_size=8, pool_size=4, resolution=64, n_reflex=8)
    params.update(overrides)
    return make_env(**params)


def random_actions(td, generator):
    b = td.batch_size[0]
    for agent in AGENTS:
        td[agent, "action"] = torch.rand(b, 2, generator=generator) * 2 - 1
    return td


def test_check_env_specs_passes():
    check_env_specs(small_env())
    check_env_specs(small_env(full_visibility=True, batch_size=3))


def test_keys_shapes_and_dtypes():
    env = small_env()
    td = env.reset()
    for agent in AGENTS:
        assert td[agent, "observation"].shape == (8, 5)
        assert td[agent, "pixels"].shape == (8, 3, 64, 64) and td[agent, "pixels"].dtype == torch.uint8
        assert td[agent, "contaminated"].shape == (8, 64, 1)
    td = env.rand_step(td)
    for agent in AGENTS:
        for key in ("reward", "done", "terminated", "truncated"):
            assert td["next", agent, key].shape == (8, 1)
    assert (td["next", "pursuer", "reward"] == -td["next", "evader", "reward"]).all()


def test_outputs_are_the_env_state_as_float32_and_own_copies():
    env = small_env(batch_size=16, max_steps=7)
    base = env.base_env
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    earlier = []
    for _ in range(12):  # past a timeout, so resets happen
        step, td = env.step_and_maybe_reset(random_actions(td, generator))
        earlier.append((step.clone(), step))
        # the running root holds the env's current state (the reset one on reset rows)
        pos = torch.from_numpy(base._positions)
        seen = torch.from_numpy(base._sight).unsqueeze(-1)
        for k, agent in enumerate(AGENTS):
            obs = td[agent, "observation"]
            assert torch.equal(obs[:, 0:2], pos[:, k].float())
            assert torch.equal(obs[:, 2:3] > 0, seen)
            assert torch.equal(obs[:, 3:5], torch.where(seen, pos[:, 1 - k].float(), 0.0))
            assert torch.equal(td[agent, "contaminated"], torch.from_numpy(base._contaminated[:, k].view(np.int64)))
        steps = torch.from_numpy(base._steps).unsqueeze(-1).double()
        assert torch.equal(td["state"], torch.cat([pos.reshape(16, 4), steps / 7], dim=1).float())
    for saved, returned in earlier:  # later steps did not write into earlier outputs
        for key in saved.keys(True, True):
            assert torch.equal(saved[key], returned[key]), key


def hidden_opponent_always_near_contaminated(env, steps, generator):
    """Roll out random players; assert the SPEC §3 invariant at every step; return #checks."""
    base = env.base_env
    r = base.resolution
    td = env.reset()
    checks = 0
    for _ in range(steps):
        td = env.step(random_actions(td, generator))
        nxt = td["next"]
        for k, agent in enumerate(AGENTS):
            region = unpack_bits(nxt[agent, "contaminated"].numpy(), r)
            visible = nxt[agent, "observation"][:, 2].numpy() > 0
            opponent = base._positions[:, 1 - k]
            rows = np.clip((opponent[:, 1] * r).astype(int), 0, r - 1)
            cols = np.clip((opponent[:, 0] * r).astype(int), 0, r - 1)
            for b in np.nonzero(~visible)[0]:
                block = region[b, max(rows[b] - 1, 0) : rows[b] + 2, max(cols[b] - 1, 0) : cols[b] + 2]
                assert block.any(), f"hidden {AGENTS[1 - k]} is over a pixel from {agent}'s region"
                checks += 1
            # the region never leaves the free space, and the image channel is the region
            free = nxt[agent, "pixels"][:, 0].numpy().astype(bool)
            assert not (region & ~free).any()
            assert (nxt[agent, "pixels"][:, 2].numpy().astype(bool) == region).all()
        td = env.step_mdp(td) if False else nxt
        if td["done"].any():
            td["_reset"] = td["done"].clone()
            td = env.reset(td)
    return checks


@pytest.mark.slow  # long rollouts
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 1000), n_reflex=st.integers(5, 20), resolution=st.sampled_from([64, 128]))
def test_contaminated_region_is_conservative_over_long_rollouts(seed, n_reflex, resolution):
    env = small_env(seed=seed, n_reflex=n_reflex, resolution=resolution, batch_size=16, pool_size=2)
    checks = hidden_opponent_always_near_contaminated(env, 160, torch.Generator().manual_seed(seed))
    assert checks > 500


@pytest.mark.slow  # 200 steps of 32 games
def test_players_never_leave_w_and_step_at_most_v():
    env = small_env(batch_size=32)
    base = env.base_env
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(200):
        before = base._positions.copy()
        # targets far outside W push players into walls
        for agent in AGENTS:
            td[agent, "action"] = torch.sign(torch.rand(32, 2, generator=generator) - 0.5)
        td = env.step(td)["next"]
        moved = np.linalg.norm(base._positions - before, axis=-1)
        restarted = td["done"].squeeze(-1).numpy()
        assert (moved[~restarted] <= base.config.step_length + 1e-12).all()
        for b in range(32):
            vertices = base.bank.polygon_vertices(base._polygon_index[b])
            for k in range(2):
                x, y = base._positions[b, k]
                assert geometry.point_in_polygon(vertices, x, y)
                # never through a wall: the step's segment stays in W
                assert geometry.segment_in_polygon(vertices, before[b, k, 0], before[b, k, 1], x, y)
                # the float32 observation of a player at a wall is still inside W
                ox, oy = td[AGENTS[k], "observation"][b, 0:2].tolist()
                assert geometry.point_in_polygon(vertices, ox, oy)
                # a stopped player keeps WALL_CLEARANCE from the walls (perpendicular)
                gap = shapely.Polygon(vertices).exterior.distance(shapely.Point(x, y))
                assert gap >= 0.999e-6 or np.allclose((x, y), before[b, k])
        if td["done"].any():
            td["_reset"] = td["done"].clone()
            td = env.reset(td)


def test_capture_rule_and_rewards():
    env = small_env(batch_size=64, hidden_start=False, min_start_distance=0.0, capture_radius=0.3)
    base = env.base_env
    td = env.reset()
    p = base._positions[:, 0].copy()
    e = base._positions[:, 1].copy()
    for agent in AGENTS:  # both stay put: target = own position
        k = AGENTS.index(agent)
        td[agent, "action"] = torch.from_numpy(base._positions[:, k] * 2 - 1).float()
    out = env.step(td)["next"]
    expected = np.array(
        [
            np.linalg.norm(p[b] - e[b]) <= 0.3
            and geometry.line_of_sight(base.bank.polygon_vertices(base._polygon_index[b]), *p[b], *e[b])
            for b in range(64)
        ]
    )
    assert expected.any() and not expected.all()
    assert (out["terminated"].squeeze(-1).numpy() == expected).all()
    reward = out["pursuer", "reward"].squeeze(-1).numpy()
    assert np.allclose(reward[expected], 1.0)
    assert np.allclose(reward[~expected], -base.config.time_penalty)


def test_sight_is_symmetric_and_observed_consistently():
    env = small_env(batch_size=32)
    base = env.base_env
    td = env.reset()
    generator = torch.Generator().manual_seed(1)
    for _ in range(30):
        td = env.step(random_actions(td, generator))["next"]
        flags = [td[a, "observation"][:, 2].numpy() for a in AGENTS]
        assert (flags[0] == flags[1]).all()
        for b in range(32):
            vertices = base.bank.polygon_vertices(base._polygon_index[b])
            (px, py), (ex, ey) = base._positions[b]
            assert geometry.line_of_sight(vertices, px, py, ex, ey) == geometry.line_of_sight(vertices, ex, ey, px, py)
            assert bool(flags[0][b]) == geometry.line_of_sight(vertices, px, py, ex, ey)
            if not flags[0][b]:
                assert (td["pursuer", "observation"][b, 3:] == 0).all()


def test_hidden_start_and_min_distance():
    env = small_env(batch_size=64, min_start_distance=0.25)
    base = env.base_env
    td = env.reset()
    assert (td["pursuer", "observation"][:, 2] == 0).all()
    d = np.linalg.norm(base._positions[:, 0] - base._positions[:, 1], axis=-1)
    assert (d >= 0.25).all()


def test_timeout_truncates_at_max_steps():
    env = small_env(batch_size=4, max_steps=7, capture_radius=0.0)
    td = env.reset()
    generator = torch.Generator().manual_seed(2)
    for t in range(7):
        td = env.step(random_actions(td, generator))
        nxt = td["next"]
        assert bool(nxt["truncated"].all()) == (t == 6)
        td = nxt
    assert not td["terminated"].any()


def test_full_visibility_observes_the_opponent():
    env = small_env(full_visibility=True)
    base = env.base_env
    td = env.reset()
    assert (td["pursuer", "observation"][:, 2] == 1).all()
    assert torch.allclose(td["pursuer", "observation"][:, 3:], torch.from_numpy(base._positions[:, 1]).float())


def test_partial_reset_keeps_the_other_envs():
    env = small_env(batch_size=6)
    base = env.base_env
    td = env.reset()
    td = env.step(random_actions(td, torch.Generator().manual_seed(3)))["next"]
    before = base._positions.copy()
    index_before = base._polygon_index.copy()
    mask = torch.tensor([True, False, False, True, False, False]).unsqueeze(-1)
    td["_reset"] = mask
    env.reset(td)
    keep = ~mask.squeeze(-1).numpy()
    assert (base._positions[keep] == before[keep]).all()
    assert (base._polygon_index[keep] == index_before[keep]).all()


@pytest.mark.slow  # long rollouts
def test_same_seed_same_games_and_disjoint_streams():
    def play(seed):
        env = small_env(seed=seed)
        td = env.reset()
        generator = torch.Generator().manual_seed(0)
        out = [td["state"].clone()]
        for _ in range(20):
            td = env.step(random_actions(td, generator))["next"]
            out.append(td["state"].clone())
        return torch.stack(out)

    assert torch.equal(play(5), play(5))
    assert not torch.equal(play(5), play(6))
    train = {polygon_seed("train", s, k) for s in range(3) for k in range(100)}
    test = {polygon_seed("test", s, k) for s in range(3) for k in range(100)}
    assert not train & test


def test_unknown_config_key_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown env config keys"):
        make_env(batch_sise=4)


def test_clearing_reward_is_the_share_of_free_space_cleared():
    env = small_env(batch_size=16, clearing_reward=0.5)
    base = env.base_env
    td = env.reset()
    generator = torch.Generator().manual_seed(4)
    for _ in range(5):
        before = unpack_bits(base._contaminated[:, 0], base.resolution).sum(axis=(1, 2)).astype(np.int64)
        td = env.step(random_actions(td, generator))
        nxt = td["next"]
        after = unpack_bits(base._contaminated[:, 0], base.resolution).sum(axis=(1, 2)).astype(np.int64)
        free = base.bank.free_pixels[base._polygon_index]
        captured = nxt["terminated"].squeeze(-1).numpy()
        plain = np.where(captured, 1.0, -base.config.time_penalty)
        expected = plain + 0.5 * (before - after) / free
        assert (np.abs(expected - plain) <= 0.5).all()  # a share of the free space, at most the weight
        assert np.allclose(nxt["pursuer", "reward"].squeeze(-1).numpy(), expected, atol=1e-6)
        assert torch.equal(nxt["evader", "reward"], -nxt["pursuer", "reward"])
        td = nxt


def test_action_repeat_is_k_moves_with_the_same_target():
    # one env.step with action_repeat=3 == three steps of the plain env with the held actions,
    # stopping at capture or timeout; rewards add up; T counts moves
    k, b = 3, 16
    kwargs = dict(batch_size=b, max_steps=20, clearing_reward=0.25, capture_radius=0.08)
    repeated, plain = small_env(action_repeat=k, **kwargs), small_env(**kwargs)
    td_r, td_p = repeated.reset(), plain.reset()
    assert torch.equal(td_r["state"], td_p["state"])
    generator = torch.Generator().manual_seed(7)
    ended = 0
    for _ in range(8):
        random_actions(td_r, generator)
        total = torch.zeros(b, 1)
        live = torch.ones(b, dtype=torch.bool)
        saved = {}  # the plain env's state before its last step (read once a sub-env has finished)
        for _ in range(k):
            for agent in AGENTS:
                td_p[agent, "action"] = td_r[agent, "action"]
            nxt_p = plain.step(td_p)["next"]
            total += torch.where(live.unsqueeze(-1), nxt_p["pursuer", "reward"], 0.0)
            # a finished plain sub-env must not move on: freeze it by restoring its state
            if (~live).any():
                frozen = ~live.numpy()
                for name in ("_positions", "_contaminated", "_sight", "_steps"):
                    getattr(plain.base_env, name)[frozen] = saved[name][frozen]
            live &= ~nxt_p["done"].squeeze(-1)
            saved = {
                name: getattr(plain.base_env, name).copy()
                for name in ("_positions", "_contaminated", "_sight", "_steps")
            }
            td_p = nxt_p
        nxt_r = repeated.step(td_r)["next"]
        for name in ("_positions", "_contaminated", "_sight", "_steps"):
            assert np.array_equal(getattr(repeated.base_env, name), getattr(plain.base_env, name)), name
        assert torch.allclose(nxt_r["pursuer", "reward"], total, atol=1e-5)
        assert torch.equal(nxt_r["done"].squeeze(-1), ~live)
        ended += int((~live).sum())
        if (~live).any():
            break
        td_r, td_p = nxt_r, td_p
    assert ended  # the rollout reached a capture or the timeout


def test_action_repeat_below_one_is_a_clear_error():
    with pytest.raises(ValueError, match="action_repeat=0 must be at least 1"):
        small_env(action_repeat=0)


def test_exploration_reward_pays_once_per_pixel_and_never_takes_back():
    env = small_env(batch_size=16, exploration_reward=0.5, max_steps=40)
    base = env.base_env
    td = env.reset()
    free = unpack_bits(base.bank.free[base._polygon_index], base.resolution)
    explored = free & ~unpack_bits(base._contaminated[:, 0], base.resolution)
    total = np.zeros(16)
    generator = torch.Generator().manual_seed(5)
    for _ in range(40):
        nxt = env.step(random_actions(td, generator))["next"]
        region = unpack_bits(base._contaminated[:, 0], base.resolution)
        first_time = free & ~region & ~explored
        explored |= first_time
        plain = np.where(nxt["terminated"].squeeze(-1).numpy(), 1.0, -base.config.time_penalty)
        bonus = nxt["pursuer", "reward"].squeeze(-1).numpy() - plain
        expected = 0.5 * first_time.sum(axis=(1, 2)) / base.bank.free_pixels[base._polygon_index]
        assert np.allclose(bonus, expected, atol=1e-6)
        assert (bonus >= -1e-7).all()
        total += bonus
        if nxt["done"].any():
            break
        td = nxt
    assert (total <= 0.5 + 1e-6).all() and total.max() > 0
