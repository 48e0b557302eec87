"""The PettingZoo view (pebs.envs.pettingzoo): PettingZoo's own API and seed tests, the game's
rules as seen through it, its render modes, its players and its refusals."""

import math
import runpy
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from game_helpers import LEARNED_PLAYER, SMALL_GAME, user_warnings
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

import pebs.envs.pettingzoo as pz
from pebs.envs.pettingzoo import PIXEL_SCALE, ParallelPlayer, parallel_env
from pebs.envs.pursuit_evasion import RENDER_COLOURS

# PettingZoo recommends names like "player_0"; the game's agents are "pursuer" and "evader"
AGENT_NAMES = "We recommend agents to be named"
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pettingzoo_loop.py"


@pytest.fixture(autouse=True)
def no_window(monkeypatch):
    """No test opens a window, on a desktop either."""
    monkeypatch.setattr(pz, "display_missing", lambda: True)


@pytest.fixture(scope="module")
def game():
    """One small game for the tests that reset it with a seed of their own."""
    return parallel_env(render_mode="rgb_array", **SMALL_GAME)


def test_pettingzoos_parallel_api_test_passes_without_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(parallel_env(**SMALL_GAME), num_cycles=100)
    assert user_warnings(caught, ignore=(AGENT_NAMES,)) == []


def test_pettingzoos_parallel_seed_test_passes():
    parallel_seed_test(lambda: parallel_env(**SMALL_GAME))


def test_pettingzoos_api_test_passes_on_the_aec_conversion():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(parallel_to_aec(parallel_env(render_mode="rgb_array", **SMALL_GAME)), num_cycles=100)
    assert user_warnings(caught, ignore=(AGENT_NAMES,)) == []


def test_a_game_follows_the_rules_of_the_torchrl_env(game):
    env = game
    observations, infos = env.reset(seed=3)
    base = env.torchrl_env.base_env
    assert env.agents == ["pursuer", "evader"] and set(infos) == set(env.agents)
    steps = 0
    while env.agents:
        for agent in env.agents:
            assert env.observation_space(agent).contains(observations[agent])
            # the env's 0/1 images, scaled
            pixels = env.tensordict[agent, "pixels"][0].numpy()
            assert np.array_equal(observations[agent]["pixels"], pixels * PIXEL_SCALE)
            assert np.array_equal(observations[agent]["observation"], env.tensordict[agent, "observation"][0].numpy())
        state = env.state()
        assert state.dtype == np.float32 and env.state_space.contains(state)
        assert np.allclose(state[:4], base.positions.reshape(-1), atol=1e-6) and state[4] == pytest.approx(steps / 10)
        live = list(env.agents)
        observations, rewards, terminations, truncations, infos = env.step(
            {agent: env.action_space(agent).sample() for agent in live}
        )
        steps += 1
        assert set(rewards) == set(terminations) == set(truncations) == set(observations) == set(live)
        assert all(type(r) is float for r in rewards.values()) and rewards["pursuer"] == -rewards["evader"]
        assert all(type(f) is bool for f in (*terminations.values(), *truncations.values()))
        assert len(set(terminations.values())) == len(set(truncations.values())) == 1  # both agents at once
        if terminations["pursuer"] or truncations["pursuer"]:
            assert env.agents == []  # both leave together
            assert truncations["pursuer"] == (steps == 10 and not terminations["pursuer"])
    with pytest.raises(ValueError, match="call reset"):
        env.step({"pursuer": np.zeros(2), "evader": np.zeros(2)})


def test_actions_outside_the_box_are_clipped_and_non_finite_ones_refused(game):
    env = game
    states = []
    for pursuer, evader in (([5.0, -7.0], [3.0, 3.0]), ([1.0, -1.0], [1.0, 1.0])):
        env.reset(seed=11)
        env.step({"pursuer": np.array(pursuer, np.float32), "evader": np.array(evader, np.float32)})
        states.append(env.state())
    assert np.array_equal(states[0], states[1])
    env.reset(seed=11)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step({"pursuer": np.array([np.nan, 0.0]), "evader": np.zeros(2)})
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step({"pursuer": np.zeros(3), "evader": np.zeros(2)})
    with pytest.raises(ValueError, match="evader got none"):
        env.step({"pursuer": np.zeros(2)})


def test_bad_constructor_arguments_are_refused_in_one_sentence():
    with pytest.raises(ValueError, match=r"unknown env config keys \['resolutoin'\]; valid keys: .*'resolution'"):
        parallel_env(resolutoin=64)
    with pytest.raises(ValueError, match="plays one game"):
        parallel_env(batch_size=4)
    with pytest.raises(ValueError, match="render_mode='ansi' is not a render mode of this env"):
        parallel_env(render_mode="ansi")
    with pytest.raises(ValueError, match="no display"):
        parallel_env(render_mode="human")


def test_display_missing_reads_the_display_variables(monkeypatch):
    monkeypatch.undo()  # the real function, not the fixture's stand-in
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert pz.display_missing() and pz.render_modes() == ("rgb_array",)
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert not pz.display_missing() and pz.render_modes() == ("rgb_array", "human")


def test_rgb_array_shows_walls_the_pursuers_region_and_both_players(game):
    env = game
    env.reset(seed=5)
    picture = env.render()
    r = SMALL_GAME["resolution"]
    scale = math.ceil(256 / r)
    assert picture.shape == (r * scale, r * scale, 3) and picture.dtype == np.uint8
    raster = picture[::scale, ::scale][::-1]  # one screen pixel per raster pixel, rows following y again
    pursuer, evader = (env.tensordict[agent, "pixels"][0].numpy().astype(bool) for agent in ("pursuer", "evader"))
    disks = pursuer[1] | evader[1]
    colour = {name: np.array(rgb, np.uint8) for name, rgb in RENDER_COLOURS.items()}
    assert (raster[~pursuer[0] & ~disks] == colour["wall"]).all()
    assert (raster[pursuer[2] & ~disks] == colour["contaminated"]).all()
    assert (raster[pursuer[0] & ~pursuer[2] & ~disks] == colour["free"]).all()
    assert (raster[evader[1]] == colour["evader"]).all()
    assert (raster[pursuer[1] & ~evader[1]] == colour["pursuer"]).all() and (pursuer[1] & ~evader[1]).any()
    assert pursuer[2].any() and (~pursuer[0]).any()
    with pytest.raises(ValueError, match="use mode='rgb_array'"):
        env.torchrl_env.render("human")


def test_human_mode_draws_the_picture_in_a_figure(monkeypatch):
    import matplotlib.pyplot as plt

    plt.switch_backend("agg")  # figures, but no window, on a desktop too
    monkeypatch.setattr(pz, "display_missing", lambda: False)
    monkeypatch.setattr(pz, "_window_backend", lambda: None)  # stay on that file-only backend
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "cannot be shown" from the file-only backend
        env = parallel_env(render_mode="human", **SMALL_GAME)
        env.reset(seed=2)
        assert plt.get_figlabels() == ["pebs: pursuit-evasion"]
        figure = plt.figure("pebs: pursuit-evasion")  # the env's window
        image = figure.axes[0].images[0]
        assert env.render() is None and np.array_equal(image.get_array(), env.torchrl_env.render())
        env.step({agent: np.zeros(2, np.float32) for agent in env.agents})
        assert np.array_equal(image.get_array(), env.torchrl_env.render())
    env.close()
    assert not plt.fignum_exists(figure.number)


@pytest.mark.slow  # two games of the committed player
def test_a_learned_player_acts_from_the_env_reproducibly_leaving_torchs_stream_alone():
    env = parallel_env(**SMALL_GAME)
    actions = []
    for _ in range(2):
        pursuer = ParallelPlayer(env, "pursuer", str(LEARNED_PLAYER), seed=5)
        evader = ParallelPlayer(env, "evader", "rash", seed=5)
        with pytest.raises(ValueError, match="call env.reset" if not actions else "the game is over"):
            pursuer.act()
        env.reset(seed=1)
        before = torch.get_rng_state()
        moves = []
        while env.agents:
            move = {"pursuer": pursuer.act(), "evader": evader.act()}
            assert all(env.action_space(agent).contains(a) for agent, a in move.items())
            moves.append(move)
            env.step(move)
        assert torch.equal(torch.get_rng_state(), before)
        actions.append(moves)
    assert len(actions[0]) == len(actions[1]) > 0
    for a, b in zip(*actions):
        assert all(np.array_equal(a[agent], b[agent]) for agent in a)


def test_an_unknown_player_is_refused_with_the_known_ones(game):
    with pytest.raises(ValueError, match=r"evader 'sly' is neither a scripted evader \(greedy, random, rash, static\)"):
        ParallelPlayer(game, "evader", "sly")


def test_the_example_plays_a_game_to_its_end():
    main = runpy.run_path(str(EXAMPLE))["main"]
    assert main(seed=0, pool_size=2, n_reflex=5, max_steps=10) in ("pursuer", "evader")
