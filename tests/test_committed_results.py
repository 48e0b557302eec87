"""The committed benchmark (results/quick) is reproducible from a fresh clone: a committed
player replays its committed games exactly, with no training; and it fits in the repository."""

import json
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "results" / "quick"
REPLAYED = "III__sac_pebs__vs__rash__seed0"  # Table III's PEBS row, training seed 0
# issue 26 set 60 MB before issue 29's rows, each training of which adds its player (about 1 MB,
# the policy alone, float32: what the benchmark delivers) and its evaluations (about 0.3 MB):
# 72.7 MB with 25 of its 33 trainings (11 levers x 3 seeds), room for the other 8 and their exploits
RESULTS_LIMIT_BYTES = 90_000_000


@pytest.mark.slow  # pebs-eval plays 32 games
def test_a_committed_player_replays_its_committed_games(tmp_path, run_cli):
    """The first round of the committed evaluation (one game per sub-env, the same eval seed
    and polygons) played again from the committed player gives the committed outcomes."""
    committed = json.loads((RESULTS / "eval" / REPLAYED / "eval.json").read_text())
    job = next(j for j in json.loads((RESULTS / "jobs.json").read_text())["eval"] if j["name"] == REPLAYED)
    round_size = committed["config"]["env"]["batch_size"]
    overrides = []
    for override in job["overrides"]:
        key, value = override.split("=", 1)
        if key.endswith(".checkpoint"):  # the run dir's copy of the player -> the committed one
            value = str(RESULTS / "players" / Path(value).name)
        if key in ("eval.episodes", "eval.record"):
            continue
        overrides.append(f"{key}={value}")
    out = run_cli(
        "pebs-eval", *overrides, f"eval.episodes={round_size}", f"hydra.run.dir={tmp_path}", cwd=tmp_path, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    replayed = json.loads((tmp_path / "eval.json").read_text())
    assert replayed["episodes_detail"] == committed["episodes_detail"][:round_size]
    assert replayed["players"]["pursuer"]["train_seed"] == 0


@pytest.mark.parametrize(
    "name", sorted(p.name for p in (RESULTS / "players").iterdir()) if (RESULTS / "players").is_dir() else []
)
def test_every_committed_player_is_whole(name):
    from pebs.checkpoints import read_player, read_weights

    meta = read_player(RESULTS / "players" / name)
    for component in meta["weights"]:
        assert read_weights(RESULTS / "players" / name, component)  # sha256 checked
    manifest = json.loads((RESULTS / "manifest.json").read_text())
    assert manifest["trainings"][name]["train_commit"] == meta["commit"]


def test_the_manifest_names_paths_a_clone_has_not_the_machine_that_ran_it():
    """Every command and pending job in the manifest names its players and folders relative
    to the repository (``results/quick/players/...``), so a reader can paste it into a clone."""
    manifest = json.loads((RESULTS / "manifest.json").read_text())
    texts = [manifest["command"]] + [
        entry.get("command") or " ".join(entry["overrides"])
        for group in ("trainings", "evaluations")
        for entry in manifest[group].values()
    ]
    assert [t for t in texts if "=/" in t] == []


def test_the_committed_results_fit_in_the_limit():
    files = [p for p in RESULTS.parent.rglob("*") if p.is_file()]
    assert files, "no committed results"
    assert sum(p.stat().st_size for p in files) <= RESULTS_LIMIT_BYTES
