"""``pebs-eval``: a pursuer against an evader on unseen polygons (SPEC §6).

    pebs-eval pursuer=rls evader=rash eval.episodes=200 eval.seed=0 eval.out=rls_rash.json
    pebs-eval pursuer=rls evader=greedy env.full_visibility=true
    pebs-eval experiment=table1_rls                  # the RLS column of Table I (multirun)
    pebs-eval -m evader=static,greedy,rash           # any sweep, joblib launcher

Prints a table row and writes JSON with the metrics, per-episode records and the
resolved config; ``eval.record=K`` also writes K GIFs and Fig. 5-style strips.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict

import pebs.config  # noqa: F401  (registers the schemas)
import pebs.players  # noqa: F401  (registers the players' and algorithms' schemas)
from pebs.cli.common import CONFIG_PATH, reuse_freed_image_buffers, run_dir, user_errors_are_one_line
from pebs.envs.pursuit_evasion import make_env
from pebs.evaluation import play_episodes, pooled_summary, recorded_belief, summarize
from pebs.io import atomic_write_json, atomic_write_text, code_commit
from pebs.paper import PAPER_TABLES, paper_cell, paper_row
from pebs.players import add_player_transforms, build_player, is_learned, needs_full_visibility


def metric_cells(summary: dict) -> str:
    """The CT and SR cells of a table row: mean (std) [95 % CI] each."""
    ct, sr = summary["capture_time_ci95"], summary["success_rate_ci95"]
    return (
        f"| {summary['capture_time']:.3f} ({summary['capture_time_std']:.2f}) [{ct[0]:.3f}, {ct[1]:.3f}] "
        f"| {summary['success_rate']:.3f} ({summary['success_rate_std']:.2f}) [{sr[0]:.3f}, {sr[1]:.3f}] "
    )


def table_row(pursuer: str, evader: str, full_visibility: bool, summary: dict) -> str:
    return (
        f"| {pursuer} | {evader} | {'full' if full_visibility else 'partial'} "
        f"{metric_cells(summary)}| {summary['episodes']} |"
    )


TABLE_HEADER = (
    "| pursuer | evader | visibility | CT mean (std) [95% CI] | SR mean (std) [95% CI] | episodes |\n"
    "|---|---|---|---|---|---|"
)


@contextlib.contextmanager
def wandb_run(cfg: DictConfig, directory: Path, name: str):
    """One W&B run per job, finished on exit so the next job of a sweep starts clean."""
    if not cfg.eval.wandb:
        yield None
        return
    import wandb

    run = wandb.init(
        project=cfg.eval.wandb_project,
        mode=cfg.eval.wandb_mode,
        dir=str(directory),
        name=name,
        config=OmegaConf.to_container(cfg, resolve=True),
        reinit="create_new",
    )
    try:
        yield run
    finally:
        run.finish()


def resolution_from_checkpoints(cfg: DictConfig) -> None:
    """Take ``env.resolution`` from the learned players' checkpoints when the user did not
    set it (saying so); a value the user set that a checkpoint contradicts is an error."""
    from hydra.core.hydra_config import HydraConfig

    from pebs.checkpoints import checkpoint_metadata, resolve_checkpoint

    task_overrides = HydraConfig.get().overrides.task if HydraConfig.initialized() else []
    user_set = any(o.split("=", 1)[0].lstrip("+~") == "env.resolution" for o in task_overrides)
    for agent in ("pursuer", "evader"):
        if not is_learned(cfg[agent]) or not cfg[agent].get("checkpoint"):
            continue
        path = resolve_checkpoint(cfg[agent].checkpoint)
        trained = int(checkpoint_metadata(path)["env"]["resolution"])
        if trained == cfg.env.resolution:
            continue
        if user_set:
            raise ValueError(
                f"env.resolution={cfg.env.resolution} but the {agent} checkpoint '{path}' was "
                f"trained at resolution {trained}; drop env.resolution or set it to {trained}."
            )
        print(f"note: env.resolution={trained}, from the {agent} checkpoint '{path}'")
        with open_dict(cfg):
            cfg.env.resolution = trained


@dataclass
class Match:
    """What :func:`play_match` played: the players, the SPEC §6 summary (with each player's
    acting metrics, ``pursuer_belief_iou`` for PEBS), ``players`` as written to ``eval.json``,
    the per-episode records and the recorded games (the first ``eval.record``)."""

    pursuer: Any
    evader: Any
    summary: dict
    players: dict
    episodes: list
    recordings: list


def play_match(cfg: DictConfig) -> Match:
    """Play ``cfg.eval.episodes`` games of ``cfg.pursuer`` against ``cfg.evader`` in ``cfg.env``
    (an ``eval`` config): the games of one ``pebs-eval`` job, without writing anything."""
    if cfg.eval.episodes <= 0:
        raise ValueError(f"eval.episodes={cfg.eval.episodes} must be a positive number of episodes")
    if cfg.eval.paper_table is not None and cfg.eval.paper_table not in PAPER_TABLES:
        raise ValueError(
            f"eval.paper_table={cfg.eval.paper_table!r} is not a table of the paper; "
            f"use one of {', '.join(PAPER_TABLES)} or null."
        )
    if not cfg.env.full_visibility and (needs_full_visibility(cfg.pursuer) or needs_full_visibility(cfg.evader)):
        print(f"note: {cfg.pursuer.name} vs {cfg.evader.name} needs full visibility; setting env.full_visibility=true")
        with open_dict(cfg):
            cfg.env.full_visibility = True
    resolution_from_checkpoints(cfg)
    # no idle sub-envs when fewer episodes than sub-envs are asked for
    env = make_env(cfg.env, batch_size=min(cfg.env.batch_size, cfg.eval.episodes))
    pursuer = build_player(cfg.pursuer, "pursuer", env, cfg.eval.seed)
    evader = build_player(cfg.evader, "evader", env, cfg.eval.seed + 1)
    add_player_transforms(env, pursuer, evader)
    episodes, recordings = play_episodes(
        env, pursuer, evader, cfg.eval.episodes, cfg.eval.seed, record=cfg.eval.record, progress=cfg.eval.progress
    )
    summary = summarize(episodes)
    players = {}
    for agent, player, player_cfg in (("pursuer", pursuer, cfg.pursuer), ("evader", evader, cfg.evader)):
        for key, value in player.metrics.items():
            summary[f"{agent}_{key}"] = value
        players[agent] = {"name": player_cfg.name, "label": player.label}
        if is_learned(player_cfg):
            players[agent].update(
                algo=player.learner.name,
                checkpoint=player.checkpoint,
                step=player.step,
                train_seed=player.train_seed,
                training=player.training_setup,
                action_repeat=player.action_repeat,
                trained_action_repeat=player.trained_action_repeat,
                steering=player.steering,
            )
    return Match(pursuer, evader, summary, players, episodes, recordings)


def evaluate(cfg: DictConfig) -> dict:
    """Run one evaluation job; returns the result dict written to JSON."""
    match = play_match(cfg)
    summary, players, episodes, recordings = match.summary, match.players, match.episodes, match.recordings
    directory = run_dir()
    result: dict[str, Any] = {
        "pursuer": cfg.pursuer.name,
        "evader": cfg.evader.name,
        "players": players,
        "full_visibility": bool(cfg.env.full_visibility),
        **summary,
        "seed": cfg.eval.seed,
        "env_seed": cfg.env.seed,
        "commit": code_commit(),
        "episodes_detail": [vars(e) for e in episodes],
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    out = Path(cfg.eval.out) if cfg.eval.out else directory / "eval.json"
    atomic_write_json(out, result)
    if recordings:
        from pebs.plots import episode_gif, episode_strip

        for recording in recordings:
            stem = directory / f"episode_{recording.episode:04d}"
            # PEBS: its rendered belief beside the true region
            episode_gif(recording, stem.with_suffix(".gif"), belief=recorded_belief(match.pursuer, recording))
            episode_strip(recording, f"{stem}_strip.png", n_snapshots=cfg.eval.record_snapshots)
    with wandb_run(cfg, directory, f"{cfg.pursuer.name}_vs_{cfg.evader.name}") as run:
        if run is not None:
            run.log({k: v for k, v in summary.items() if isinstance(v, (int, float))})
    row = table_row(players["pursuer"]["label"], players["evader"]["label"], cfg.env.full_visibility, summary)
    atomic_write_text(directory / "row.md", row + "\n")
    print(TABLE_HEADER)
    print(row)
    print(f"wrote {out}")
    return result


POOLED_HEADER = (
    "| pursuer | evader | visibility | variant | CT pooled mean (std) [95% CI] "
    "| SR pooled mean (std) [95% CI] | CT / SR over seeds (mean ± std) | episodes | seeds "
    "| paper CT | paper SR |\n|---|---|---|---|---|---|---|---|---|---|---|"
)


def pooled_row(result: dict, pooled: dict, variant: str, table: str | None) -> str:
    """A markdown row of a match-up pooled over eval seeds, with the paper's numbers of ``table``."""
    (ct_mean, ct_std), (sr_mean, sr_std) = pooled["capture_time_over_seeds"], pooled["success_rate_over_seeds"]
    names = {
        agent: (result.get("players", {}).get(agent, {}).get("algo") or result[agent])
        for agent in ("pursuer", "evader")
    }  # a learned player is its algorithm in the paper's tables
    paper = paper_row(table, names["pursuer"], result["evader"], result["full_visibility"]) if table else None
    paper_ct = paper_cell(paper.capture_time, paper.capture_time_std) if paper else "—"
    paper_sr = paper_cell(paper.success_rate, paper.success_rate_std) if paper else "—"
    labels = {agent: result.get("players", {}).get(agent, {}).get("label", result[agent]) for agent in names}
    train_seeds = _distinct_train_seeds(pooled)
    if len(train_seeds) > 1:  # several runs: name the setup, not the first run
        for agent in names:
            if result.get("players", {}).get(agent, {}).get("train_seed") is not None:
                labels[agent] = f"{names[agent]} ({len(train_seeds)} training seeds)"
    return (
        f"| {labels['pursuer']} | {labels['evader']} | {'full' if result['full_visibility'] else 'partial'} "
        f"| {variant or '—'} {metric_cells(pooled)}"
        f"| {ct_mean:.3f} ± {ct_std:.3f} / {sr_mean:.3f} ± {sr_std:.3f} "
        f"| {pooled['episodes']} | {seeds_cell(pooled)} | {paper_ct} | {paper_sr} |"
    )


def _distinct_train_seeds(pooled: dict) -> list[str]:
    """The learned players' training seeds of a pooled row, each once, in job order."""
    return list(dict.fromkeys(map(str, pooled.get("train_seeds", []))))


def seeds_cell(pooled: dict) -> str:
    """The seeds a pooled row spans: its eval seeds, and its learned players' training seeds."""
    evals = ", ".join(str(x) for x in dict.fromkeys(pooled["seeds"]))
    train_seeds = _distinct_train_seeds(pooled)
    return f"eval {evals}; train {', '.join(train_seeds)}" if train_seeds else evals


def _job_overrides(job_dir: Path) -> tuple[str, ...]:
    """The job's overrides other than its eval seed (and outputs): what tells its match-up apart."""
    overrides_file = job_dir / ".hydra" / "overrides.yaml"
    overrides = OmegaConf.to_container(OmegaConf.load(overrides_file)) if overrides_file.exists() else []
    return tuple(o for o in overrides if not o.startswith(("eval.seed=", "eval.out=", "eval.progress=")))


def _setup_without(setup: str, ignored: list[str]) -> str:
    """A training setup (JSON of a run's config) without the dotted keys ``ignored``."""
    config = json.loads(setup)
    for dotted in ignored:
        *parents, last = dotted.split(".")
        node = config
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(last, None)
    return json.dumps(config, sort_keys=True)


def _match_up(job_dir: Path, result: dict, ignored: list[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(group key, shown overrides)`` of a job: its overrides without the eval seed, where a
    learned side's checkpoint counts as the training setup of its run (the run's config
    without ``train.seed`` and the keys ``ignored``, ``eval.pool_ignore``), so the runs of one
    setup with different training seeds pool."""
    overrides = _job_overrides(job_dir)
    key, shown = [], []
    for override in overrides:
        name = override.split("=", 1)[0].lstrip("+~")
        agent = name.split(".")[0]
        setup = result.get("players", {}).get(agent, {}).get("training") if name.endswith(".checkpoint") else None
        if setup is not None:
            key.append(f"{agent}.training={_setup_without(setup, ignored)}")
            shown.append(f"{agent}.checkpoint=<{result['players'][agent]['algo']} runs, by train seed>")
        else:
            key.append(override)
            shown.append(override)
    return tuple(key), tuple(shown)


class MultirunSummary(Callback):
    """After a sweep, collect every job's ``row.md`` into ``summary.md`` in the sweep dir, and
    pool the jobs that differ only in ``eval.seed`` or in the training seed of a learned side's
    run (``pursuer.checkpoint=RUN_SEED0,RUN_SEED1,RUN_SEED2``) into one row each
    (``pooled.md``, ``pooled.json``), beside the paper's numbers of ``eval.paper_table``."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = Path(config.hydra.sweep.dir)
        rows = [p.read_text().strip() for p in sorted(sweep.glob("*/row.md"))]
        if not rows:
            return
        table = TABLE_HEADER + "\n" + "\n".join(rows) + "\n"
        atomic_write_text(sweep / "summary.md", table)
        print(f"\nsummary of {len(rows)} jobs ({sweep / 'summary.md'}):\n{table}")
        groups: dict[tuple[str, ...], list[dict]] = {}
        shown: dict[tuple[str, ...], tuple[str, ...]] = {}
        ignored = list(config.eval.get("pool_ignore") or [])
        for result_file in sorted(sweep.glob("*/eval.json"), key=lambda f: int(f.parent.name.split("_")[0])):
            result = json.loads(result_file.read_text())
            key, overrides = _match_up(result_file.parent, result, ignored)
            groups.setdefault(key, []).append(result)
            shown.setdefault(key, overrides)
        if not any(len(results) > 1 for results in groups.values()):
            return
        shared = set.intersection(*(set(overrides) for overrides in shown.values()))
        paper_table = config.eval.get("paper_table")
        pooled_rows, pooled_json = [], []
        for key, results in groups.items():
            variant = " ".join(o for o in shown[key] if o not in shared)  # what the sweep varied
            pooled = pooled_summary(results)
            pooled_rows.append(pooled_row(results[0], pooled, variant, paper_table))
            pooled_json.append(
                {
                    "variant": variant,
                    "pursuer": results[0]["pursuer"],
                    "evader": results[0]["evader"],
                    "full_visibility": results[0]["full_visibility"],
                    **pooled,
                }
            )
        table = POOLED_HEADER + "\n" + "\n".join(pooled_rows) + "\n"
        atomic_write_text(sweep / "pooled.md", table)
        atomic_write_json(sweep / "pooled.json", pooled_json)
        beside = f", the paper's Table {paper_table} beside" if paper_table else ""
        print(f"\npooled over seeds{beside} ({sweep / 'pooled.md'}):\n{table}")


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="eval")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
    reuse_freed_image_buffers()
    evaluate(cfg)


if __name__ == "__main__":
    main()
