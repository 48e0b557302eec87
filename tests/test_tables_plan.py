"""pebs-tables' planning of table=all and the statistics over training seeds (no training)."""

from collections import Counter
from math import comb
from pathlib import Path

import pytest

from pebs.statistics import improvement, mcnemar_exact, rank_agreement, seed_intervals
from pebs.tables import (
    BEYOND_PAPER,
    EXPLOITED,
    METHODS,
    SCALES,
    TABLE_METHODS,
    method_overrides,
    plan,
    tables_a_subset_fills,
)


def test_table_all_shares_each_training_between_the_tables(tmp_path):
    maps = tmp_path / "maps"
    maps.mkdir()
    (maps / "index.json").write_text("{}")
    trains, evals, rows = plan("all", "quick", 3, tmp_path, map_set=str(maps))
    methods = {*TABLE_METHODS["III"], "sac_mlp_full"}
    assert sorted(j.name for j in trains) == sorted(f"{m}_seed{k}" for m in methods for k in range(3))
    # the paper's methods, then those beyond it, each seed-major with PEBS first: a run stopped
    # part-way has one seed of every method of the paper
    beyond = len(BEYOND_PAPER) * 3
    paper, after = trains[:-beyond], trains[-beyond:]
    assert [j.name for j in paper[:2]] == ["sac_pebs_seed0", "sac_pebs_two_step_seed0"]
    assert [j.name for j in after] == [f"{m}_seed{k}" for k in range(3) for m in BEYOND_PAPER]
    assert [j.name.rsplit("_seed", 1)[1] for j in paper] == sorted(j.name.rsplit("_seed", 1)[1] for j in paper)
    assert Counter(r.table for r in rows) == {"I": 10, "II": 6, "III": 23, "IV": 18, "crossplay": 6 * 6}
    # cross-play: one job where both players are scripted, else one per training seed, and two
    # methods' players meet seed k against seed k
    cross = {(r.pursuer, r.evader): r.jobs for r in rows if r.table == "crossplay"}
    assert len(cross[("rls", "rash")]) == 1 and len(cross[("rls", "sac_pebs")]) == len(cross[("sac_cnn", "rash")]) == 3
    met = {j.name: j.overrides for j in evals}
    for k, name in enumerate(cross[("sac_cnn", "sac_pebs")]):
        checkpoints = [o.split("=", 1)[1] for o in met[name] if ".checkpoint=" in o]
        assert [Path(c).name for c in checkpoints] == [f"sac_cnn_seed{k}", f"sac_pebs_seed{k}"]
    assert [j.name for j in evals if j.kind == "exploit"] == [f"exploit__{p}" for p in EXPLOITED]
    assert len({j.name for j in evals}) == len(evals)
    # every learned side plays an exported player of a planned training
    players = {o.split("=", 1)[1] for j in evals for o in j.overrides if o.split("=")[0].endswith(".checkpoint")}
    assert players == {str(tmp_path.resolve() / "players" / j.name) for j in trains}


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_composes_with_every_scales_preset(method, compose_config):
    """A method's overrides are valid keys of each scale's preset (a key only one algorithm has
    fails here, not hours into a benchmark)."""
    for scale in SCALES.values():
        cfg = compose_config(*scale["train"], *method_overrides(method), config_name="train")
        assert cfg.pursuer.name == "learned"


def test_the_dagger_teacher_decides_every_move_with_the_presets_moves_and_discount(compose_config):
    quick = compose_config(*SCALES["quick"]["train"], config_name="train")
    dagger = compose_config(*SCALES["quick"]["train"], *method_overrides("sac_pebs_dagger"), config_name="train")
    assert dagger.env.action_repeat == 1 and dagger.train.expert_labels and dagger.expert_pursuer.name == "planner"
    moves = quick.train.frames_per_epoch * quick.env.action_repeat
    assert dagger.train.frames_per_epoch * dagger.env.action_repeat == moves
    assert dagger.algo.gamma**quick.env.action_repeat == pytest.approx(quick.algo.gamma, abs=1e-4)


def method_and_preset(compose_config, method: str, changes: list[str]):
    """The quick preset composed with ``method``'s overrides, and the preset alone; asserts that
    the two differ in nothing but the dotted keys ``changes``."""
    from omegaconf import OmegaConf

    preset = compose_config(*SCALES["quick"]["train"], config_name="train")
    composed = compose_config(*SCALES["quick"]["train"], *method_overrides(method), config_name="train")
    restored = OmegaConf.to_container(composed)
    for key in changes:
        group, name = key.split(".")
        restored[group][name] = preset[group][name]
    assert restored == OmegaConf.to_container(preset)
    return composed, preset


def test_dagger_at_the_presets_decisions_changes_only_the_labels(compose_config):
    labels, _ = method_and_preset(compose_config, "sac_pebs_dagger_repeat6", ["train.expert_labels"])
    assert labels.train.expert_labels and labels.env.action_repeat == 6


def test_the_annealed_cloning_method_changes_only_when_the_cloning_weight_falls(compose_config):
    from pebs.training.experts import imitation_scale

    annealed, preset = method_and_preset(compose_config, "sac_pebs_cloning_annealed", ["train.imitation_anneal_from"])
    # the whole last curriculum stage: full weight up to its first epoch, none in the last epoch
    scales = [imitation_scale(annealed, epoch) for epoch in range(annealed.train.epochs)]
    first = annealed.train.epochs - annealed.train.curriculum_every
    assert scales[: first + 1] == [1.0] * (first + 1) and scales[-1] == 0.0
    assert all(a > b for a, b in zip(scales[first:], scales[first + 1 :]))
    assert all(imitation_scale(preset, e) == 1.0 for e in (0, 199))


def test_cloning_harder_changes_only_the_cloning_weight_and_the_expert_games(compose_config):
    from pebs.envs.pursuit_evasion import AGENTS
    from pebs.training.experts import ExpertRows

    harder, preset = method_and_preset(
        compose_config, "sac_pebs_cloning_harder", ["algo.imitation_weight", "train.expert_share"]
    )
    assert harder.algo.imitation_weight == 4 * preset.algo.imitation_weight
    # self-play, both sides cloning: a block of 12 sub-envs per side against its expert, 8 of the 32 left to self-play
    rows = ExpertRows(harder, AGENTS, lambda agent: True)
    assert [int(rows.games[agent].sum()) for agent in AGENTS] == [12, 12]
    assert int((~rows.in_expert_game).sum()) == 8


def test_the_long_last_stage_gives_20_reflex_vertices_110_of_the_same_200_epochs(compose_config):
    from pebs.training.curriculum import stage_reflex

    longer, preset = method_and_preset(compose_config, "sac_pebs_long_last_stage", ["train.curriculum_every"])
    assert longer.train.epochs == preset.train.epochs == 200
    stages = Counter(stage_reflex(longer, epoch) for epoch in range(longer.train.epochs))
    assert stages == {5: 30, 10: 30, 15: 30, 20: 110}
    assert Counter(stage_reflex(preset, epoch) for epoch in range(200)) == {5: 50, 10: 50, 15: 50, 20: 50}


def test_more_updates_doubles_the_updates_per_decision_and_nothing_else(compose_config):
    more, preset = method_and_preset(compose_config, "sac_pebs_more_updates", ["train.updates_per_epoch"])
    per_decision = [c.train.updates_per_epoch / c.train.frames_per_epoch for c in (more, preset)]
    assert per_decision == [1 / 8, 1 / 16]


def test_the_mixture_policy_changes_the_policy_s_components_and_nothing_else(compose_config):
    mixture, preset = method_and_preset(compose_config, "sac_pebs_mixture", ["algo.policy_components"])
    assert (mixture.algo.policy_components, preset.algo.policy_components) == (4, 1)


def test_the_viewpoint_method_changes_only_the_pursuer_s_algorithm(compose_config):
    from pebs.players import side_algorithm_config

    viewpoints, preset = method_and_preset(compose_config, "sac_pebs_viewpoints", ["pursuer.algo"])
    pursuer, evader = (side_algorithm_config(viewpoints, agent) for agent in ("pursuer", "evader"))
    assert (pursuer["name"], evader["name"]) == ("sac_pebs_viewpoints", "sac_pebs")
    # the preset's algo settings reach the viewpoint pursuer as they reach PEBS's; it adds n_viewpoints
    pebs = side_algorithm_config(preset, "pursuer")
    own = {"_target_", "name"}
    assert {k: v for k, v in pursuer.items() if k not in own | {"n_viewpoints", "round_memory"}} == {
        k: v for k, v in pebs.items() if k not in own
    }
    assert pursuer["imitation_weight"] == 1.0 and pursuer["n_viewpoints"] == 8 and pursuer["round_memory"] is False


def test_the_viewpoint_mixture_makes_only_the_viewpoint_pursuer_a_mixture(compose_config):
    from omegaconf import OmegaConf

    from pebs.players import side_algorithm_config

    preset = compose_config(*SCALES["quick"]["train"], config_name="train")
    both = compose_config(
        *SCALES["quick"]["train"], *method_overrides("sac_pebs_viewpoints_mixture"), config_name="train"
    )
    alone = compose_config(*SCALES["quick"]["train"], *method_overrides("sac_pebs_viewpoints"), config_name="train")
    pursuer, evader = (side_algorithm_config(both, agent) for agent in ("pursuer", "evader"))
    assert pursuer == {**side_algorithm_config(alone, "pursuer"), "policy_components": 4}
    assert evader == side_algorithm_config(preset, "evader") and evader["policy_components"] == 1
    # nothing else differs from the viewpoint method
    composed = OmegaConf.to_container(both)
    composed["pursuer"]["params"] = {}
    assert composed == OmegaConf.to_container(alone)


def test_the_anchored_viewpoint_method_changes_only_the_pursuer_s_algorithm_and_its_policy_builds(compose_config):
    from pebs.losses import ALGORITHMS
    from pebs.players import side_algorithm_config

    anchors, preset = method_and_preset(compose_config, "sac_pebs_viewpoint_anchors", ["pursuer.algo"])
    pursuer, evader = (side_algorithm_config(anchors, agent) for agent in ("pursuer", "evader"))
    assert (pursuer["name"], evader["name"]) == ("sac_pebs_viewpoint_anchors", "sac_pebs")
    assert evader == side_algorithm_config(preset, "evader")
    # the preset's algo settings reach it, and they are ones its policy takes (one free component)
    params = ALGORITHMS["sac_pebs_viewpoint_anchors"].Params(
        **{k: v for k, v in pursuer.items() if k not in {"_target_", "name"}}
    )
    assert (params.n_viewpoints, params.free_components, params.imitation_weight) == (8, 1, 1.0)


def test_the_round_memory_method_is_the_anchored_method_with_round_memory(compose_config):
    from omegaconf import OmegaConf

    anchored = compose_config(
        *SCALES["quick"]["train"], *method_overrides("sac_pebs_viewpoint_anchors"), config_name="train"
    )
    memory = compose_config(
        *SCALES["quick"]["train"], *method_overrides("sac_pebs_viewpoint_anchors_memory"), config_name="train"
    )
    composed = OmegaConf.to_container(memory)
    assert composed["pursuer"]["params"] == {"round_memory": True}
    composed["pursuer"]["params"] = {}
    assert composed == OmegaConf.to_container(anchored)


@pytest.mark.parametrize("setting", ["policy_components=4", "free_components=0"])
def test_an_anchored_policy_with_a_setting_it_does_not_take_is_one_sentence(setting):
    from pebs.losses import ALGORITHMS

    key, value = setting.split("=")
    with pytest.raises(ValueError, match=rf"sac_pebs_viewpoint_anchors: .*{key}={value}.*(leave them|set algo)"):
        ALGORITHMS["sac_pebs_viewpoint_anchors"].Params(**{key: int(value)})


@pytest.mark.parametrize("share", [1.0, -0.1])
def test_an_annealing_start_outside_the_training_names_the_key_and_its_range(share, compose_config):
    from pebs.training.experts import imitation_scale

    cfg = compose_config(*SCALES["quick"]["train"], f"train.imitation_anneal_from={share}", config_name="train")
    with pytest.raises(ValueError, match=r"train.imitation_anneal_from=.* must be a share of train.epochs in \[0, 1\)"):
        imitation_scale(cfg, 0)


@pytest.mark.parametrize("scale", sorted(SCALES))
def test_the_waypoint_method_trains_and_plays_with_geodesic_steering_and_changes_nothing_else(scale, compose_config):
    from omegaconf import OmegaConf

    preset = OmegaConf.to_container(compose_config(*SCALES[scale]["train"], config_name="train"))
    waypoint = compose_config(*SCALES[scale]["train"], *method_overrides("sac_pebs_waypoint"), config_name="train")
    assert waypoint.env.steering == "geodesic" and waypoint.train.play_steering == "geodesic"
    waypoint = OmegaConf.to_container(waypoint)
    waypoint["env"]["steering"] = preset["env"]["steering"]
    waypoint["train"]["play_steering"] = preset["train"]["play_steering"]
    assert waypoint == preset


def test_a_subset_of_methods_says_which_tables_it_cannot_fill():
    filled, missing = tables_a_subset_fills(["sac_pebs_two_step"], "sac_mlp")
    assert filled == ["III"]
    assert missing == {
        "I": "sac_method=sac_mlp among the methods",
        "II": "one of " + ", ".join(TABLE_METHODS["II"]),
        "IV": "one of " + ", ".join(TABLE_METHODS["IV"]),
        "crossplay": "one of " + ", ".join(TABLE_METHODS["crossplay"]),
    }
    with pytest.raises(ValueError, match="fills no table"):
        plan("all", "quick", 1, "/tmp", methods=["sac_mlp_full"], sac_method="sac_cnn")


@pytest.mark.slow  # bootstrap intervals
def test_rliable_intervals_over_seeds_repeat_and_bracket_the_point():
    values = [0.70, 0.72, 0.69]
    a, b = seed_intervals(values), seed_intervals(values)
    assert a == b and a["mean"] == pytest.approx(sum(values) / 3) and a["iqm"] == pytest.approx(a["mean"])
    assert min(values) - 1e-12 <= a["mean_ci"][0] <= a["mean"] <= a["mean_ci"][1] <= max(values) + 1e-12
    assert improvement([0.8, 0.9], [0.1, 0.2]) == (1.0, [1.0, 1.0])
    p, (low, high) = improvement([0.5, 0.6, 0.7], [0.55, 0.65])
    assert p == pytest.approx(0.5) and low < p < high  # 3 of 6 pairs above


@pytest.mark.slow  # bootstrap intervals
def test_bootstrap_intervals_do_not_depend_on_what_drew_from_numpy_before():
    """rliable's resamplers draw from ``np.random`` (not the ``random_state`` handed to them):
    the same scores give the same intervals whatever state the global generator is in, and the
    caller's state is left as it was (a table published twice repeats exactly)."""
    import numpy as np

    scores, others = [0.7244, 0.6674, 0.6720], [0.69, 0.695]
    np.random.seed(1)
    first = seed_intervals(scores), improvement(scores, others)
    np.random.rand(17)  # another consumer of the global generator
    state = np.random.get_state()
    assert (seed_intervals(scores), improvement(scores, others)) == first
    assert np.random.rand() == (np.random.set_state(state), np.random.rand())[1]


def test_rank_agreement_is_kendalls_tau_over_shared_names():
    agreement = rank_agreement({"a": 0.1, "b": 0.5, "c": 0.9, "ours_only": 0.3}, {"a": 0.2, "b": 0.4, "c": 0.6, "d": 1})
    assert agreement["methods"] == ["a", "b", "c"] and agreement["tau"] == pytest.approx(1.0)
    assert rank_agreement({"a": 0.1, "b": 0.2}, {"a": 0.1, "b": 0.2}) is None


def test_mcnemar_is_the_binomial_test_on_the_games_one_player_alone_wins():
    assert mcnemar_exact(5, 0) == pytest.approx(2 * 0.5**5)  # all 5 discordant games one way
    assert mcnemar_exact(3, 7) == mcnemar_exact(7, 3) == pytest.approx(2 * sum(comb(10, k) for k in range(4)) / 2**10)
    assert mcnemar_exact(4, 4) == 1.0 and mcnemar_exact(0, 0) == 1.0


def test_game_by_game_counts_each_learned_seed_against_rls_and_finds_the_games_none_captures():
    from pebs.tables import Row, games_markdown, games_records

    def result(captured, polygons="abcd"):
        return {
            "episodes_detail": [
                {"episode": k, "polygon": p, "captured": c} for k, (p, c) in enumerate(zip(polygons, captured))
            ]
        }

    rows = [Row("rls", "rash", False), Row("planner", "rash", False), Row("sac_pebs", "rash", False)]
    results = [
        [("III__rls__vs__rash__seed0", result([True, True, False, False]))],
        [("III__planner__vs__rash__seed0", result([True] * 4))],  # scripted: no row of its own here
        [
            ("III__sac_pebs__vs__rash__seed0", result([True, False, True, False])),
            ("III__sac_pebs__vs__rash__seed1", None),  # not evaluated yet
            ("III__sac_pebs__vs__rash__seed2", result([False, False, True, False])),
        ],
    ]
    records, hard = games_records(rows, results)
    assert [(r["pursuer"], r["seed"]) for r in records] == [("sac_pebs", "0"), ("sac_pebs", "2")]
    first = records[0]
    assert (first["both"], first["only it"], first["only rls"], first["neither"]) == (1, 1, 1, 1)
    assert first["SR"] == 0.5 and first["rls SR"] == 0.5 and first["McNemar p"] == 1.0
    assert (records[1]["only it"], records[1]["only rls"]) == (1, 2)
    # episodes 1 and 3 no learned seed captures; RLS captures episode 1
    assert hard == {"games": 4, "players": 2, "episodes": [1, 3], "reference_captures": [1]}
    text = games_markdown("III", records, hard)
    assert "same 4 games" in text and "| sac_pebs | 2 | 0.250 | 0.500 | 0 | 1 | 2 | 1 | 1 |" in text
    assert text.endswith("Games no learned player captures (of 2): 2 (episodes 1, 3); rls captures 1 of them.\n")
    assert games_records(rows[1:], results[1:]) == ([], None)  # no RLS row: nothing to compare with
    results[2][0] = ("III__sac_pebs__vs__rash__seed0", result([True] * 4, polygons="abce"))
    with pytest.raises(ValueError, match="III__sac_pebs__vs__rash__seed0 played other games than rls's"):
        games_records(rows, results)


def test_pebs_probability_of_improvement_waits_for_two_of_its_seeds():
    """One PEBS run against one other is a 0 or a 1 with a zero-width CI, so Table III leaves the
    column empty until a second PEBS seed is evaluated."""
    from pebs.tables import Row, table_records

    def summary(per_seed):
        mean = sum(per_seed) / len(per_seed)
        return {
            "capture_time": 0.5,
            "capture_time_std": 0.1,
            "capture_time_ci95": [0.4, 0.6],
            "success_rate": mean,
            "success_rate_std": 0.4,
            "success_rate_ci95": [mean - 0.05, mean + 0.05],
            "capture_time_over_seeds": [0.5, 0.0],
            "success_rate_over_seeds": [mean, 0.0],
            "episodes": 200,
            "seeds": [7] * len(per_seed),
            "success_rate_per_seed": per_seed,
            "capture_time_per_seed": [0.5] * len(per_seed),
        }

    rows = [Row("rls", "rash", False), Row("sac_pebs", "rash", False)]
    one = table_records("III", rows, [summary([0.78]), summary([0.70])])
    assert one[0]["P(PEBS better SR)"] is None
    two = table_records("III", rows, [summary([0.78]), summary([0.70, 0.80])])
    assert two[0]["P(PEBS better SR)"] == 0.5  # one of PEBS's two seeds above RLS's


def test_an_exploit_line_names_a_learned_pursuer_by_its_player_not_a_path(tmp_path):
    import json

    from pebs.cli.tables import exploit_line

    def job(name, *overrides):
        return {"name": name, "kind": "exploit", "overrides": list(overrides)}

    learned = job("exploit__sac_pebs", "pursuer=learned", "pursuer.checkpoint=/machine/run/players/sac_pebs_seed0")
    scripted = job("exploit__rls", "pursuer=rls")
    for name, pursuer, checkpoint in (
        ("exploit__sac_pebs", "sac_pebs@/machine/run/players/sac_pebs_seed0", "/machine/run/players/sac_pebs_seed0"),
        ("exploit__rls", "rls", None),
    ):
        folder = tmp_path / "eval" / name
        folder.mkdir(parents=True)
        summary = {
            "pursuer_config": {"checkpoint": checkpoint},
            "results": {"rash": {"success_rate": 0.7}},
            "lowest": {"evader": "rash", "success_rate": 0.7},
        }
        (folder / "exploit.json").write_text(json.dumps(summary))
        (folder / "exploit.md").write_text(f"| header |\n|---|\n| {pursuer} | 0.700 | 0.700 (rash) | 200 |\n")
    assert exploit_line(tmp_path, learned) == "| sac_pebs_seed0 | 0.700 | 0.700 (rash) | 200 |"
    assert exploit_line(tmp_path, scripted) == "| rls | 0.700 | 0.700 (rash) | 200 |"
    assert exploit_line(tmp_path, job("exploit__planner", "pursuer=planner")) == "| exploit__planner | not run yet |"
