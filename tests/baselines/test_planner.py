"""The planner pursuer (pebs.baselines.planner): its model of the region update is the env's,
its scores are what the docstring says, it reads only its own information, and it plays."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_pursuers import first_episodes, play, small_env

from pebs.baselines.planner import PlannerPursuer, _visit, plan_scores, viewpoint_masks
from pebs.baselines.scripted import PURSUERS, make_player
from pebs.envs.pursuit_evasion import growth_steps
from pebs.world.raster import grow_bits, pack_bits, unpack_bits
from pebs.world.viewpoints import update_explored


def _bank_rasters(bank, index):
    n = bank.n_vertices[index]
    return (
        bank.vertices[index, :n],
        bank.beyond_y[index, :n],
        bank.free[index],
        bank.passable[index],
        bank.y_range[index],
    )


def test_a_visit_is_the_envs_region_update_exactly():
    """One move of the env (evader hidden) takes C to grow(C) minus what the pursuer surely
    sees at its new position: the planner's model of a visit, bit for bit."""
    env = small_env(transform=False, batch_size=16, n_vertices=24, n_reflex=8, seed=3)
    config, bank = env.config, env.bank
    td = env.reset()
    before = td["pursuer", "contaminated"].numpy().view(np.uint64).copy()
    rng = np.random.default_rng(0)
    td["pursuer", "action"] = torch.from_numpy(rng.uniform(-1, 1, (16, 2)).astype(np.float32))
    td["evader", "action"] = td["evader", "observation"][:, :2] * 2 - 1  # stays
    nxt = env.step(td)["next"]
    after = nxt["pursuer", "contaminated"].numpy().view(np.uint64)
    hidden = nxt["pursuer", "observation"][:, 2].numpy() < 0.5
    assert hidden.sum() >= 8
    n_grow = growth_steps(config, bank.resolution)
    for b in np.flatnonzero(hidden):
        index = int(nxt["polygon_index"][b])
        vertices, beyond_y, free, passable, y_range = _bank_rasters(bank, index)
        position = env._positions[b, 0][None].copy()
        mask = viewpoint_masks(vertices, beyond_y, free, y_range[0], y_range[1], config.window_halo_px, position)[0]
        explored = np.zeros_like(free)
        value, region, seen = _visit(before[b], explored, mask, 1.0, passable, free, n_grow, np.empty_like(free), 0.5)
        assert np.array_equal(region, after[b]), b
        grown = before[b].copy()
        grow_bits(grown, passable, free, n_grow, np.empty_like(free), bank.resolution)
        assert value == np.bitwise_count(grown & mask).sum()  # nothing explored yet: every pixel counts 1
        assert np.array_equal(seen, mask)


def test_scores_are_the_value_per_move_of_each_viewpoint_without_lookahead():
    """lookahead=0, a beam over every viewpoint: each score is (pixels of the grown region
    it sees, explored ones weighted) / moves, computed here with numpy; with require_fresh
    only the viewpoints that see an unexplored pixel of C keep theirs."""
    env = small_env(transform=False, n_vertices=24, n_reflex=8, seed=1)
    bank, config = env.bank, env.config
    td = env.reset()
    player = make_player("pursuer", "planner", bank, config)
    index = int(td["polygon_index"][0])
    polygon = player.cache.get(index)
    views = player.viewpoints(index, polygon)
    vertices, beyond_y, free, passable, y_range = _bank_rasters(bank, index)
    region = td["pursuer", "contaminated"][0].numpy().view(np.uint64).copy()
    rng = np.random.default_rng(1)
    explored = pack_bits(rng.random((bank.resolution, bank.resolution)) < 0.5) & free
    own = td["pursuer", "observation"][0, :2].double().numpy()
    distances = polygon.paths.geodesic_distances(own, views.points)
    v, n_grow, weight = config.step_length, growth_steps(config, bank.resolution), 0.3
    scores = plan_scores(
        region,
        explored,
        views.masks,
        distances,
        views.distances,
        v,
        0,
        len(views.points),
        passable,
        free,
        n_grow,
        weight,
        False,
    )
    first = plan_scores(
        region,
        explored,
        views.masks,
        distances,
        views.distances,
        v,
        0,
        len(views.points),
        passable,
        free,
        n_grow,
        weight,
        True,
    )
    sees_fresh = np.array([unpack_bits(region & ~explored & m, bank.resolution).any() for m in views.masks])
    assert sees_fresh.any() and not sees_fresh.all()
    assert np.array_equal(first[sees_fresh], scores[sees_fresh]) and np.all(first[~sees_fresh] == -1.0)
    positive = 0
    for k in range(len(views.points)):
        moves = max(1.0, np.ceil(distances[k] / v - 1e-9))
        grown = region.copy()
        grow_bits(grown, passable, free, int(moves) * n_grow, np.empty_like(free), bank.resolution)
        seen = unpack_bits(grown & views.masks[k], bank.resolution)
        old = unpack_bits(explored, bank.resolution)
        expected = ((seen & ~old).sum() + weight * (seen & old).sum()) / moves
        if unpack_bits(region & views.masks[k], bank.resolution).any():
            assert scores[k] == pytest.approx(expected, rel=1e-12), k
            positive += 1
        else:
            assert scores[k] == -1.0
    assert positive >= 3


def test_explored_rounds():
    free = pack_bits(np.ones((64, 64), bool))
    region = pack_bits(np.pad(np.ones((10, 64), bool), ((0, 54), (0, 0))))
    explored = np.zeros_like(free)
    assert not update_explored(explored, region, free)
    assert np.array_equal(explored, free & ~region)  # what is not contaminated was cleared
    grown = pack_bits(np.pad(np.ones((20, 64), bool), ((0, 44), (0, 0))))
    assert not update_explored(explored, grown, free)
    assert np.array_equal(explored, free & ~region)  # regrowth does not undo the round
    cleared = pack_bits(np.pad(np.ones((5, 64), bool), ((10, 49), (0, 0))))  # only recontaminated pixels left
    assert update_explored(explored, cleared, free)
    assert np.array_equal(explored, free & ~cleared)  # a new round: those count as unseen again


def test_planner_reads_only_its_own_information():
    env = small_env(batch_size=8, seed=2)
    bank, config = env.base_env.bank, env.base_env.config
    assert PURSUERS["planner"] is PlannerPursuer
    td = env.reset()

    def actions(tensordict):
        player = make_player("pursuer", "planner", bank, config, seed=5, randomisation=0.5)
        return player(tensordict.clone())["pursuer", "action"]

    player = make_player("pursuer", "planner", bank, config)
    assert set(player.in_keys) == {("pursuer", "observation"), "polygon_index", "is_init", ("pursuer", "contaminated")}
    base = actions(td)
    other = td.clone()
    other["state"] = torch.rand_like(other["state"])
    other["evader", "contaminated"] = torch.randint_like(other["evader", "contaminated"], -(2**62), 2**62)
    other["evader", "observation"] = torch.rand_like(other["evader", "observation"])
    other["evader", "pixels"] = 1 - other["evader", "pixels"]
    assert torch.equal(actions(other), base)
    emptier = td.clone()  # its own region does change its choices
    emptier["pursuer", "contaminated"] = torch.zeros_like(emptier["pursuer", "contaminated"])
    emptier["pursuer", "contaminated"][:, 40:] = td["pursuer", "contaminated"][:, 40:]
    assert not torch.equal(actions(emptier), base)


@pytest.mark.slow  # full games of the planner and RLS
def test_planner_finds_static_evaders_faster_than_rls():
    results = {}
    for name in ("planner", "rls"):
        env = small_env(seed=4)
        config = env.base_env.config
        pursuer = make_player("pursuer", name, env.base_env.bank, config, seed=0)
        evader = make_player("evader", "static", env.base_env.bank, config)
        results[name] = first_episodes(play(env, pursuer, evader, config.max_steps))
    assert all(captured for captured, _ in results["planner"]), results["planner"]
    assert sum(s for _, s in results["planner"]) < sum(s for _, s in results["rls"]), results


@pytest.mark.slow  # long rollouts
def test_planner_is_seeded():
    def trajectory(seed, randomisation):
        env = small_env(seed=6)
        config = env.base_env.config
        pursuer = make_player("pursuer", "planner", env.base_env.bank, config, seed=seed, randomisation=randomisation)
        evader = make_player("evader", "rash", env.base_env.bank, config, seed=0)
        return np.stack([o["pursuer"] for o in play(env, pursuer, evader, 40)["obs"]])

    assert np.array_equal(trajectory(0, 1.0), trajectory(0, 1.0))
    assert not np.array_equal(trajectory(0, 1.0), trajectory(1, 1.0))


def test_a_planner_without_round_memory_keeps_nothing_of_what_the_round_cleared():
    """round_memory=false: the explored mask stays empty over a rollout (every pixel of C counts as
    never cleared); the default keeps what it cleared."""
    kept = {}
    for memory in (True, False):
        env = small_env(seed=6)
        config = env.base_env.config
        pursuer = make_player("pursuer", "planner", env.base_env.bank, config, seed=0, round_memory=memory)
        evader = make_player("evader", "rash", env.base_env.bank, config, seed=0)
        play(env, pursuer, evader, 12)
        kept[memory] = [int(np.bitwise_count(m.explored).sum()) for m in pursuer._memory if m.explored is not None]
    assert kept[False] and all(n == 0 for n in kept[False])
    assert kept[True] and all(n > 0 for n in kept[True])


@pytest.mark.parametrize(
    "params, message",
    [
        ({"lookahead": -1}, "lookahead=-1 must be >= 0"),
        ({"randomisation": 1.5}, r"randomisation=1.5 must lie in \[0, 1\]"),
        ({"recontaminated_weight": -0.1}, r"recontaminated_weight=-0.1 must lie in \[0, 1\]"),
        ({"beam": 0}, "beam=0 must be >= 1"),
    ],
)
def test_bad_planner_parameters_are_one_sentence(params, message):
    env = small_env(transform=False)
    with pytest.raises(ValueError, match=f"^planner pursuer: {message}"):
        make_player("pursuer", "planner", env.bank, env.config, **params)


def test_labelling_the_learners_moves_infers_no_stuck_from_them():
    """train.expert_labels: where the planner only labels, the moves it would judge are the
    learner's; a learner that stays put must not make the planner think a wall stopped it."""
    env = small_env(transform=False, batch_size=8, n_vertices=24, n_reflex=8, seed=5)
    td = env.reset()
    planner = make_player("pursuer", "planner", env.bank, env.config)
    planner.labelling_rows = np.arange(8) < 4  # it labels rows 0-3 and plays rows 4-7
    planner(td.clone())
    td["is_init"] = torch.zeros_like(td["is_init"])  # the same episode, the pursuer where it was
    planner(td.clone())
    acted_twice = np.array([memory.step == 2 for memory in planner._memory])
    stuck = np.array([memory.stuck for memory in planner._memory])
    assert acted_twice.all()
    assert not stuck[:4].any()  # labelling: its own moves were never played, so never stopped
    assert stuck[4:].any()  # playing: it aimed away and did not move, so a wall stopped it
