"""env.steering=geodesic: the env walks each target along the shortest path in W, move by move,
with the controller a learned player's steering="geodesic" plays with (sac_pebs_waypoint)."""

import numpy as np
import pytest
import torch

from pebs.baselines.steering import GeodesicSteering
from pebs.envs.pursuit_evasion import AGENTS, make_env

GAME = dict(batch_size=8, pool_size=4, resolution=64, n_reflex=8, max_steps=40, capture_radius=0.03, seed=3)


def held_targets(generator, b, old=None, keep=None):
    """Target points ``[B, 2]`` in ``[-1, 1]``, most of them kept from ``old`` (where ``keep``):
    a player walks to one for a while, around walls."""
    fresh = torch.rand(b, 2, generator=generator) * 2 - 1
    return fresh if old is None else torch.where(keep.unsqueeze(-1), old, fresh)


def test_the_envs_steering_takes_the_steps_a_steered_player_takes_in_play():
    steered_env = make_env(steering="geodesic", **GAME)
    play_env = make_env(**GAME)  # straight, the players steer themselves as in pebs-eval
    straight_env = make_env(**GAME)
    steering = {agent: GeodesicSteering(agent, play_env.base_env.bank, play_env.base_env.config) for agent in AGENTS}
    tds = [steered_env.reset(), play_env.reset(), straight_env.reset()]
    generator = torch.Generator().manual_seed(0)
    targets = {agent: held_targets(generator, GAME["batch_size"]) for agent in AGENTS}
    episodes_ended, differs_from_straight = 0, False
    for _ in range(120):
        keep = torch.rand(GAME["batch_size"], generator=generator) > 0.1
        for agent in AGENTS:
            targets[agent] = held_targets(generator, GAME["batch_size"], targets[agent], keep)
            for td in tds:
                td[agent, "action"] = targets[agent].clone()
            steering[agent](tds[1])
        stepped, tds = zip(
            *(env.step_and_maybe_reset(td) for env, td in zip((steered_env, play_env, straight_env), tds))
        )
        nxt, tds = [td["next"] for td in stepped], list(tds)
        np.testing.assert_array_equal(steered_env.base_env.positions, play_env.base_env.positions)
        assert torch.equal(nxt[0]["pursuer", "reward"], nxt[1]["pursuer", "reward"])
        episodes_ended += int(nxt[0]["done"].sum())
        differs_from_straight |= not np.array_equal(steered_env.base_env.positions, straight_env.base_env.positions)
    assert episodes_ended >= GAME["batch_size"]  # resets (an episode's first move is never stuck) were crossed
    assert differs_from_straight  # the targets behind walls were walked around


def test_a_target_held_for_k_moves_is_k_steered_moves():
    k = 3
    repeated, single = make_env(steering="geodesic", action_repeat=k, **GAME), make_env(steering="geodesic", **GAME)
    td_r, td_s = repeated.reset(), single.reset()
    generator = torch.Generator().manual_seed(1)
    for _ in range(6):
        for agent in AGENTS:
            td_r[agent, "action"] = torch.rand(GAME["batch_size"], 2, generator=generator) * 2 - 1
        for _ in range(k):
            for agent in AGENTS:
                td_s[agent, "action"] = td_r[agent, "action"]
            td_s = single.step(td_s)["next"]
        td_r = repeated.step(td_r)["next"]
        if td_r["done"].any() or td_s["done"].any():
            break
        np.testing.assert_array_equal(repeated.base_env.positions, single.base_env.positions)


def test_a_player_deciding_every_k_moves_in_a_steering_env_takes_the_steps_it_takes_holding_its_target_in_play():
    """Training's game (a k-move env that steers) against pebs-eval's (a one-move env, the player
    holding its target k moves and steering itself every move), up to each sub-env's first end,
    timeouts inside the k moves included (40 = 6 x 6 + 4)."""
    k, b = 6, GAME["batch_size"]
    trained, played = make_env(steering="geodesic", action_repeat=k, **GAME), make_env(**GAME)
    steering = {agent: GeodesicSteering(agent, played.base_env.bank, played.base_env.config) for agent in AGENTS}
    td_t, td_p = trained.reset(), played.reset()
    generator = torch.Generator().manual_seed(2)
    history, ended_at = [], np.full(b, -1)  # the played positions after each move; the move each row ended at
    while (ended_at < 0).any():
        alive = (ended_at < 0).copy()  # rows whose first episode goes on into this step
        targets = {agent: torch.rand(b, 2, generator=generator) * 2 - 1 for agent in AGENTS}
        for agent in AGENTS:
            td_t[agent, "action"] = targets[agent]
        for _ in range(k):
            for agent in AGENTS:
                td_p[agent, "action"] = targets[agent].clone()
                steering[agent](td_p)
            td_p = played.step(td_p)["next"]
            history.append(played.base_env.positions)
            ended = td_p["done"].reshape(-1).numpy() & (ended_at < 0)
            ended_at[ended] = len(history) - 1
        td_t = trained.step(td_t)["next"]
        last_move = np.where(ended_at >= 0, np.minimum(ended_at, len(history) - 1), len(history) - 1)
        expected = np.stack([history[m][r] for r, m in enumerate(last_move)])
        np.testing.assert_array_equal(trained.base_env.positions[alive], expected[alive])
        assert torch.equal(td_t["done"].reshape(-1)[torch.from_numpy(alive)], torch.from_numpy(ended_at[alive] >= 0))
    assert ((ended_at + 1) % k != 0).any()  # some sub-env ended inside an env step's k moves


def test_a_target_outside_the_unit_square_is_walked_to_as_the_clipped_target():
    envs = make_env(**GAME), make_env(**GAME)
    steerings = [GeodesicSteering("pursuer", env.base_env.bank, env.base_env.config) for env in envs]
    tds = [env.reset() for env in envs]
    generator = torch.Generator().manual_seed(4)
    for _ in range(20):
        outside = torch.rand(GAME["batch_size"], 2, generator=generator) * 6 - 3  # mostly outside [-1, 1]
        for td, steering, action in zip(tds, steerings, (outside, outside.clamp(-1, 1))):
            td["pursuer", "action"] = action.clone()
            td["evader", "action"] = torch.zeros(GAME["batch_size"], 2)
            steering(td)
        assert torch.equal(tds[0]["pursuer", "action"], tds[1]["pursuer", "action"])
        tds = [env.step(td)["next"] for env, td in zip(envs, tds)]
    np.testing.assert_array_equal(envs[0].base_env.positions, envs[1].base_env.positions)


def test_an_unknown_steering_is_a_clear_error():
    with pytest.raises(ValueError, match=r"env.steering='sideways' is not a steering; use straight or geodesic\."):
        make_env(steering="sideways", **GAME)
