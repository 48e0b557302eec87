"""Tests of the scripted evaders (SPEC §5) and their Hydra configs.

Rollouts use the real env; scripted scenarios apply the env's own step rule
(:func:`pebs.world.motion.move_point`) to the decoded float32 action.
"""

from __future__ import annotations

import numpy as np
import pytest
from player_helpers import COMB, V, env_move, hand_bank, instantiate_player, observe

from pebs.baselines.evaders import GreedyEvader, RandomEvader, RashEvader
from pebs.baselines.scripted import EVADERS, make_player
from pebs.config import EnvConfig
from pebs.envs.pursuit_evasion import make_env
from pebs.world.geodesic import PolygonPaths
from pebs.world.motion import move_point
from pebs.world.navigation import RootedTree

# float32 observations and actions: a player told to stay may drift this much
STILL = 1e-6

L_SHAPE = np.array([(0.1, 0.1), (0.9, 0.1), (0.9, 0.4), (0.4, 0.4), (0.4, 0.9), (0.1, 0.9)])


def small_env(**overrides):
    kwargs = dict(batch_size=8, pool_size=4, resolution=64, n_vertices=20, n_reflex=6, seed=0)
    kwargs.update(overrides)
    return make_env(**kwargs)


def play(env, pursuer, evader, steps):
    """Roll ``steps`` batched steps, resetting finished sub-envs; per step the observations
    acted on, the next observations, the done flags and the polygon indices (numpy)."""
    td = env.reset()
    log = {"obs": [], "next": [], "done": [], "polygon": []}
    for _ in range(steps):
        td = evader(pursuer(td))
        log["obs"].append({a: td[a, "observation"].numpy().astype(np.float64) for a in ("pursuer", "evader")})
        log["polygon"].append(td["polygon_index"].numpy().copy())
        td = env.step(td)
        nxt = td["next"]
        log["next"].append({a: nxt[a, "observation"].numpy().astype(np.float64) for a in ("pursuer", "evader")})
        log["done"].append(nxt["done"].reshape(-1).numpy().copy())
        td = nxt
        if log["done"][-1].any():
            td["_reset"] = nxt["done"].clone()
            td = env.reset(td)
    return log


def test_static_evader_never_moves():
    env = small_env()
    config = env.base_env.config
    log = play(
        env,
        make_player("pursuer", "random", env.base_env.bank, config, seed=1),
        make_player("evader", "static", env.base_env.bank, config),
        60,
    )
    for obs, nxt, done in zip(log["obs"], log["next"], log["done"]):
        moved = np.hypot(*(nxt["evader"][:, 0:2] - obs["evader"][:, 0:2]).T)
        assert np.all(moved[~done] <= STILL)


@pytest.mark.slow  # full games
def test_rash_evader_does_not_move_while_hidden_and_flees_when_seen():
    env = small_env()
    config = env.base_env.config
    log = play(
        env,
        make_player("pursuer", "rls", env.base_env.bank, config, seed=0),
        make_player("evader", "rash", env.base_env.bank, config),
        config.max_steps,
    )
    fled = 0
    for obs, nxt in zip(log["obs"], log["next"]):
        moved = np.hypot(*(nxt["evader"][:, 0:2] - obs["evader"][:, 0:2]).T)
        hidden = obs["evader"][:, 2] < 0.5
        assert np.all(moved[hidden] <= STILL), moved[hidden].max()
        fled += int(np.sum((moved > 0.5 * V) & ~hidden))
    assert fled > 10  # not vacuous: it runs when seen


def test_rash_evader_runs_down_the_tree_away_from_the_pursuer():
    bank, (index,) = hand_bank(COMB)
    evader_player = RashEvader("evader", bank, EnvConfig())
    paths = PolygonPaths(COMB)
    pursuer = np.array([0.4, 0.1])  # stays put, looking straight up the tooth x in [0.35, 0.45]
    tree = RootedTree.build(paths, int(paths.locate(pursuer[None])[0]))

    def hops(triangle):
        n = 0
        while tree.parent[triangle] >= 0:
            triangle, n = tree.parent[triangle], n + 1
        return n

    evader = np.array([0.42, 0.33])
    depth, track = [], [evader]
    for t in range(60):
        assert paths.sees(pursuer, evader[None])[0]
        td = evader_player(observe("evader", evader, True, pursuer, index, t == 0))
        new = env_move(paths.vertices, evader, td["evader", "action"][0].numpy())
        depth.append(hops(int(paths.locate(evader[None])[0])))
        assert paths.geodesic_distance(pursuer, new) >= paths.geodesic_distance(pursuer, evader) - 1e-9
        evader = new
        track.append(evader)
    assert np.all(np.diff(depth) >= 0) and depth[-1] > depth[0]
    # it ends in a leaf of the tree rooted at the pursuer, at the tooth's far end, and stays
    assert not tree.children[int(paths.locate(evader[None])[0])] and evader[1] > 0.9
    assert max(np.hypot(*(p - evader)) for p in track[-5:]) <= STILL
    # out of sight it freezes
    pursuer = np.array([0.9, 0.15])
    assert not paths.sees(pursuer, evader[None])[0]
    for _ in range(5):
        td = evader_player(observe("evader", evader, False, pursuer, index, False))
        assert np.hypot(*(env_move(paths.vertices, evader, td["evader", "action"][0].numpy()) - evader)) <= STILL


@pytest.mark.slow  # long rollouts
def test_greedy_evader_step_is_best_against_the_pursuers_best_reply():
    env = small_env(full_visibility=True)
    config = env.base_env.config
    bank = env.base_env.bank
    greedy = make_player("evader", "greedy", bank, config)
    log = play(env, make_player("pursuer", "rls", bank, config), greedy, 40)
    checked = 0
    paths_of = {}
    for obs, nxt, done, polygons in zip(log["obs"], log["next"], log["done"], log["polygon"]):
        for b in np.nonzero(~done)[0]:
            index = int(polygons[b])
            paths = paths_of.setdefault(index, PolygonPaths(bank.polygon_vertices(index)))
            own, pursuer = obs["evader"][b, 0:2], obs["evader"][b, 3:5]

            def after_reply(points, paths=paths, pursuer=pursuer):
                return np.maximum(0.0, paths.geodesic_distances(pursuer, points) - V)

            chosen = after_reply(nxt["evader"][b, 0:2][None])[0]
            stay = after_reply(own[None])[0]
            assert chosen >= stay - 1e-6
            ends = np.array([move_point(paths.vertices, own[0], own[1], x, y, V) for x, y in greedy.candidates(own)])
            # 1e-5: a step stopped at a wall keeps 1e-6 off it perpendicular to the wall, so on a
            # grazing heading the evader's and this test's stop points differ by a few 1e-6
            assert chosen >= after_reply(ends).max() - 1e-5
            checked += 1
    assert checked > 100


def test_greedy_evader_ties_go_out_of_the_pursuers_sight():
    bank, (index,) = hand_bank(L_SHAPE)
    paths = PolygonPaths(L_SHAPE)
    evader, pursuer = np.array([0.38, 0.42]), np.array([0.42, 0.37])  # either side of the reflex corner
    config = EnvConfig(full_visibility=True)
    # every candidate tied: the choice must be one the pursuer cannot see
    everything_ties = GreedyEvader("evader", bank, config, tie_tolerance=1.0)
    td = everything_ties(observe("evader", evader, True, pursuer, index, True))
    end = env_move(paths.vertices, evader, td["evader", "action"][0].numpy())
    assert not paths.sees(pursuer, end[None])[0]
    assert np.hypot(*(end - evader)) > 0.25 * V


@pytest.mark.slow  # long rollouts
def test_random_evader_is_deterministic_per_seed_and_walks():
    def positions(seed):
        env = small_env()
        config = env.base_env.config
        evader = RandomEvader("evader", env.base_env.bank, config, seed=seed)
        log = play(env, make_player("pursuer", "random", env.base_env.bank, config, seed=9), evader, 30)
        return np.stack([n["evader"][:, 0:2] for n in log["next"]])

    a, b, c = positions(5), positions(5), positions(6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.hypot(*(a[-1] - a[0]).T).max() > 0.05


@pytest.mark.parametrize("name", sorted(EVADERS))
def test_evader_configs_instantiate_their_player(name, compose_config):
    env = small_env(transform=False, full_visibility=True)
    cfg = compose_config(f"+evader={name}")
    player = instantiate_player(cfg, "evader", name, env)
    assert type(player) is EVADERS[name]
    for key, value in vars(player.params).items():
        assert cfg.evader[key] == value


def test_bad_evader_parameters_are_clear_errors():
    env = small_env(transform=False)
    with pytest.raises(ValueError, match="child_choice='widest' is unknown"):
        make_player("evader", "rash", env.bank, env.config, child_choice="widest")
    with pytest.raises(ValueError, match="unknown parameter.*valid parameters: hold_steps, radius"):
        make_player("evader", "random", env.bank, env.config, radius_m=1.0)
    with pytest.raises(ValueError, match="plays the evader"):
        EVADERS["static"]("pursuer", env.bank, env.config)
