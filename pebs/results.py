"""A tables run as the repository keeps it: exported players, evaluations, learning curves,
tables and a manifest, in a results folder (``pebs-tables ... results=results/quick``).

The run dir (``runs/tables/<T>_<scale>``) is the working area: checkpoints, replay-free
resumable trainings, every evaluation's files. The results folder is what lasts, small
enough to commit (no checkpoints, buffers or optimiser states):

- ``players/<method>_seed<k>/``: each training exported (:mod:`pebs.export`) as it finishes,
  with only the sides some job of the run plays (:func:`played_sides`: Table III plays only
  a two-step run's pursuer, so its evader is not kept);
- ``train/<method>_seed<k>/``: its ``progress.json``, ``job.json`` (wall time, commit) and the
  CSV learning curves of :data:`PUBLISHED_CURVES` (``logs/.../scalars/<key>.csv``, the two-step
  stages' too, each value to :data:`CURVE_DIGITS` significant digits), for the report;
- ``eval/<job>/``: each evaluation's ``eval.json``, ``job.json`` and, for the tables whose
  recorded games the report shows (:func:`strip_tables`), its recorded game's strip (and GIF
  for Table III's RLS, planner and PEBS rows);
- ``jobs.json``, the tables (``table_<T>.md/.csv/.tex``, ``crossplay.*``), ``manifest.json``
  (for every number: the command, the commit that trained and the commit that evaluated it,
  the wall time of each job) and ``report.html``.

A published player counts as a finished training and a published evaluation as a finished
one: on a fresh clone the runner copies them back into its run dir (:func:`adopt`) instead
of training or evaluating again.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from pebs.checkpoints import copy_player, is_export, read_player
from pebs.io import atomic_write, atomic_write_json, code_commit, replace_dir
from pebs.report import CURVE_KEYS
from pebs.tables import GAMES_TABLES, learned_players

__all__ = [
    "JOB_FILE",
    "record_job",
    "read_job",
    "player_dir",
    "played_sides",
    "publish_training",
    "publish_evaluation",
    "strip_tables",
    "adopt",
    "write_manifest",
    "copy_atomically",
    "round_curve",
    "PUBLISHED_CURVES",
]

JOB_FILE = "job.json"  # wall time and commit of each segment a job ran in (a resumed training has several)
# the rows whose recorded game keeps its GIF in the results (a GIF is ~0.6 MB)
GIF_ROWS = {("III", "rls"), ("III", "planner"), ("III", "sac_pebs"), ("III", "sac_pebs_two_step")}
# the learning curves a training publishes (of the 27 a SAC learner's run logs): those the report
# draws, the rest of the trainer's evaluation, the belief's IoU and the cloning loss; the others
# (entropies, alphas, throughput, ...: 612 files, 1.5 MB over the benchmark's 30 trainings) stay in the run dir
PUBLISHED_CURVES = (*CURVE_KEYS, "eval/capture_time", "pursuer/belief_iou", "pursuer/loss_imitation")
# significant digits of a published learning curve's values: the CSVLogger writes 16-17, which
# doubles the curves' size in the repository and shows nothing a plot or a table can use
CURVE_DIGITS = 6


def player_dir(run: Path, name: str) -> Path:
    """Where a tables run keeps the exported player of its training ``name``."""
    return Path(run) / "players" / name


def record_job(directory: Path, started: float, wall_s: float, **fields) -> None:
    """Append one segment (start time, wall seconds, commit, ``fields``) to ``directory/job.json``."""
    record = read_job(directory)
    record["segments"].append(
        {
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
            "wall_s": round(wall_s, 1),
            "commit": code_commit(),
            **fields,
        }
    )
    record["wall_s"] = round(sum(s["wall_s"] for s in record["segments"]), 1)
    atomic_write_json(Path(directory) / JOB_FILE, record)


def _read_json(path: Path) -> dict:
    """A JSON object from ``path``; ``{}`` when it is missing, unreadable or not an object."""
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def read_job(directory: Path) -> dict:
    """``directory/job.json`` (no segments when there is none, or it is unreadable)."""
    record = _read_json(Path(directory) / JOB_FILE)
    return record if isinstance(record.get("segments"), list) else {"segments": [], "wall_s": 0.0}


def _staging(target: Path) -> Path:
    """An empty directory beside ``target`` to build its new content in."""
    staging = target.parent / f".{target.name}.build"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def copy_atomically(source: Path, target: Path) -> None:
    """Copy a file or a directory so that ``target`` appears complete or not at all."""
    source, target = Path(source), Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.is_file():
        atomic_write(target, lambda tmp: shutil.copy2(source, tmp))
        return
    staging = _staging(target)
    shutil.copytree(source, staging, dirs_exist_ok=True)
    replace_dir(staging, target)


def round_curve(text: str) -> str:
    """A TorchRL CSVLogger scalar file's text (``step,value`` lines) with each value kept to
    :data:`CURVE_DIGITS` significant digits; steps and any other line unchanged; rounding a
    rounded curve changes nothing."""
    lines = []
    for line in text.splitlines():
        step, _, value = line.partition(",")
        try:  # a line without a comma, or with a second one, has no float after its first comma
            lines.append(f"{step},{float(value):.{CURVE_DIGITS}g}")
        except ValueError:
            lines.append(line)
    return "".join(f"{line}\n" for line in lines)


def _training_wall(train_dir: Path) -> dict:
    """A training's job record; for one run by a runner that kept none, its span from its
    config to its last progress (pauses included), marked as such."""
    record = read_job(train_dir)
    if record["segments"]:
        return record
    progress, config = train_dir / "progress.json", train_dir / ".hydra" / "config.yaml"
    if progress.exists() and config.exists():
        span = progress.stat().st_mtime - config.stat().st_mtime
        return {"segments": [], "wall_s": round(span, 1), "wall_s_from": "file times (pauses included)"}
    return record


def played_sides(planned: dict, name: str) -> set[str]:
    """The sides (``pursuer``, ``evader``) of training ``name``'s player that some
    evaluation-phase job of the plan ``planned`` (``jobs.json``) plays."""
    return {
        side for job in planned["eval"] for side, player in learned_players(job).items() if Path(player).name == name
    }


def publish_training(run: Path, results: Path, name: str, sides: set[str] | None = None) -> None:
    """Copy training ``name``'s exported player, curves and job record into ``results``;
    ``sides``: keep only those sides' networks (:func:`played_sides`; ``None`` or empty: all)."""
    run, results = Path(run), Path(results)
    player = player_dir(run, name)
    if not is_export(player):
        raise ValueError(
            f"training {name} of {run} has no exported player at {player}; run the same pebs-tables "
            f"command again to export it."
        )
    if sides and set(sides) != set(read_player(player)["players"]):
        copy_player(player, results / "players" / name, sides)
    else:
        copy_atomically(player, results / "players" / name)
    train_dir = run / "train" / name
    target = results / "train" / name
    if train_dir.is_dir():
        staging = _staging(target)
        for key in PUBLISHED_CURVES:
            for csv_file in train_dir.rglob(f"scalars/{key}.csv"):
                relative = csv_file.relative_to(train_dir)
                (staging / relative.parent).mkdir(parents=True, exist_ok=True)
                (staging / relative).write_text(round_curve(csv_file.read_text()))
        if (train_dir / "progress.json").exists():  # no learning_curves.png: the report draws the CSVs
            shutil.copy2(train_dir / "progress.json", staging / "progress.json")
        atomic_write_json(staging / JOB_FILE, _training_wall(train_dir))
        replace_dir(staging, target)


def strip_tables(tables: set[str]) -> set[str]:
    """Of a run's ``tables``, those whose recorded games its results keep: the ones its report
    shows (:func:`pebs.report.shown_strips`), :data:`pebs.tables.GAMES_TABLES` where the run has
    any, else all. The others' strips (Tables I and II: 16 of them, 1.4 MB) stay in the run dir;
    the committed players replay them (``pebs-eval ... eval.record=1``)."""
    return set(GAMES_TABLES) & tables or tables


def publish_evaluation(run: Path, results: Path, name: str, row: tuple[str, str], keep_strip: bool = True) -> None:
    """Copy evaluation ``name``'s eval.json, job record and recorded game into ``results``
    (``row``: its table and pursuer, which say whether its GIF is kept; ``keep_strip``: whether
    its strip is, see :func:`strip_tables`)."""
    source, target = Path(run) / "eval" / name, Path(results) / "eval" / name
    staging = _staging(target)
    for file in source.iterdir():
        keep = (
            file.name in ("eval.json", JOB_FILE, "row.md", "exploit.json", "exploit.md", "exploit_plan.json")
            or (file.name.startswith("eval_") and file.suffix == ".json")
            or (file.name.endswith("_strip.png") and keep_strip)
            or (file.suffix == ".gif" and tuple(row) in GIF_ROWS)
        )
        if keep and file.is_file():
            shutil.copy2(file, staging / file.name)
    replace_dir(staging, target)


def adopt(run: Path, results: Path, planned: dict, complete) -> list[str]:
    """Copy published players and evaluations that ``run`` lacks back into it (a fresh clone
    then skips that work); ``complete(directory, job)`` says whether an evaluation-phase
    job's directory holds its whole result. Returns the names adopted."""
    run, results = Path(run), Path(results)
    adopted = []
    for job in planned["train"]:
        published = results / "players" / job["name"]
        if is_export(published) and not is_export(player_dir(run, job["name"])):
            read_player(published)  # a broken one is refused here, in one sentence
            copy_atomically(published, player_dir(run, job["name"]))
            adopted.append(job["name"])
    for job in planned["eval"]:
        published = results / "eval" / job["name"]
        if complete(published, job) and not complete(run / "eval" / job["name"], job):
            copy_atomically(published, run / "eval" / job["name"])
            adopted.append(job["name"])
    return adopted


def _trained_commit(results: Path, checkpoint: str) -> str | None:
    """The training commit of a learned player an evaluation played (by its player's name)."""
    player = results / "players" / Path(checkpoint).name
    return read_player(player).get("commit") if is_export(player) else None


def write_manifest(run: Path, results: Path, planned: dict, command: str, portable=lambda text: text) -> Path:
    """``results/manifest.json``: for every training and evaluation its command, commits and
    wall time, and for every table row the evaluations its numbers pool; ``portable`` makes a
    command's paths of this machine relative."""
    run, results = Path(run), Path(results)

    def pending(status: str, job: dict) -> dict:
        return {"status": status, "overrides": [portable(o) for o in job["overrides"]]}

    trainings = {}
    for job in planned["train"]:
        player = results / "players" / job["name"]
        if not is_export(player):
            trainings[job["name"]] = pending("not trained yet", job)
            continue
        meta = read_player(player)
        record = _read_json(results / "train" / job["name"] / JOB_FILE)
        trainings[job["name"]] = {
            "command": portable("pebs-train " + " ".join(job["overrides"])),
            "train_commit": meta.get("commit"),
            "exported_commit": meta.get("exported_commit"),
            "train_seed": meta.get("train_seed"),
            "epochs": meta.get("epoch"),
            "env_steps": meta.get("env_steps"),
            "wall_s": record.get("wall_s"),
            **({"wall_s_from": record["wall_s_from"]} if "wall_s_from" in record else {}),
        }
    evaluations = {}
    for job in planned["eval"]:
        exploit_file = results / "eval" / job["name"] / "exploit.json"
        if job["kind"] == "exploit":
            if not exploit_file.exists():
                evaluations[job["name"]] = pending("not run yet", job)
                continue
            summary = json.loads(exploit_file.read_text())
            evaluations[job["name"]] = {
                "command": portable("pebs-exploit " + " ".join(job["overrides"])),
                "eval_commit": summary.get("commit"),
                "lowest": summary.get("lowest"),
                "success_rate": {k: v["success_rate"] for k, v in summary["results"].items()},
                "episodes": summary.get("episodes"),
                "seed": summary.get("eval_seed"),
                "wall_s": read_job(results / "eval" / job["name"]).get("wall_s") or None,
            }
            continue
        result_file = results / "eval" / job["name"] / "eval.json"
        if not result_file.exists():
            evaluations[job["name"]] = pending("not evaluated yet", job)
            continue
        result = json.loads(result_file.read_text())
        players = result.get("players", {})
        evaluations[job["name"]] = {
            "command": portable("pebs-eval " + " ".join(job["overrides"])),
            "eval_commit": result.get("commit"),
            "train_commits": {
                a: _trained_commit(results, players[a].get("checkpoint"))
                for a in ("pursuer", "evader")
                if players.get(a, {}).get("checkpoint")
            },
            "success_rate": result.get("success_rate"),
            "capture_time": result.get("capture_time"),
            "episodes": result.get("episodes"),
            "seed": result.get("seed"),
            "wall_s": read_job(results / "eval" / job["name"]).get("wall_s") or None,
        }
    rows = [
        {
            "table": r.get("table") or planned["meta"]["table"],
            "pursuer": r["pursuer"],
            "evader": r["evader"],
            "visibility": "full" if r["full_visibility"] else "partial",
            "evaluations": r["jobs"],
        }
        for r in planned["rows"]
    ]
    walls = [t["wall_s"] for t in trainings.values() if t.get("wall_s")] + [
        e["wall_s"] for e in evaluations.values() if e.get("wall_s")
    ]
    manifest = {
        "command": command,
        "scale": planned["meta"].get("scale"),
        "seeds": planned["meta"].get("seeds"),
        "written_at_commit": code_commit(),
        "wall_s_all_jobs": round(sum(walls), 1),
        "trainings": trainings,
        "evaluations": evaluations,
        "rows": rows,
    }
    return atomic_write_json(results / "manifest.json", manifest)
