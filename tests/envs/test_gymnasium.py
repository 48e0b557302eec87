"""The Gymnasium views (pebs.envs.gymnasium): Gymnasium's own env checker on both registered
ids (one against the committed learned player), the step's Python types, seeded episodes
that repeat, the default opponents and the refusals."""

import warnings

import gymnasium
import numpy as np
import pytest
from game_helpers import LEARNED_PLAYER, SMALL_GAME, user_warnings
from gymnasium.utils.env_checker import check_env

import pebs.envs.pettingzoo as pz
from pebs.envs.gymnasium import EVADER_ID, PURSUER_ID


@pytest.fixture(autouse=True)
def no_window(monkeypatch):
    """No test opens a window, on a desktop either: check_env makes the env in every
    render mode of its metadata, which lists "human" only where a display is."""
    monkeypatch.setattr(pz, "display_missing", lambda: True)


def checked(env_id: str, **kwargs):
    """Gymnasium's check_env on the env ``env_id`` made with ``kwargs``; the warnings it raised."""
    env = gymnasium.make(env_id, render_mode="rgb_array", **SMALL_GAME, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    return user_warnings(caught)


def test_the_evader_view_passes_gymnasiums_env_checker():
    assert checked(EVADER_ID) == []


def test_the_pursuer_view_against_a_learned_evader_passes_gymnasiums_env_checker():
    assert checked(PURSUER_ID, opponent=str(LEARNED_PLAYER)) == []


def test_steps_return_python_types_and_a_seeded_episode_repeats():
    env = gymnasium.make(f"pebs.envs.gymnasium:{EVADER_ID}", render_mode="rgb_array", **SMALL_GAME)
    assert env.unwrapped.opponent.player.name == "rls"  # the evader's default opponent
    episodes = []
    for _ in range(2):
        observation, info = env.reset(seed=9)
        env.action_space.seed(9)
        trace, done = [observation["observation"]], False
        while not done:
            observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
            assert env.observation_space.contains(observation)
            trace.append((observation["observation"], reward))
            done = terminated or truncated
        episodes.append(trace)
    assert len(episodes[0]) == len(episodes[1]) > 1
    for a, b in zip(*episodes):
        assert all(np.array_equal(x, y) for x, y in zip(a, b))
    picture = env.render()
    assert picture.dtype == np.uint8 and picture.ndim == 3 and picture.shape[2] == 3


def test_the_pursuers_default_opponent_is_the_rash_evader():
    env = gymnasium.make(PURSUER_ID, **SMALL_GAME)
    assert env.unwrapped.opponent.player.name == "rash" and env.unwrapped.agent == "pursuer"


def test_bad_arguments_are_refused_in_one_sentence():
    known = r"\(greedy, planner, random, rls\)"
    with pytest.raises(ValueError, match=rf"pursuer 'lion' is neither a scripted pursuer {known}"):
        gymnasium.make(EVADER_ID, opponent="lion", **SMALL_GAME)
    with (
        pytest.raises(ValueError, match="render_mode='ansi' is not a render mode"),
        pytest.warns(UserWarning, match="not in the possible render_modes"),
    ):  # gymnasium.make's own warning
        gymnasium.make(EVADER_ID, render_mode="ansi", **SMALL_GAME)
    with pytest.raises(ValueError, match=r"unknown env config keys \['n_reflexes'\]; valid keys"):
        gymnasium.make(PURSUER_ID, n_reflexes=5)
    with pytest.raises(ValueError, match="agent='referee' is not a side"):
        gymnasium.make(EVADER_ID, agent="referee")
    with pytest.raises(ValueError, match="trained at resolution 64"):
        gymnasium.make(EVADER_ID, opponent=str(LEARNED_PLAYER), **{**SMALL_GAME, "resolution": 128})
