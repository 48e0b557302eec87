"""The command-line apps as a user types them (subprocesses, temporary run dirs)."""

import json

import pytest

pytestmark = pytest.mark.slow  # every test runs an app in a subprocess


def test_demo_plays_the_committed_player_and_writes_its_page(tmp_path, run_cli):
    out = run_cli(
        "pebs-demo",
        f"hydra.run.dir={tmp_path}",
        "demo.games=2",
        "demo.pursuers=[learned,rls]",
        "demo.steps=5",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    for name, gif in (("PEBS", "pebs.gif"), ("RLS", "rls.gif")):  # a line per pursuer: SR, CT, its file
        line = next(line for line in lines if line.startswith(name))
        assert "unseen polygons: SR" in line and "Gibson maps: SR" in line and str(tmp_path / gif) in line
    rows = json.loads((tmp_path / "demo.json").read_text())["rows"]
    assert [(r["pursuer"], r["setting"], r["episodes"]) for r in rows] == [
        ("learned", "unseen polygons", 2),
        ("learned", "Gibson maps", 2),
        ("rls", "unseen polygons", 2),
        ("rls", "Gibson maps", 2),
    ]
    import imageio.v2 as imageio

    pebs_frames, rls_frames = (imageio.mimread(tmp_path / name) for name in ("pebs.gif", "rls.gif"))
    # PEBS's frames have a third panel, its rendered belief; each GIF holds a polygon and a map game
    assert pebs_frames[0].shape[1] > 1.4 * rls_frames[0].shape[1] and len(rls_frames) > 2
    page = (tmp_path / "demo.html").read_text()
    assert page.count('<img src="data:image/gif;base64,') == 2 and page.count('src="data:image/png;base64,') == 1
    assert "PEBS" in page and "Gibson maps" in page and (tmp_path / "fig3_images.png").stat().st_size > 10_000


def test_demo_without_its_committed_player_names_the_command_that_makes_it(tmp_path, run_cli):
    out = run_cli(
        "pebs-demo", f"hydra.run.dir={tmp_path}", "demo.player=results/none/players/sac_pebs_seed0", cwd=tmp_path
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert (
        "results/none/players/sac_pebs_seed0" in out.stderr
        and "pebs-export runs/train/sac_pebs_seed0 --out results/quick/players/sac_pebs_seed0" in out.stderr
    )


def test_bench_prints_json_last(tmp_path, run_cli):
    out = run_cli(
        "pebs-bench",
        f"hydra.run.dir={tmp_path}",
        "env.batch_size=4",
        "env.pool_size=2",
        "env.resolution=64",
        "bench.steps=3",
        "bench.warmup=1",
        "bench.repeats=3",
        "bench.naive_env_steps=8",
        "bench.turns=2",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["turns"] == 2
    assert result["env_steps_per_s"] > 0 and result["naive_env_steps_per_s"] > 0
    # the env and the naive loop take turns: one ratio per repeat, the median reported
    rates, naive_rates = result["env_steps_per_s_repeats"], result["naive_env_steps_per_s_repeats"]
    assert len(rates) == len(naive_rates) == 3
    ratios = [r / n for r, n in zip(rates, naive_rates)]
    assert result["speedup_vs_naive_repeats"] == ratios
    assert result["speedup_vs_naive"] == sorted(ratios)[1]


def test_bench_player_times_a_scripted_pursuer_beside_rls(tmp_path, run_cli):
    out = run_cli(
        "pebs-bench",
        f"hydra.run.dir={tmp_path}",
        "bench.target=player",
        "player=planner",
        "+player_params.lookahead=0",
        "bench.player_batch=4",
        "env.pool_size=2",
        "env.n_vertices=16",
        "env.n_reflex=4",
        "env.resolution=64",
        "bench.steps=4",
        "bench.warmup=1",
        "bench.repeats=2",
        "bench.turns=2",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["player"] == "planner" and result["baseline"] == "rls" and result["batch_size"] == 4
    assert result["config"]["player_params"] == {"lookahead": 0}
    ratios = [a / b for a, b in zip(result["decisions_per_s_repeats"], result["baseline_decisions_per_s_repeats"])]
    assert len(ratios) == 2 and result["ratio_to_baseline"] == pytest.approx(sum(ratios) / 2)
    bad = run_cli("pebs-bench", f"hydra.run.dir={tmp_path}", "bench.target=player", "player=lion", cwd=tmp_path)
    assert bad.returncode != 0 and "player='lion' is not one of greedy, planner, random, rls" in bad.stderr


def test_bench_turns_below_one_is_a_one_line_error(tmp_path, run_cli):
    out = run_cli(
        "pebs-bench",
        f"hydra.run.dir={tmp_path}",
        "env.batch_size=4",
        "env.pool_size=2",
        "env.resolution=64",
        "bench.turns=0",
        cwd=tmp_path,
    )
    assert out.returncode != 0
    assert "bench.turns=0" in out.stderr and "Traceback" not in out.stderr


def test_misspelt_key_fails_at_start_up_naming_it(tmp_path, run_cli):
    out = run_cli("pebs-bench", f"hydra.run.dir={tmp_path}", "env.batch_sise=4", cwd=tmp_path)
    assert out.returncode != 0
    assert "batch_sise" in out.stderr
    assert "Traceback" not in out.stderr


def test_bad_polygon_file_is_one_sentence_no_traceback(tmp_path, run_cli):
    bad = tmp_path / "bowtie.json"
    bad.write_text("[[0, 0], [1, 1], [1, 0], [0, 1]]")
    out = run_cli("pebs-demo", f"hydra.run.dir={tmp_path}", f"env.polygon_file={bad}", cwd=tmp_path)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert "bowtie.json" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
