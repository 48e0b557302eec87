"""Tests of the scripted pursuers (SPEC §5), their registry and their Hydra configs.

Dynamics in the scripted scenarios are the env's own step rule
(:func:`pebs.world.motion.move_point`) applied to the decoded float32 action; geodesics
come from :class:`pebs.world.geodesic.PolygonPaths` (tested in ``tests/world``).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import shapely
import torch
from player_helpers import COMB, V, env_move, hand_bank, instantiate_player, observe
from scipy.stats import chisquare
from tensordict.nn import TensorDictSequential

from pebs.baselines.pursuers import GreedyPursuer, RandomPursuer, RLSPursuer
from pebs.baselines.scripted import EVADERS, PURSUERS, make_player
from pebs.cli.common import CONFIG_PATH
from pebs.config import EnvConfig
from pebs.envs.pursuit_evasion import make_env
from pebs.world.geodesic import PolygonPaths
from pebs.world.geometry import point_in_polygon
from pebs.world.navigation import CORNER_OFFSET, PolygonCache, RootedTree

U_SHAPE = np.array([(0.1, 0.1), (0.9, 0.1), (0.9, 0.9), (0.7, 0.9), (0.7, 0.3), (0.3, 0.3), (0.3, 0.9), (0.1, 0.9)])


def small_env(**overrides):
    kwargs = dict(batch_size=8, pool_size=4, resolution=64, n_vertices=16, n_reflex=4, seed=0)
    kwargs.update(overrides)
    return make_env(**kwargs)


def play(env, pursuer, evader, steps):
    """Roll ``steps`` batched steps, resetting finished sub-envs.

    Returns per-step lists of the observations acted on (``obs[agent]`` ``[B, 5]``), the
    next observations, the done flags and the terminated flags, all numpy.
    """
    td = env.reset()
    log = {"obs": [], "next": [], "done": [], "terminated": [], "polygon": []}
    for _ in range(steps):
        td = evader(pursuer(td))
        log["obs"].append({a: td[a, "observation"].numpy().copy() for a in ("pursuer", "evader")})
        log["polygon"].append(td["polygon_index"].numpy().copy())
        td = env.step(td)
        nxt = td["next"]
        log["next"].append({a: nxt[a, "observation"].numpy().copy() for a in ("pursuer", "evader")})
        log["done"].append(nxt["done"].reshape(-1).numpy().copy())
        log["terminated"].append(nxt["terminated"].reshape(-1).numpy().copy())
        td = nxt
        if log["done"][-1].any():
            td["_reset"] = nxt["done"].clone()
            td = env.reset(td)
    return log


def first_episodes(log):
    """Per sub-env, (captured, steps) of its first episode (steps = T when it timed out)."""
    done = np.stack(log["done"])
    terminated = np.stack(log["terminated"])
    out = []
    for b in range(done.shape[1]):
        t = int(np.argmax(done[:, b]))
        assert done[t, b], "every first episode ends within the rollout"
        out.append((bool(terminated[t, b]), t + 1))
    return out


# --------------------------------------------------------------------------------------
# RLS: search
# --------------------------------------------------------------------------------------


def test_rooted_tree_leaf_counts_match_the_dual_tree():
    paths = PolygonPaths(COMB)
    for root in range(paths.n_triangles):
        tree = RootedTree.build(paths, root)
        np.testing.assert_array_equal(tree.leaf_counts, paths.subtree_leaf_counts(root))
        assert tree.parent[root] == -1 and all(
            tree.parent[c] == t for t in range(paths.n_triangles) for c in tree.children[t]
        )


@pytest.mark.slow  # 8000 draws
def test_target_leaf_is_uniform_over_the_other_leaves():
    env = small_env(n_vertices=40, n_reflex=8, transform=False)
    player = RLSPursuer("pursuer", env.bank, env.config)
    rng = np.random.default_rng(0)
    draws = 4000
    for index in range(2):
        paths = PolygonPaths(env.bank.polygon_vertices(index))
        root = paths.leaves()[0]
        others = [leaf for leaf in paths.leaves() if leaf != root]
        picks = [player.choose_target_leaf(paths, root, rng) for _ in range(draws)]
        assert set(picks) <= set(others)
        counts = np.array([picks.count(leaf) for leaf in others])
        assert chisquare(counts).pvalue > 1e-3, counts
        # the test discriminates: a uniform child at each node would be far from uniform
        tree = RootedTree.build(paths, root)
        naive = {}

        def descend(node, p, tree=tree, naive=naive):
            kids = tree.children[node]
            if not kids:
                naive[node] = naive.get(node, 0.0) + p
            for c in kids:
                descend(c, p / len(kids))

        descend(root, 1.0)
        assert chisquare(counts, np.array([naive[leaf] for leaf in others]) * draws).pvalue < 1e-6


def test_search_walks_leaf_to_leaf_at_full_speed():
    bank, (index,) = hand_bank(COMB)
    player = RLSPursuer("pursuer", bank, EnvConfig(), seed=1)
    paths = PolygonPaths(COMB)
    position = np.array([0.5, 0.1])
    rounds, started = [], None
    for t in range(300):
        td = player(observe("pursuer", position, False, None, index, t == 0))
        memory = player._memory[0]
        if started is None or memory.root_leaf != rounds[-1][0]:
            if started is not None:
                rounds[-1] += (t - started,)
            rounds.append((memory.root_leaf, memory.target_leaf, position.copy()))
            started = t
        new = env_move(paths.vertices, position, td["pursuer", "action"][0].numpy())
        assert point_in_polygon(paths.vertices, new[0], new[1])
        assert np.hypot(*(new - position)) <= V + 1e-9
        position = new
    leaves = set(paths.leaves())
    complete = [r for r in rounds[1:] if len(r) == 4]
    assert len(complete) >= 5
    for root, target, start, steps in complete:
        assert root in leaves and target in leaves and target != root
        # a round ends on entering the target leaf: never later than walking to its centroid
        walk = paths.geodesic_distance(start, paths.centroids[target])
        assert steps <= math.ceil(walk / V) + 2, (root, target, steps, walk / V)


@pytest.mark.slow  # full games
def test_rls_captures_a_static_evader_in_small_polygons():
    env = small_env()
    config = env.base_env.config
    pursuer = make_player("pursuer", "rls", env.base_env.bank, config, seed=0)
    evader = make_player("evader", "static", env.base_env.bank, config)
    episodes = first_episodes(play(env, pursuer, evader, config.max_steps))
    assert sum(c for c, _ in episodes) >= 7, episodes
    assert np.mean([s / config.max_steps if c else 1.0 for c, s in episodes]) < 0.5


# --------------------------------------------------------------------------------------
# RLS: the lion's chase
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "polygon, start, evader_start, drift",
    [
        (U_SHAPE, (0.2, 0.8), (0.8, 0.8), (0.0, 0.0)),  # static evader round two corners
        (COMB, (0.12, 0.6), (0.9, 0.85), (0.0, 0.0)),  # the path runs along walls
        (COMB, (0.12, 0.6), (0.65, 0.75), (0.0, -0.01)),  # a slowly fleeing evader
        (U_SHAPE, (0.2, 0.8), (0.8, 0.5), (0.0, 0.01)),
    ],
)
def test_lion_chase_stays_on_the_roots_path_and_never_backs_off(polygon, start, evader_start, drift):
    bank, (index,) = hand_bank(polygon)
    # the chase from an evader out of sight round corners: it reacts to the flag, not its sight
    player = RLSPursuer("pursuer", bank, EnvConfig(full_visibility=True), sight="observation")
    paths = PolygonPaths(polygon)
    vertices = paths.vertices
    pursuer, evader = np.array(start), np.array(evader_start)
    root = pursuer.astype(np.float32).astype(np.float64)  # r: the position at the first sighting
    from_root = [0.0]
    for t in range(200):
        td = player(observe("pursuer", pursuer, True, evader, index, t == 0))
        action = td["pursuer", "action"][0].numpy()
        target = (action.astype(np.float64) + 1.0) * 0.5
        assert player._memory[0].mode == "chase"
        np.testing.assert_allclose(player._memory[0].chase_root, root)
        if np.hypot(*(evader - pursuer)) > V:  # the lion's waypoint, not the final lunge
            assert np.hypot(*(target - pursuer)) <= V + 1e-6
            if not any(drift):  # on the shortest path root -> evader (inset at corners)
                path = shapely.LineString(paths.shortest_path(root, evader))
                assert path.distance(shapely.Point(target)) <= 1.01 * CORNER_OFFSET
        pursuer = env_move(vertices, pursuer, action)
        evader = env_move(vertices, evader, 2 * (evader + drift) - 1)
        from_root.append(paths.geodesic_distance(root, pursuer))
        if np.hypot(*(pursuer - evader)) <= 0.04 and paths.sees(pursuer, evader[None])[0]:
            break
    else:
        pytest.fail("the lion did not catch the evader in 200 steps")
    assert np.all(np.diff(from_root) >= -1e-9), np.diff(from_root).min()
    # it advances at (nearly) full speed: the path only costs corner rounding
    assert t + 1 <= math.ceil(from_root[-1] / V) + 4


def test_lost_sight_walks_to_the_last_seen_position_then_searches():
    """The pre-calibration rule, kept reachable as ``on_lost="last_seen"``."""
    bank, (index,) = hand_bank(U_SHAPE)
    player = RLSPursuer("pursuer", bank, EnvConfig(), on_lost="last_seen")
    paths = PolygonPaths(U_SHAPE)
    pursuer, last_seen = np.array([0.2, 0.8]), np.array([0.2, 0.2])
    player(observe("pursuer", pursuer, True, last_seen, index, True))
    for t in range(40):  # noqa: B007 (t is read after the loop)
        td = player(observe("pursuer", pursuer, False, None, index, False))
        mode = player._memory[0].mode
        if mode == "search":
            break
        assert mode == "lost"
        pursuer = env_move(paths.vertices, pursuer, td["pursuer", "action"][0].numpy())
    assert mode == "search"
    assert np.hypot(*(pursuer - last_seen)) <= 1e-6
    assert t <= math.ceil(0.6 / V) + 2


def test_lost_sight_starts_a_search_round_rooted_at_the_own_triangle():
    """The default ``on_lost="search"``: at once a new round from where it stands, its target
    leaf drawn from the tree rooted at the own triangle (uniform among all leaves)."""
    bank, (index,) = hand_bank(COMB)
    player = RLSPursuer("pursuer", bank, EnvConfig(), seed=3)
    paths = PolygonPaths(COMB)
    start, evader = np.array([0.5, 0.15]), np.array([0.4, 0.6])
    targets = set()
    for _ in range(40):
        td = player(observe("pursuer", start, True, evader, index, True))  # a new episode each trial
        assert player._memory[0].mode == "chase"
        pursuer = env_move(paths.vertices, start, td["pursuer", "action"][0].numpy())
        td = player(observe("pursuer", pursuer, False, None, index, False))
        memory = player._memory[0]
        assert memory.mode == "search" and memory.root_leaf == int(paths.locate(pursuer[None])[0])
        targets.add(memory.target_leaf)
        # the first step heads along the geodesic to the drawn leaf, at full speed
        goal = paths.centroids[memory.target_leaf]
        moved = env_move(paths.vertices, pursuer, td["pursuer", "action"][0].numpy())
        assert paths.geodesic_distance(moved, goal) < paths.geodesic_distance(pursuer, goal) - 0.9 * V
    leaves = set(int(t) for t in paths.leaves())
    assert targets <= leaves and len(targets) >= 3  # random among the comb's leaves, not a fixed one


@pytest.mark.parametrize("sight, chases", [("line_of_sight", False), ("observation", True)])
def test_full_visibility_rls_reacts_to_its_line_of_sight_only(sight, chases):
    """Under full visibility the flag is always set; by default RLS chases only an evader it
    sees (a line-of-sight algorithm searches first), ``sight="observation"`` chases at once."""
    bank, (index,) = hand_bank(U_SHAPE)
    player = RLSPursuer("pursuer", bank, EnvConfig(full_visibility=True), sight=sight)
    pursuer, behind_wall = np.array([0.2, 0.8]), np.array([0.8, 0.8])  # the U's two arms
    assert not PolygonPaths(U_SHAPE).sees(pursuer, behind_wall[None])[0]
    player(observe("pursuer", pursuer, True, behind_wall, index, True))
    assert (player._memory[0].mode == "chase") == chases
    in_sight = np.array([0.2, 0.5])
    player(observe("pursuer", pursuer, True, in_sight, index, False))
    assert player._memory[0].mode == "chase"


@pytest.mark.slow  # long rollouts
def test_rls_is_deterministic_per_seed_with_the_calibrated_rules():
    env = small_env()
    logs = []
    for _ in range(2):
        pursuer = make_player("pursuer", "rls", env.base_env.bank, env.base_env.config, seed=5)
        evader = make_player("evader", "rash", env.base_env.bank, env.base_env.config, seed=6)
        env.set_seed(11)
        logs.append(play(env, pursuer, evader, 60))
    for a, b in zip(logs[0]["obs"], logs[1]["obs"]):
        assert np.array_equal(a["pursuer"], b["pursuer"])


def test_rls_rejects_unknown_rules():
    env = small_env()
    with pytest.raises(ValueError, match="on_lost='wander' is not one of search, nearest_leaf, last_seen"):
        make_player("pursuer", "rls", env.base_env.bank, env.base_env.config, on_lost="wander")
    with pytest.raises(ValueError, match="sight='xray' is not one of line_of_sight, observation"):
        make_player("pursuer", "rls", env.base_env.bank, env.base_env.config, sight="xray")


# --------------------------------------------------------------------------------------
# Greedy and random pursuers
# --------------------------------------------------------------------------------------


def test_greedy_pursuer_catches_a_static_evader_at_full_speed():
    env = small_env(full_visibility=True)
    config = env.base_env.config
    pursuer = make_player("pursuer", "greedy", env.base_env.bank, config)
    evader = make_player("evader", "static", env.base_env.bank, config)
    log = play(env, pursuer, evader, 60)
    first = log["obs"][0]
    polygons = log["polygon"][0]
    for b, (captured, steps) in enumerate(first_episodes(log)):
        assert captured
        paths = PolygonPaths(env.base_env.bank.polygon_vertices(int(polygons[b])))
        start = paths.geodesic_distance(first["pursuer"][b, 0:2], first["evader"][b, 0:2])
        assert steps <= math.ceil((start - config.capture_radius) / config.step_length) + 3


def test_full_visibility_players_refuse_partial_visibility():
    env = small_env(transform=False)
    with pytest.raises(ValueError, match=r"set env\.full_visibility=true"):
        GreedyPursuer("pursuer", env.bank, env.config)
    with pytest.raises(ValueError, match=r"set env\.full_visibility=true"):
        make_player("evader", "greedy", env.bank, env.config)


@pytest.mark.slow  # long rollouts
def test_random_pursuer_is_deterministic_per_seed_and_keeps_its_targets():
    def actions(seed):
        env = small_env()
        config = env.base_env.config
        pursuer = RandomPursuer("pursuer", env.base_env.bank, config, seed=seed, hold_steps=5)
        evader = make_player("evader", "static", env.base_env.bank, config)
        td = env.reset()
        out = []
        for _ in range(20):
            td = evader(pursuer(td))
            out.append(td["pursuer", "action"].clone())
            td = env.step(td)["next"]
        return torch.stack(out)

    a, b, c = actions(3), actions(3), actions(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    assert torch.all(a.abs() <= 1.0)
    # each target is kept for hold_steps steps (the unit square: a target outside W is never reached)
    assert torch.equal(a[0:5], a[0:1].expand(5, -1, -1)) and not torch.equal(a[4], a[5])


# --------------------------------------------------------------------------------------
# Registry, interface, configs
# --------------------------------------------------------------------------------------


def test_registry_names_and_unknown_name_error():
    assert sorted(PURSUERS) == ["greedy", "planner", "random", "rls"]
    assert sorted(EVADERS) == ["greedy", "random", "rash", "static"]
    env = small_env(transform=False)
    with pytest.raises(ValueError) as error:
        make_player("pursuer", "foo", env.bank, env.config)
    assert str(error.value) == "unknown pursuer 'foo'; valid pursuers: greedy, planner, random, rls"
    with pytest.raises(ValueError, match="valid evaders: greedy, random, rash, static"):
        make_player("evader", "rls", env.bank, env.config)
    with pytest.raises(ValueError, match="unknown parameter.*valid parameters: n_headings"):
        make_player("pursuer", "rls", env.bank, env.config, n_headingz=8)
    with pytest.raises(ValueError, match="plays the pursuer"):
        RLSPursuer("evader", env.bank, env.config)


def test_players_are_tensordict_policies():
    env = small_env()
    config = env.base_env.config
    pursuer = make_player("pursuer", "rls", env.base_env.bank, config)
    evader = make_player("evader", "rash", env.base_env.bank, config)
    policy = TensorDictSequential(pursuer, evader)
    assert ("pursuer", "observation") in pursuer.in_keys and pursuer.out_keys == [("pursuer", "action")]
    td = policy(env.reset())
    for agent in ("pursuer", "evader"):
        action = td[agent, "action"]
        assert action.shape == (8, 2) and action.dtype == torch.float32 and action.abs().max() <= 1
    assert env.action_spec.is_in(td.select(("pursuer", "action"), ("evader", "action")))


@pytest.mark.parametrize("name", sorted(PURSUERS))
def test_pursuer_configs_instantiate_their_player(name, compose_config):
    env = small_env(transform=False, full_visibility=True)
    cfg = compose_config(f"+pursuer={name}")
    player = instantiate_player(cfg, "pursuer", name, env)
    assert type(player) is PURSUERS[name]
    for key, value in vars(player.params).items():
        assert cfg.pursuer[key] == value


def test_misspelt_config_key_fails_at_composition(tmp_path, compose_config):
    shutil.copytree(Path(CONFIG_PATH) / "pursuer", tmp_path / "pursuer")
    with open(tmp_path / "pursuer" / "rls.yaml", "a") as f:
        f.write("n_headingz: 8\n")
    with pytest.raises(Exception, match="n_headingz"):
        compose_config("+pursuer=rls", config_dir=tmp_path)


def test_corner_targets_sit_just_inside_w():
    env = small_env(n_vertices=40, n_reflex=15, transform=False)
    for index in range(len(env.bank)):
        polygon = PolygonCache.for_bank(env.bank).get(index)
        vertices = polygon.vertices
        offset = np.hypot(*(polygon.corner_targets - vertices).T)
        assert np.all(offset <= CORNER_OFFSET * (1 + 1e-9)) and np.all(offset > 0)
        assert all(point_in_polygon(vertices, x, y) for x, y in polygon.corner_targets)
        assert np.mean(offset > 0.99 * CORNER_OFFSET) > 0.9
