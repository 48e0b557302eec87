"""pebs-eval as a user types it: bad names and values, determinism, one W&B run per job."""

import json

import pytest

from pebs.cli.eval import wandb_run


@pytest.mark.slow  # an app in a subprocess
def test_unknown_player_lists_the_valid_names(tmp_path, run_cli):
    out = run_cli("pebs-eval", "pursuer=lion", f"hydra.run.dir={tmp_path}", cwd=tmp_path)
    assert out.returncode != 0
    assert "lion" in out.stderr and "rls" in out.stderr and "greedy" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.slow  # an app in a subprocess
def test_non_positive_episodes_is_a_clear_error(tmp_path, run_cli):
    out = run_cli("pebs-eval", "eval.episodes=0", f"hydra.run.dir={tmp_path}", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.strip() == "error: eval.episodes=0 must be a positive number of episodes"


@pytest.mark.slow  # an app in a subprocess
def test_same_seed_same_numbers(tmp_path, run_cli):
    results = []
    for k in range(2):
        out = run_cli(
            "pebs-eval",
            "pursuer=random",
            "evader=static",
            "eval.episodes=6",
            "env.batch_size=3",
            "eval.progress=false",
            f"eval.out={tmp_path}/r{k}.json",
            f"hydra.run.dir={tmp_path}/{k}",
            cwd=tmp_path,
        )
        assert out.returncode == 0, out.stderr
        results.append(json.loads((tmp_path / f"r{k}.json").read_text()))
    assert results[0]["episodes_detail"] == results[1]["episodes_detail"]
    for key in ("success_rate", "capture_time", "capture_time_std", "success_rate_ci95", "capture_time_ci95"):
        assert results[0][key] == results[1][key]


@pytest.mark.slow  # starts W&B twice
def test_each_job_gets_its_own_wandb_run(tmp_path):
    import wandb
    from omegaconf import OmegaConf

    ids = []
    for job in range(2):
        cfg = OmegaConf.create(
            {"eval": {"wandb": True, "wandb_project": "pebs-test", "wandb_mode": "offline"}, "job": job}
        )
        with wandb_run(cfg, tmp_path, f"job{job}") as active:
            active.log({"metric": job})
            ids.append(active.id)
            assert dict(active.config)["job"] == job
        assert wandb.run is None  # finished: nothing leaks into the next job
    assert ids[0] != ids[1]


@pytest.mark.slow  # an app in a subprocess
def test_missing_checkpoint_is_one_sentence(tmp_path, run_cli):
    out = run_cli(
        "pebs-eval", "pursuer=learned", f"pursuer.checkpoint={tmp_path}/nope", f"hydra.run.dir={tmp_path}", cwd=tmp_path
    )
    assert out.returncode == 2
    assert out.stderr.strip().startswith("error: checkpoint") and "nope" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow  # an app in a subprocess
def test_a_seed_sweep_pools_each_match_up_beside_the_papers_numbers(tmp_path, run_cli):
    out = run_cli(
        "pebs-eval",
        "-m",
        "pursuer=rls",
        "evader=static",
        "eval.seed=0,1",
        "eval.episodes=3",
        "env.batch_size=3",
        "env.pool_size=3",
        "eval.progress=false",
        "eval.paper_table=I",
        f"hydra.sweep.dir={tmp_path}/sweep",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    pooled = json.loads((tmp_path / "sweep" / "pooled.json").read_text())
    assert len(pooled) == 1 and pooled[0]["episodes"] == 6 and pooled[0]["seeds"] == [0, 1]
    jobs = [json.loads((tmp_path / "sweep" / f"{k}_rls_vs_static" / "eval.json").read_text()) for k in (0, 1)]
    captured = sum(e["captured"] for job in jobs for e in job["episodes_detail"])
    assert pooled[0]["success_rate"] == captured / 6
    row = (tmp_path / "sweep" / "pooled.md").read_text().splitlines()[-1]
    assert row.startswith("| rls | static | partial | — |")
    assert row.endswith("| 6 | 0, 1 | 0.3 (0.2) | 1.0 (0.0) |")  # the paper's Table I RLS vs static


@pytest.mark.slow  # an app in a subprocess
def test_unknown_paper_table_is_one_sentence(tmp_path, run_cli):
    out = run_cli("pebs-eval", "eval.paper_table=V", f"hydra.run.dir={tmp_path}", cwd=tmp_path)
    assert out.returncode == 2
    assert (
        out.stderr.strip()
        == "error: eval.paper_table='V' is not a table of the paper; use one of I, II, III, IV or null."
    )


def _job(directory, overrides, seed, train_seed, setup, captured):
    """A finished pebs-eval job dir: its overrides and an eval.json of one learned pursuer."""
    (directory / ".hydra").mkdir(parents=True)
    (directory / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    episodes = [
        {
            "episode": k,
            "polygon": f"test/{k}",
            "captured": bool(c),
            "steps": 75 if c else 150,
            "capture_time": 0.5 if c else 1.0,
        }
        for k, c in enumerate(captured)
    ]
    result = {
        "seed": seed,
        "episodes_detail": episodes,
        "pursuer": "learned",
        "evader": "rash",
        "full_visibility": False,
        "players": {
            "pursuer": {"algo": "sac_pebs", "label": "sac_pebs@run", "train_seed": train_seed, "training": setup},
            "evader": {"name": "rash", "label": "rash"},
        },
    }
    (directory / "eval.json").write_text(json.dumps(result))


def test_a_key_added_later_at_the_value_older_runs_had_keeps_their_setup(tmp_path):
    from omegaconf import OmegaConf

    from pebs.runs import training_setup

    setups = {}
    for name, env in (("before", {}), ("straight", {"steering": "straight"}), ("waypoints", {"steering": "geodesic"})):
        (tmp_path / name).mkdir()
        config = {"algo": {"name": "sac_pebs"}, "env": {"resolution": 64, **env}, "train": {"seed": 0}}
        OmegaConf.save(OmegaConf.create(config), tmp_path / name / "config.yaml")
        setups[name] = training_setup(tmp_path / name)[1]
    assert setups["before"] == setups["straight"] != setups["waypoints"]


def test_runs_that_differ_only_in_their_training_seed_pool_into_one_row(tmp_path):
    from omegaconf import OmegaConf

    from pebs.cli.eval import MultirunSummary
    from pebs.runs import training_setup

    runs = {}
    for name, seed, weight in (("a_seed0", 0, 1.0), ("a_seed1", 1, 1.0), ("b_seed0", 0, 0.5)):
        (tmp_path / name / ".hydra").mkdir(parents=True)
        config = {
            "algo": {"name": "sac_pebs", "imitation_weight": weight},
            "resume": seed == 1,
            "train": {
                "seed": seed,
                "epochs": 200,
                "progress": seed == 0,
                "play_action_repeat": None if seed == 0 else 1,
                "play_steering": "straight" if seed == 0 else "geodesic",
            },
        }
        OmegaConf.save(OmegaConf.create(config), tmp_path / name / ".hydra" / "config.yaml")
        runs[name] = training_setup(tmp_path / name)
    assert runs["a_seed0"][0] == 0 and runs["a_seed1"][0] == 1
    # the seed, how the run was driven and how its players play do not count
    assert runs["a_seed0"][1] == runs["a_seed1"][1]
    assert runs["b_seed0"][1] != runs["a_seed0"][1]  # a training parameter does
    assert training_setup(tmp_path / "nowhere") == (None, None)

    sweep = tmp_path / "sweep"
    outcomes = {"a_seed0": [1, 1, 0, 0], "a_seed1": [1, 0, 0, 0], "b_seed0": [1, 1, 1, 1]}
    for k, name in enumerate(outcomes):
        _job(
            sweep / f"{k}_learned_vs_rash",
            ["pursuer=learned", f"pursuer.checkpoint=runs/{name}", "evader=rash"],
            7,
            runs[name][0],
            runs[name][1],
            outcomes[name],
        )
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep)}}, "eval": {"paper_table": None}})
    (sweep / "0_learned_vs_rash" / "row.md").write_text("| a |\n")
    MultirunSummary().on_multirun_end(config)
    pooled = json.loads((sweep / "pooled.json").read_text())
    assert len(pooled) == 2
    both = next(p for p in pooled if p["episodes"] == 8)
    assert both["train_seeds"] == [0, 1] and both["seeds"] == [7, 7]
    assert both["success_rate"] == 3 / 8
    assert both["success_rate_over_seeds"] == [0.375, 0.125]  # per-seed 0.5 and 0.25: mean and spread
    rows = (sweep / "pooled.md").read_text()
    assert "| sac_pebs (2 training seeds) | rash |" in rows and "eval 7; train 0, 1" in rows
    # eval.pool_ignore: a key the user knows has no effect (here the one that told b apart)
    config.eval.pool_ignore = ["algo.imitation_weight", "train.not_a_key"]
    MultirunSummary().on_multirun_end(config)
    pooled = json.loads((sweep / "pooled.json").read_text())
    assert len(pooled) == 1 and pooled[0]["episodes"] == 12 and pooled[0]["train_seeds"] == [0, 1, 0]
