"""``pebs-tables``: every row of one of the paper's tables from one command.

    pebs-tables table=III scale=quick seeds=3        # train every method x seed, evaluate, tabulate
    pebs-tables table=crossplay scale=quick           # every pursuer against every evader
    pebs-tables table=III scale=paper launcher=submitit_slurm "launcher_overrides=['hydra.launcher.partition=gpu']"

It plans the jobs (:mod:`pebs.tables`) into ``RUN/jobs.json``, then runs the trainings and
then the evaluations, each phase as one Hydra multirun of ``pebs-tables-job`` (one job per
method x seed, or per row x seed) through the chosen launcher: joblib here, submitit on a
Slurm cluster. Every job is idempotent: a finished training (its last epoch checkpointed) or
a complete ``eval.json`` is found and skipped, a killed training resumes from its last
checkpoint, a corrupt or partial ``eval.json`` is evaluated again; so a killed runner, run
again with the same arguments, picks up where it stopped. Finally it writes
``table_<T>.md``, ``.csv`` and ``.tex`` (and, for cross-play, ``crossplay.md`` and
``crossplay.png``) into RUN and prints the markdown.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

import pebs.config  # noqa: F401  (schemas)
import pebs.players  # noqa: F401  (player and algorithm schemas)
from pebs.checkpoints import copy_player, is_export, read_player
from pebs.cli.common import CONFIG_PATH, reuse_freed_image_buffers, run_dir, user_errors_are_one_line
from pebs.cli.exploit import HEADER as EXPLOIT_HEADER
from pebs.export import export_run
from pebs.io import atomic_write_json, atomic_write_text, repository_root
from pebs.results import (
    adopt,
    copy_atomically,
    played_sides,
    player_dir,
    publish_evaluation,
    publish_training,
    record_job,
    strip_tables,
    write_manifest,
)
from pebs.tables import (
    ALL,
    GAMES_COLUMNS,
    GAMES_TABLES,
    GIBSON_IMPORT,
    TABLES,
    Row,
    crossplay_heatmap,
    crossplay_markdown,
    crossplay_matrices,
    csv_text,
    games_markdown,
    games_records,
    latex,
    learned_players,
    load_plan,
    markdown,
    plan,
    rank_agreement_note,
    read_result,
    row_summary,
    save_plan,
    table_records,
    tables_a_subset_fills,
)
from pebs.training.schedule import finished

PHASES = ("train", "eval")
FAILED_FILE = "failed.json"  # in a job's directory: its error, until a later try of it runs


def eval_episodes(job: dict) -> int:
    return int(next(o.split("=", 1)[1] for o in job["overrides"] if o.startswith("eval.episodes=")))


def job_finished(run: Path, phase: str, job: dict) -> bool:
    """A training whose last epoch is checkpointed or whose player is exported (adopted from
    the results folder on a fresh clone); a complete eval.json."""
    directory = run / phase / job["name"]
    if phase == "train":
        return finished(directory) or is_export(player_dir(run, job["name"]))
    return job_complete(directory, job)


def job_complete(directory: Path, job: dict) -> bool:
    """Whether an evaluation-phase job's directory holds its whole result: a complete
    ``eval.json``, or for an exploit job an ``exploit.json`` with every opponent's numbers."""
    if job["kind"] == "exploit":
        return read_exploit(directory) is not None
    return read_result(Path(directory) / "eval.json", eval_episodes(job)) is not None


def unplayable(job: dict) -> bool:
    """An evaluation-phase job one of whose learned players is not exported yet."""
    return job["kind"] != "train" and any(not is_export(p) for p in learned_players(job).values())


def result_file(directory: Path, job: dict) -> Path:
    return Path(directory) / ("exploit.json" if job["kind"] == "exploit" else "eval.json")


def results_dir(planned: dict) -> Path | None:
    """The results folder a run publishes into (``results=``), resolved against where the
    runner was started (Hydra runs it from there)."""
    results = planned["meta"]["config"].get("results")
    return Path(results).resolve() if results else None


def export_finished(run: Path, planned: dict) -> None:
    """Export every finished training that has no player yet (trained by an older runner, or
    killed between its last epoch and its export), and publish it if the run publishes; a
    published player holding a side no job plays (published by an older runner) keeps only
    the sides played."""
    results = results_dir(planned)
    for job in planned["train"]:
        name, player = job["name"], player_dir(run, job["name"])
        if not is_export(player) and finished(run / "train" / name):
            export_run(run / "train" / name, player)
            print(f"train {name}: exported its players to {player}", flush=True)
        if results is None or not is_export(player):
            continue
        published, sides = results / "players" / name, played_sides(planned, name)
        if not is_export(published):
            publish_training(run, results, name, sides)
            print(f"train {name}: published in {results}", flush=True)
        elif sides and set(read_player(published)["players"]) - sides:
            copy_player(published, published, sides)
            print(
                f"train {name}: its published player keeps only the sides played ({', '.join(sorted(sides))})",
                flush=True,
            )


#: the thread pools of a job: numba's parallel env kernels (its OpenMP layer) and torch's
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS")


def job_environment(parallel_jobs: int, environ: dict | None = None, cores: int | None = None) -> dict:
    """The environment of ``parallel_jobs`` jobs that share this machine's cores: each gets
    ``cores // parallel_jobs`` threads (at least 1) in every pool the user did not size.

    OpenMP workers spin after each parallel region, and the env runs many short ones: two
    processes with a thread per core each starve one another (docs/notes/2026-12-18-benchmark-and-waypoints.md:
    a training beside an evaluation made 0.27–0.66 updates/s instead of 5.3, and 4.6–4.8 once the
    evaluation ran numba on one thread)."""
    environ = dict(os.environ if environ is None else environ)
    if parallel_jobs > 1:
        threads = str(max(1, (cores or os.cpu_count() or 1) // parallel_jobs))
        for variable in THREAD_VARIABLES:
            environ.setdefault(variable, threads)
    return environ


def launch(cfg: DictConfig, run: Path, phase: str, jobs: list[dict]) -> list[str]:
    """One Hydra multirun of ``pebs-tables-job`` over ``jobs`` through ``cfg.launcher``;
    returns the names of the jobs that failed (each recorded its error in ``FAILED_FILE``)."""
    command = [
        str(Path(sys.executable).parent / "pebs-tables-job"),
        "--multirun",
        f"run={run}",
        "job=" + ",".join(j["name"] for j in jobs),
        f"hydra.sweep.dir={run / phase}",
        "hydra.sweep.subdir=${job}",
        f"hydra/launcher={cfg.launcher}",
    ]
    if cfg.launcher == "joblib":
        command.append(f"hydra.launcher.n_jobs={cfg.parallel_jobs}")
    command += list(cfg.launcher_overrides)
    for job in jobs:  # an earlier try's failure; a job that does not start this time must not report it
        (run / phase / job["name"] / FAILED_FILE).unlink(missing_ok=True)
    print(f"{phase}: launching {len(jobs)} job(s) ({cfg.launcher}): {', '.join(j['name'] for j in jobs)}", flush=True)
    parallel = cfg.parallel_jobs if cfg.launcher == "joblib" else 1
    done = subprocess.run(command, env=job_environment(parallel))
    failed = [j["name"] for j in jobs if (run / phase / j["name"] / FAILED_FILE).exists()]
    if done.returncode != 0:  # the launcher itself stopped: the jobs after the one it stopped at did not run
        recorded = f" ({len(failed)} recorded a failure: {', '.join(failed)})" if failed else ""
        raise ValueError(
            f"a {phase} job of {run} failed (exit {done.returncode}){recorded}; its error is printed above and "
            f"in {run / phase}/<job>/; fix it and run the same pebs-tables command again "
            f"(finished jobs are kept)."
        )
    return failed


def write_tables(cfg: DictConfig, run: Path, planned: dict) -> str:
    """Gather each row's evaluations into the table files; returns the markdown (of every
    table, under a heading each, for ``table=all``)."""
    rows = [Row(**r) for r in planned["rows"]]
    if planned["meta"]["table"] != ALL:
        return write_table(run, planned["meta"]["table"], rows, planned)
    texts = []
    for table in TABLES:
        own = [row for row in rows if row.table == table]
        if own:
            texts.append(f"Table {table}:\n\n" + write_table(run, table, own, planned))
    exploits = [j for j in planned["eval"] if j["kind"] == "exploit"]
    if exploits:
        lines = [exploit_line(run, j) for j in exploits]
        text = f"{EXPLOIT_HEADER}\n" + "\n".join(lines) + "\n"
        atomic_write_text(run / "exploit.md", text)
        texts.append("Exploitability (pebs-exploit):\n\n" + text)
    return "\n".join(texts)


def read_exploit(directory: Path) -> dict | None:
    """A finished pebs-exploit run's ``exploit.json`` (``None`` if missing or partial)."""
    try:
        summary = json.loads((Path(directory) / "exploit.json").read_text())
        return summary if summary["results"] and summary["lowest"] else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def exploit_line(run: Path, job: dict) -> str:
    """The table line of an exploit job of ``run`` (the last line of its exploit.md), its
    learned pursuer named by its player's folder (``sac_pebs_seed0``, as in ``players/``)
    rather than by this machine's path to it; a line saying so if the job is not finished."""
    directory = run / "eval" / job["name"]
    summary = read_exploit(directory)
    if summary is None:
        return f"| {job['name']} | not run yet |"
    line = (directory / "exploit.md").read_text().splitlines()[-1]
    checkpoint = summary["pursuer_config"].get("checkpoint")
    if checkpoint:
        line = f"| {Path(checkpoint).name} | " + line.split(" | ", 1)[1]
    return line


def write_table(run: Path, table: str, rows: list[Row], planned: dict) -> str:
    """One table's files from its rows' evaluations; returns its markdown."""
    jobs = {j["name"]: j for j in planned["eval"]}
    results = [
        [(name, read_result(run / "eval" / name / "eval.json", eval_episodes(jobs[name]))) for name in row.jobs]
        for row in rows
    ]
    summaries = [row_summary(row, [r for _, r in row_results]) for row, row_results in zip(rows, results)]
    if table == "crossplay":
        pursuers, evaders, sr, ct = crossplay_matrices(rows, summaries)
        text = crossplay_markdown(pursuers, evaders, sr, ct)
        atomic_write_text(run / "crossplay.md", text)
        crossplay_heatmap(pursuers, evaders, sr, run / "crossplay.png")
        atomic_write_text(run / "crossplay.csv", csv_text(table_records(table, rows, summaries)))
        return text
    records = table_records(table, rows, summaries)
    text = markdown(table, records, rank_agreement_note(table, rows, records))
    atomic_write_text(run / f"table_{table}.md", text)
    atomic_write_text(run / f"table_{table}.csv", csv_text(records))
    atomic_write_text(run / f"table_{table}.tex", latex(table, records))
    if table in GAMES_TABLES:
        games, hard = games_records(rows, results)
        if games:
            atomic_write_text(run / f"games_{table}.md", games_markdown(table, games, hard))
            atomic_write_text(run / f"games_{table}.csv", csv_text(games, GAMES_COLUMNS))
    return text


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="tables")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
    run = run_dir()
    methods = list(cfg.methods) if cfg.methods else None
    unknown = sorted(set(cfg.phases) - set(PHASES))
    if unknown:
        raise ValueError(
            f"phases={list(cfg.phases)}: {', '.join(unknown)} is not a phase; use a subset of "
            f"{list(PHASES)} ([] writes the tables from what is finished)."
        )
    if cfg.results:
        check_results_folder(Path(cfg.results).resolve(), run, cfg)
    if cfg.table == ALL:
        filled, missing = tables_a_subset_fills(methods, cfg.sac_method)
        for table, need in missing.items():
            print(
                f"note: table={ALL} with methods={methods} cannot fill Table {table} (it needs {need}); left out",
                flush=True,
            )
        if "IV" in filled and not (Path(cfg.map_set) / "index.json").exists():
            import_gibson_maps(cfg.map_set)
    trains, evals, rows = plan(
        cfg.table,
        cfg.scale,
        cfg.seeds,
        run,
        methods=methods,
        sac_method=cfg.sac_method,
        eval_seed=cfg.eval_seed,
        episodes=cfg.episodes,
        map_set=cfg.map_set,
    )
    meta = {
        "table": cfg.table,
        "scale": cfg.scale,
        "seeds": cfg.seeds,
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    if cfg.results:  # the jobs run elsewhere (submitit): the folder as the runner sees it
        meta["config"]["results"] = str(Path(cfg.results).resolve())
    save_plan(run, trains, evals, rows, meta)
    planned = load_plan(run)
    print(
        f"pebs-tables: table {cfg.table} at scale {cfg.scale}: {len(trains)} trainings, {len(evals)} evaluations "
        f"in {run}",
        flush=True,
    )
    results = results_dir(planned)
    if results is not None:
        for name in adopt(run, results, planned, job_complete):
            print(f"{name}: taken from {results} (published earlier)", flush=True)
    failed: list[str] = []  # phase/job of each job that failed
    for phase in PHASES:
        if phase == "eval":
            export_finished(run, planned)
        if phase not in cfg.phases:
            continue
        jobs = planned[phase]
        pending = [j for j in jobs if not job_finished(run, phase, j)]
        for job in jobs:
            if job not in pending:
                print(f"{phase} {job['name']}: found finished, skipped", flush=True)
            elif unplayable(job):
                print(f"{phase} {job['name']}: its players are not trained yet, left for later", flush=True)
        pending = [j for j in pending if not unplayable(j)]
        if pending:
            failed += [f"{phase}/{name}" for name in launch(cfg, run, phase, pending)]
    text = write_tables(cfg, run, planned)
    if results is not None:
        publish_run(run, results, planned, "pebs-tables " + " ".join(sys.argv[1:]))
    print(f"\n{text}")
    written = {
        "crossplay": "crossplay.md, crossplay.png, crossplay.csv",
        ALL: "table_<T>.md, .csv, .tex and crossplay.*",
    }
    print(f"wrote {run}/" + written.get(cfg.table, f"table_{cfg.table}.md, .csv, .tex"))
    if failed:
        # the jobs are independent: the others ran, and the tables hold what finished
        raise ValueError(
            f"{len(failed)} job(s) of {run} failed ({', '.join(failed)}); the others ran and the tables hold what "
            f"finished. Each error is printed above and in {run}/<phase>/<job>/{FAILED_FILE}; fix it and run the "
            f"same pebs-tables command again (finished jobs are kept)."
        )


def check_results_folder(results: Path, run: Path, cfg: DictConfig) -> None:
    """A results folder apart from the run dir, holding (if anything) a run of the same
    scale and evaluation seed: what it holds is taken as finished work of this run."""
    if results == run or run in results.parents or results in run.parents:
        raise ValueError(
            f"results={cfg.results} and the run dir {run} overlap; publish into a folder of its own "
            f"(e.g. results=results/{cfg.scale})."
        )
    try:
        earlier = json.loads((results / "jobs.json").read_text())["meta"]["config"]
    except (OSError, ValueError, KeyError):
        return
    for key in ("scale", "eval_seed", "episodes"):
        if earlier.get(key) != cfg[key]:
            raise ValueError(
                f"results={cfg.results} holds a run with {key}={earlier.get(key)}, not {cfg[key]}; its "
                f"players and evaluations are not this run's: give another results folder."
            )


def portable(text: str, run: Path, results: Path) -> str:
    """``text`` with the paths of this machine made relative: the run's exported players as the
    results folder's (``results/quick/players/...``), then every path inside the results folder's
    repository relative to its root, the rest relative to where the runner was started."""
    root = repository_root(results)
    text = text.replace(str(run / "players"), str(results / "players"))
    if root is not None:
        text = text.replace(f"{root}/", "")
    return text.replace(f"{Path.cwd()}/", "")


def publish_run(run: Path, results: Path, planned: dict, command: str) -> None:
    """Copy the finished evaluations, the tables and the plan into ``results``, then write
    its manifest and report."""
    rows = {
        name: (r.get("table") or planned["meta"]["table"], r["pursuer"]) for r in planned["rows"] for name in r["jobs"]
    }
    recorded = strip_tables({table for table, _ in rows.values()})
    for job in planned["eval"]:
        source, published = (result_file(d / "eval" / job["name"], job) for d in (run, results))
        if job_complete(source.parent, job) and (
            not published.exists() or published.read_bytes() != source.read_bytes()
        ):
            row = rows.get(job["name"], ("", ""))
            publish_evaluation(run, results, job["name"], row, keep_strip=row[0] in recorded)
    for pattern in ("table_*.md", "table_*.csv", "table_*.tex", "games_*", "crossplay.*", "exploit.md"):
        for file in run.glob(pattern):
            copy_atomically(file, results / file.name)
    atomic_write_text(results / "jobs.json", portable((run / "jobs.json").read_text(), run, results))
    write_manifest(run, results, planned, portable(command, run, results), lambda text: portable(text, run, results))
    from pebs.report import build_report

    build_report(results)
    print(f"published in {results}: players, curves, evaluations, tables, manifest.json, report.html", flush=True)


def import_gibson_maps(map_set: str) -> None:
    """Table IV's maps, imported once from the installed Gibson data package (about a minute)."""
    command = [str(Path(sys.executable).parent / "pebs-maps"), "source=gibson", f"out={map_set}", "progress=false"]
    print(f"importing Table IV's maps: {GIBSON_IMPORT.format(map_set=map_set)}", flush=True)
    done = subprocess.run(command)
    if done.returncode != 0:
        raise ValueError(
            f"importing the Gibson maps into {map_set} failed (exit {done.returncode}, printed above); "
            f"run `{GIBSON_IMPORT.format(map_set=map_set)}` by hand to see why."
        )


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="tables_job")
@user_errors_are_one_line
def job_main(cfg: DictConfig) -> None:
    """One job of a pebs-tables run: a training (resumed if begun) or an evaluation."""
    from hydra import compose

    reuse_freed_image_buffers()
    run = Path(cfg.run)
    planned = load_plan(run)
    jobs = {j["name"]: (phase, j) for phase in PHASES for j in planned[phase]}
    if cfg.job not in jobs:
        raise ValueError(f"job {cfg.job!r} is not in {run / 'jobs.json'}; its jobs: {', '.join(jobs)}.")
    phase, job = jobs[cfg.job]
    directory = run_dir()
    (directory / FAILED_FILE).unlink(missing_ok=True)  # an earlier try's failure; this one tries again
    started, start = time.time(), time.perf_counter()
    if job_finished(run, phase, job):
        print(f"[pebs-tables] {phase} {job['name']}: found finished, skipped", flush=True)
        return
    results = results_dir(planned)
    try:
        if phase == "train":
            from pebs.training import run_training

            train_cfg = compose(
                config_name="train",
                overrides=[*job["overrides"], "resume=true", "start_fresh_if_missing=true", "train.progress=false"],
            )
            run_training(train_cfg, directory)
            record_job(directory, started, time.perf_counter() - start)
            export_run(directory, player_dir(run, job["name"]))
            if results is not None:
                publish_training(run, results, job["name"], played_sides(planned, job["name"]))
            summary = f"; players exported to {player_dir(run, job['name'])}"
        elif job["kind"] == "exploit":
            from pebs.cli.exploit import run_exploit

            result = run_exploit(compose(config_name="exploit", overrides=job["overrides"]), directory)
            record_job(directory, started, time.perf_counter() - start)
            summary = f": lowest SR {result['lowest']['success_rate']:.3f} ({result['lowest']['evader']})"
        else:
            from pebs.cli.eval import evaluate

            result = evaluate(compose(config_name="eval", overrides=job["overrides"]))
            record_job(directory, started, time.perf_counter() - start)
            summary = (
                f": SR {result['success_rate']:.3f}, CT {result['capture_time']:.3f} ({result['episodes']} episodes)"
            )
    except Exception as error:
        # said at once and recorded, not raised: a launcher (joblib) would cancel the jobs after
        # this one, and a benchmark's later trainings do not depend on it; launch() reports it
        print(
            f"[pebs-tables] {phase} {job['name']} FAILED: {type(error).__name__}: {error}", file=sys.stderr, flush=True
        )
        atomic_write_json(
            directory / FAILED_FILE, {"error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc()}
        )
        if os.environ.get("PEBS_DEBUG"):  # the traceback, as every app gives it in debug mode
            raise
        return
    minutes = (time.perf_counter() - start) / 60
    print(f"[pebs-tables] {phase} {job['name']}: done in {minutes:.1f} min{summary}", flush=True)


if __name__ == "__main__":
    main()
