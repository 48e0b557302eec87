"""pebs-tables end to end at the smoke scale (Table III: every method, RLS, the paper's
columns), idempotent re-runs, bad input, and pebs-report checked in a headless browser."""

import csv
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from pebs.report import shown_strips
from pebs.results import CURVE_DIGITS, PUBLISHED_CURVES, publish_evaluation, round_curve, strip_tables

METHODS = [
    "sac_mlp",
    "sac_mlp_lidar",
    "sac_mlp_sampling",
    "sac_cnn",
    "sac_cnn_rnn",
    "maddpg",
    "sac_pebs",
    "sac_pebs_two_step",
]
# the runs below train the paper's methods only (those beyond it have their own tests)
PAPERS_METHODS = "methods=[" + ",".join(METHODS) + "]"
TABLE_TIMEOUT_S = 900  # seconds a smoke table may take (it trains every method)


@pytest.fixture(scope="module")
def table_run(tmp_path_factory, run_cli):
    directory = tmp_path_factory.mktemp("tables") / "III_smoke"
    out = run_cli(
        "pebs-tables",
        "table=III",
        "scale=smoke",
        PAPERS_METHODS,
        "launcher=basic",
        f"hydra.run.dir={directory}",
        f"results={directory.parent / 'results'}",
        cwd=directory.parent,
        timeout=TABLE_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return directory, out


@pytest.mark.slow  # an app that trains, in a subprocess
def test_table_III_smoke_trains_every_method_and_writes_the_tables(table_run):
    directory, out = table_run
    for method in METHODS:
        progress = json.loads((directory / "train" / f"{method}_seed0" / "progress.json").read_text())
        assert progress["epoch"] == progress["epochs"]
    rows = list(csv.DictReader((directory / "table_III.csv").open()))
    assert [r["pursuer"] for r in rows] == ["rls", "planner", *METHODS]
    assert all(r["evader"] == "rash" and int(r["episodes"]) == 4 for r in rows)
    paper = {r["pursuer"]: (r["paper CT"], r["paper SR"]) for r in rows}
    assert paper["rls"] == ("0.51", "0.68") and paper["sac_pebs_two_step"] == ("0.433", "0.72")
    assert paper["sac_mlp"] == paper["planner"] == ("—", "—")  # the paper has no such rows
    text = (directory / "table_III.md").read_text()
    table, note = text.split("\n\n")
    assert text in out.stdout and table.count("\n") == 1 + len(rows)
    assert note.startswith("Rank agreement with the paper's SR ordering over the 8 rows both report (rls, ")
    assert "\\begin{tabular}" in (directory / "table_III.tex").read_text()
    games = (directory / "games_III.md").read_text()  # each learned seed against RLS, game by game
    assert all(f"| {method} | 0 |" in games for method in METHODS) and "same 4 games" in games


def test_a_published_curve_keeps_its_steps_and_six_digits_of_each_value():
    text = "1024,6.622894349316296\n2048,845.8706808398034\n3072,-1.2345678e-09\n"
    rounded = round_curve(text)
    assert rounded == "1024,6.62289\n2048,845.871\n3072,-1.23457e-09\n" and CURVE_DIGITS == 6
    assert round_curve(rounded) == rounded  # publishing a published curve again changes nothing
    assert round_curve("step,value\n5,nan\n") == "step,value\n5,nan\n"  # lines that are not numbers pass through


@pytest.mark.slow  # an app that trains, in a subprocess
def test_the_runner_publishes_players_curves_evaluations_and_a_manifest(table_run):
    directory, _ = table_run
    results = directory.parent / "results"
    for method in METHODS:
        meta = json.loads((results / "players" / f"{method}_seed0" / "player.json").read_text())
        assert meta["format"] == "pebs-player" and meta["train_seed"] == 0
        # Table III plays only each method's pursuer: the results keep it, the run dir both sides
        assert list(meta["players"]) == ["pursuer"]
        assert len(list((results / "players" / f"{method}_seed0").glob("*.safetensors"))) == 1
        run_meta = json.loads((directory / "players" / f"{method}_seed0" / "player.json").read_text())
        assert set(run_meta["players"]) == {"pursuer", "evader"}
        curves = sorted((results / "train" / f"{method}_seed0").rglob("scalars/**/*.csv"))
        # the curves the report draws and a few more; the others (alpha, entropy, ...) in the run dir
        logged = sorted((directory / "train" / f"{method}_seed0").rglob("scalars/**/*.csv"))
        keys, run_keys = (
            {c.as_posix().split("/scalars/", 1)[1].removesuffix(".csv") for c in cs} for cs in (curves, logged)
        )
        assert keys == run_keys & set(PUBLISHED_CURVES) and run_keys - keys
        for curve in curves:  # the run's curve, each value to CURVE_DIGITS significant digits
            relative = curve.relative_to(results / "train" / f"{method}_seed0")
            assert curve.read_text() == round_curve((directory / "train" / f"{method}_seed0" / relative).read_text())
    manifest = json.loads((results / "manifest.json").read_text())
    assert manifest["command"].startswith("pebs-tables table=III scale=smoke")
    training = manifest["trainings"]["sac_pebs_seed0"]
    assert (
        training["command"]
        == "pebs-train experiment=smoke train.epochs=1 train.eval_every=0 algo=sac_pebs train.seed=0"
        and training["wall_s"] > 0
        and training["train_commit"]
    )
    evaluation = manifest["evaluations"]["III__sac_pebs__vs__rash__seed0"]
    assert evaluation["eval_commit"] and evaluation["train_commits"]["pursuer"] == training["train_commit"]
    assert evaluation["wall_s"] > 0 and evaluation["episodes"] == 4
    assert {r["pursuer"] for r in manifest["rows"]} == {"rls", "planner", *METHODS}
    assert (results / "table_III.csv").read_text() == (directory / "table_III.csv").read_text()
    assert (results / "report.html").exists() and (results / "jobs.json").exists()
    assert not list(results.rglob("checkpoints")) and not list(results.rglob(".*.tmp"))


@pytest.mark.slow  # an app that trains, in a subprocess
def test_a_fresh_run_dir_takes_the_published_work_and_trains_nothing(table_run, tmp_path, run_cli):
    """What a clone of the repository does: the results folder holds the players and the
    evaluations, so the same command in a new run dir retrains and re-evaluates nothing."""
    directory, _ = table_run
    fresh = tmp_path / "III_smoke"
    # a player published whole by an older runner: the run keeps only the side its tables play
    published = directory.parent / "results" / "players" / "sac_mlp_seed0"
    shutil.rmtree(published)
    shutil.copytree(directory / "players" / "sac_mlp_seed0", published)
    out = run_cli(
        "pebs-tables",
        "table=III",
        "scale=smoke",
        PAPERS_METHODS,
        "launcher=basic",
        f"hydra.run.dir={fresh}",
        f"results={directory.parent / 'results'}",
        cwd=tmp_path,
        timeout=TABLE_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "launching" not in out.stdout and not (fresh / "train").exists()
    assert all(f"{m}_seed0: taken from" in out.stdout for m in METHODS)
    assert (fresh / "table_III.md").read_text() == (directory / "table_III.md").read_text()
    assert "train sac_mlp_seed0: its published player keeps only the sides played (pursuer)" in out.stdout
    assert list(json.loads((published / "player.json").read_text())["players"]) == ["pursuer"]


@pytest.mark.slow  # an app that trains, in a subprocess
def test_a_second_run_skips_finished_work_and_redoes_a_corrupt_evaluation(table_run, tmp_path, run_cli):
    directory, _ = table_run
    broken = directory / "eval" / "III__sac_mlp__vs__rash__seed0" / "eval.json"
    broken.write_text('{"episodes": 4')
    out = run_cli(
        "pebs-tables",
        "table=III",
        "scale=smoke",
        PAPERS_METHODS,
        "launcher=basic",
        f"hydra.run.dir={directory}",
        cwd=directory.parent,
        timeout=TABLE_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert all(f"train {m}_seed0: found finished, skipped" in out.stdout for m in METHODS)
    assert "eval: launching 1 job(s) (basic): III__sac_mlp__vs__rash__seed0" in out.stdout
    assert json.loads(broken.read_text())["episodes"] == 4


@pytest.mark.slow  # an app in a subprocess
def test_a_failed_job_does_not_stop_the_others_and_is_named(table_run, tmp_path, run_cli):
    """A benchmark's jobs are independent: one that fails is recorded and reported at the end
    (joblib's launcher would otherwise cancel every job after it); the same command retries it."""
    directory, _ = table_run
    copy = tmp_path / "III_smoke"
    shutil.copytree(directory, copy)
    # sac_mlp's row is planned before sac_mlp_lidar's: joblib (one job at a time) runs them in that order
    failing, after = "III__sac_mlp__vs__rash__seed0", "III__sac_mlp_lidar__vs__rash__seed0"
    weights = copy / "players" / "sac_mlp_seed0" / "pursuer.safetensors"
    intact = weights.read_bytes()
    weights.write_bytes(intact + b"altered")  # its sha256 no longer matches: the evaluation refuses it
    for name in (failing, after):
        (copy / "eval" / name / "eval.json").unlink()
    args = ["pebs-tables", "table=III", "scale=smoke", PAPERS_METHODS, "launcher=joblib", f"hydra.run.dir={copy}"]
    out = run_cli(*args, cwd=tmp_path, timeout=TABLE_TIMEOUT_S)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert (
        f"1 job(s) of {copy} failed (eval/{failing}); the others ran and the tables hold what finished." in out.stderr
    )
    assert json.loads((copy / "eval" / after / "eval.json").read_text())["episodes"] > 0
    assert "does not match the sha256" in json.loads((copy / "eval" / failing / "failed.json").read_text())["error"]
    assert (copy / "table_III.md").exists()
    weights.write_bytes(intact)
    again = run_cli(*args, cwd=tmp_path, timeout=TABLE_TIMEOUT_S)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "eval: launching 1 job(s) (joblib): " + failing in again.stdout
    assert not (copy / "eval" / failing / "failed.json").exists()


@pytest.mark.slow  # an app in a subprocess
@pytest.mark.parametrize(
    "args, message",
    [
        (["table=V"], "error: unknown table 'V'; known tables: I, II, III, IV, crossplay, or all for every one."),
        (
            ["phases=[train,test]", "table=III", "scale=smoke", "methods=[sac_mlp]"],
            "error: phases=['train', 'test']: test is not a phase; use a subset of ['train', 'eval'] ([] writes the "
            "tables from what is finished).",
        ),
        (["scale=huge"], "error: unknown scale 'huge'; known scales: smoke, quick, paper."),
        (
            ["table=IV", "map_set=nowhere"],
            "error: Table IV plays on the imported Gibson maps, but nowhere holds no map "
            "set; run `pebs-maps source=gibson out=nowhere` first (or set map_set=DIR).",
        ),
    ],
)
def test_bad_input_is_one_sentence(args, message, tmp_path, run_cli):
    out = run_cli("pebs-tables", *args, f"hydra.run.dir={tmp_path}", cwd=tmp_path, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == message


@pytest.mark.slow  # an app that trains, in a subprocess
def test_report_renders_the_tables_curves_and_games_in_a_browser(table_run, tmp_path, run_cli):
    directory, _ = table_run
    out = run_cli("pebs-report", str(directory), "--out", str(tmp_path / "report.html"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium is not installed (scripts/setup.sh installs it where it may: apt-get as root)")
    dom = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom", (tmp_path / "report.html").as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    loaded = dom.split('data-images-loaded="', 1)[1].split('"', 1)[0]
    ok, total = map(int, loaded.split("/"))
    assert total >= 4 and ok == total  # learning curves, strips, GIFs, belief figures: every one decoded
    assert dom.count("<tr>") >= 1 + 10  # Table III: header and ten rows
    assert "sac_pebs_two_step" in dom and "0.433" in dom and "learning curves" in dom
    assert "evaluated at commit" in dom


def test_a_tables_report_shows_tables_iii_and_iv_games_and_lists_the_others():
    strips = [
        Path(f"run/eval/{name}/episode_0000_strip.png")
        for name in ("I__rls__vs__static__seed0", "III__rls__vs__rash__seed0", "II__sac_pebs__vs__learned__seed0")
        + ("IV__planner__vs__rash__seed0", "IIIx__odd__seed0", "crossplay__a__vs__b__seed0")
    ]
    shown, listed = shown_strips(strips)
    assert [p.parent.name for p in shown] == ["III__rls__vs__rash__seed0", "IV__planner__vs__rash__seed0"]
    assert listed == [p for p in strips if p not in shown]
    plain = [Path("runs/eval/my_run/episode_0000_strip.png"), Path("runs/eval/I__x/episode_0001_strip.png")]
    assert shown_strips(plain) == (plain, [])  # not a tables run's Tables III or IV: every game shown


def test_a_tables_run_keeps_in_its_results_the_recorded_games_its_report_shows(tmp_path):
    assert strip_tables({"I", "II", "III", "IV", "crossplay"}) == {"III", "IV"}
    assert strip_tables({"I"}) == {"I"} and strip_tables({"II", "IV"}) == {"IV"}
    run, results = tmp_path / "run", tmp_path / "results"
    for name in ("I__rls__vs__static__seed0", "III__rls__vs__rash__seed0"):
        (run / "eval" / name).mkdir(parents=True)
        for file in ("eval.json", "job.json", "episode_0000_strip.png", "episode_0000.gif", "eval.log"):
            (run / "eval" / name / file).write_text(file)
    publish_evaluation(run, results, "I__rls__vs__static__seed0", ("I", "rls"), keep_strip=False)
    publish_evaluation(run, results, "III__rls__vs__rash__seed0", ("III", "rls"), keep_strip=True)
    kept = {p.name: sorted(f.name for f in p.iterdir()) for p in (results / "eval").iterdir()}
    assert kept == {
        "I__rls__vs__static__seed0": ["eval.json", "job.json"],
        "III__rls__vs__rash__seed0": ["episode_0000.gif", "episode_0000_strip.png", "eval.json", "job.json"],
    }


def test_the_report_names_a_published_player_by_its_path_in_the_results_folder(tmp_path):
    from pebs.report import provenance_html

    (tmp_path / "players" / "sac_pebs_seed0").mkdir(parents=True)
    (tmp_path / "eval" / "III__sac_pebs__vs__rash__seed0").mkdir(parents=True)
    played = "/elsewhere/runs/tables/all_quick/players/sac_pebs_seed0"
    result = {
        "pursuer": "learned",
        "evader": "rash",
        "players": {"pursuer": {"label": f"sac_pebs@{played} (epoch 200)", "checkpoint": played}},
    }
    (tmp_path / "eval" / "III__sac_pebs__vs__rash__seed0" / "eval.json").write_text(json.dumps(result))
    page = provenance_html(tmp_path)
    assert "sac_pebs@players/sac_pebs_seed0 (epoch 200) vs rash" in page and "/elsewhere" not in page


def test_report_of_a_missing_folder_is_one_sentence(tmp_path, run_cli):
    out = run_cli("pebs-report", str(tmp_path / "nothing"), cwd=tmp_path, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().startswith(f"error: '{tmp_path / 'nothing'}' is not a directory")


@pytest.mark.slow  # an app that trains, in a subprocess
def test_the_runner_submits_its_jobs_through_submitit(tmp_path, run_cli):
    """The path a Slurm user takes (launcher=submitit_slurm), on submitit's local executor:
    every job pickled, submitted and logged apart, and the table filled."""
    directory = tmp_path / "III_smoke"
    out = run_cli(
        "pebs-tables",
        "table=III",
        "scale=smoke",
        "methods=[sac_mlp]",
        "launcher=submitit_local",
        f"hydra.run.dir={directory}",
        cwd=tmp_path,
        timeout=TABLE_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    rows = list(csv.DictReader((directory / "table_III.csv").open()))
    assert [r["pursuer"] for r in rows] == ["rls", "planner", "sac_mlp"] and all(r["SR mean"] for r in rows)
    for phase, jobs in (("train", 1), ("eval", 3)):
        logs = list((directory / phase / ".submitit").rglob("*_log.out"))
        assert len(logs) == jobs and list((directory / phase / ".submitit").rglob("*_submitted.pkl"))


def test_parallel_jobs_share_the_cores_between_their_thread_pools():
    from pebs.cli.tables import job_environment

    assert job_environment(2, {}, cores=2) == {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    assert job_environment(3, {"OMP_NUM_THREADS": "4"}, cores=16) == {"NUMBA_NUM_THREADS": "5", "OMP_NUM_THREADS": "4"}
    assert job_environment(1, {"PATH": "/bin"}, cores=2) == {"PATH": "/bin"}  # one job keeps every core
