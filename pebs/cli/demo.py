"""``pebs-demo``: the committed PEBS pursuer, RLS and the planner against the rash evader.

    pebs-demo                      # trains nothing: plays the players, writes GIFs, a table, demo.html
    pebs-demo demo.games=48        # more games per setting
    pebs-demo demo.train=true      # also the smoke preset's training and its pursuer's evaluation

Each pursuer plays ``demo.games`` games on unseen test polygons (the ``pebs-eval`` test set)
and as many on the first Gibson floor plans (imported from the data package the setup
installs into ``<run dir>/maps``), all with the same eval seed. Written to the run dir:

- ``<pursuer>.gif``: its first game on a polygon, then its first game on a map; the game on
  the left, the true contaminated region beside it and, for PEBS, the belief it renders;
- ``fig3_images.png``: the paper's Fig. 3 (both players' three image channels, random players);
- ``demo.md`` and ``demo.json``: SR and CT with 95 % CIs per pursuer and setting;
- ``demo.html``: all of it on one self-contained page.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

import pebs.config  # noqa: F401  (registers the schemas)
import pebs.players  # noqa: F401  (registers the players' and algorithms' schemas)
from pebs.cli.common import CONFIG_PATH, reuse_freed_image_buffers, run_dir, user_errors_are_one_line
from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.evaluation import recorded_belief
from pebs.io import atomic_write_json, atomic_write_text, code_commit
from pebs.plots import episode_frames, image_channels_figure, write_gif

LEARNED = "learned"  # the name in demo.pursuers of the committed player demo.player
REPO_ROOT = Path(__file__).resolve().parents[2]
MAKE_PLAYER = (
    "pebs-train experiment=pebs_quick algo=sac_pebs hydra.run.dir=runs/train/sac_pebs_seed0 && "
    "pebs-export runs/train/sac_pebs_seed0 --out results/quick/players/sac_pebs_seed0"
)


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="demo")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
    reuse_freed_image_buffers()
    directory = run_dir()
    demo = cfg.demo
    if demo.games <= 0:
        raise ValueError(f"demo.games={demo.games} must be a positive number of games.")
    player = committed_player(demo.player) if LEARNED in demo.pursuers else None
    fig3 = random_players_figure(cfg, directory / demo.out)
    maps = import_maps(demo.games, directory / "maps")
    # the first demo.games test polygons (the pool is generated in order; no more than are played)
    settings = {
        "unseen polygons": [f"env.pool_size={demo.games}"],
        "Gibson maps": [f"env.map_set={maps}", "env.polygon_order=sequential"],
    }
    rows, gifs = [], {}
    for name in demo.pursuers:
        frames = []
        for setting, overrides in settings.items():
            match, frames_here = play(name, player, demo, overrides, setting)
            frames += frames_here
            rows.append(
                {
                    "pursuer": name,
                    "label": match.players["pursuer"]["label"],
                    "setting": setting,
                    **{
                        k: match.summary[k]
                        for k in ("episodes", "success_rate", "success_rate_ci95", "capture_time", "capture_time_ci95")
                    },
                }
            )
        gifs[name] = write_gif(frames, directory / f"{name if name != LEARNED else 'pebs'}.gif", fps=demo.fps)
        here = [r for r in rows if r["pursuer"] == name]
        print(
            f"{display_name(name):<12} "
            + "   ".join(f"{r['setting']}: SR {r['success_rate']:.2f}, CT {r['capture_time']:.2f}" for r in here)
            + f"   ({here[0]['episodes']} games each)  {gifs[name]}"
        )
    table = results_table(rows, demo.evader)
    atomic_write_text(directory / "demo.md", table + "\n")
    atomic_write_json(
        directory / "demo.json",
        {"rows": rows, "player": str(player) if player else None, "seed": demo.seed, "evader": demo.evader},
    )
    page = demo_page(directory / "demo.html", table, gifs, fig3, player, demo)
    print(f"table: {directory / 'demo.md'}")
    print(f"Fig. 3: {fig3}")
    print(f"page: {page}")
    if demo.train:
        train_and_evaluate(cfg, directory)


def display_name(name: str) -> str:
    return {LEARNED: "PEBS", "rls": "RLS", "planner": "planner"}.get(name, name)


def committed_player(path: str) -> Path:
    """``demo.player`` as a path: relative to the working directory, else to the repository
    (so the demo finds ``results/quick/`` from anywhere); a missing one names the command."""
    candidates = [Path(path)] if Path(path).is_absolute() else [Path.cwd() / path, REPO_ROOT / path]
    for candidate in candidates:
        if candidate.exists():
            return candidate.resolve()
    raise FileNotFoundError(
        f"demo.player={path} is missing; make the committed PEBS pursuer with `{MAKE_PLAYER}` "
        f"(about an hour on 2 cores), or set demo.player=DIR to an exported player or a "
        f"pebs-train run dir."
    )


def random_players_figure(cfg: DictConfig, path: Path) -> Path:
    """The paper's Fig. 3 after ``demo.steps`` moves of random players in ``cfg.env``."""
    env = make_env(cfg.env)
    generator = torch.Generator().manual_seed(cfg.env.seed)
    td = env.reset()
    moves = 0
    for _ in range(cfg.demo.steps):
        for agent in AGENTS:
            td[agent, "action"] = torch.rand(env.batch_size[0], 2, generator=generator) * 2 - 1
        td = env.step(td)
        moves += 1
        if td["next", "done"][0].item():
            td = td["next"]
            break
        td = td["next"]
    positions = {agent: tuple(td[agent, "observation"][0, 0:2].tolist()) for agent in AGENTS}
    images = {agent: td[agent, "pixels"][0].numpy() for agent in AGENTS}
    return image_channels_figure(
        env.base_env.polygon(0),
        positions,
        images,
        path,
        title=f"step {moves}, random players: each one's three image channels",
    )


def import_maps(n: int, out: Path) -> Path:
    """The first ``n`` Gibson plans (by name) that import, as a map set in ``out``."""
    from pebs.world.floorplans import gibson_plans, import_plans

    plans = gibson_plans()
    # 4 of the 190 plans are discarded as not navigable; a few spare ones keep n maps
    report = import_plans(plans[: n + 6], out, source="gibson", contact_sheet=False)
    if len(report.maps) < n:
        raise ValueError(
            f"demo.games={n}: only {len(report.maps)} of the first {n + 6} Gibson plans import; ask for fewer games."
        )
    return out


def play(name: str, player: Path | None, demo: DictConfig, overrides: list[str], setting: str):
    """``demo.games`` games of pursuer ``name`` against ``demo.evader`` (a ``pebs-eval`` job's
    config with ``overrides``); returns the match and the GIF frames of its first game."""
    from hydra import compose

    from pebs.cli.eval import play_match

    # no belief-IoU metric every move: the GIF shows the belief, and the demo keeps to its 2 minutes
    pursuer = [f"pursuer={name}"] + (
        [f"pursuer.checkpoint={player}", "+pursuer.metrics=false"] if name == LEARNED else []
    )
    cfg = compose(
        config_name="eval",
        overrides=[
            *pursuer,
            f"evader={demo.evader}",
            f"eval.episodes={demo.games}",
            f"eval.seed={demo.seed}",
            "eval.record=1",
            "eval.progress=false",
            f"env.resolution={demo.resolution}",
            *overrides,
        ],
    )
    match = play_match(cfg)
    recording = match.recordings[0]
    belief = recorded_belief(match.pursuer, recording)
    outcome = f"captured at t = {len(recording.positions) - 1}" if recording.captured else "not captured (timeout)"
    title = f"{display_name(name)} vs {demo.evader} on {setting[:-1] if setting.endswith('s') else setting}: {outcome}"
    return match, episode_frames(recording, belief, title=title, every=demo.frame_every)


def results_table(rows: list[dict], evader: str) -> str:
    """The markdown table: one row per pursuer and setting."""
    lines = [f"| pursuer (vs {evader}) | played on | SR [95% CI] | CT [95% CI] | games |", "|---|---|---|---|---|"]
    for r in rows:
        sr_low, sr_high = r["success_rate_ci95"]
        ct_low, ct_high = r["capture_time_ci95"]
        lines.append(
            f"| {display_name(r['pursuer'])} | {r['setting']} | {r['success_rate']:.3f} "
            f"[{sr_low:.3f}, {sr_high:.3f}] | {r['capture_time']:.3f} [{ct_low:.3f}, {ct_high:.3f}] "
            f"| {r['episodes']} |"
        )
    return "\n".join(lines)


def demo_page(path: Path, table: str, gifs: dict, fig3: Path, player: Path | None, demo: DictConfig) -> Path:
    """One self-contained page (images inline): the table, the GIFs, Fig. 3, where it came from."""
    from pebs.report import LOADED_SCRIPT, STYLE, figure_html, markdown_table_html

    provenance = ""
    if player is not None:
        meta_file = player / "player.json"
        meta = json.loads(meta_file.read_text()) if meta_file.exists() else {}
        provenance = (
            f"<p>PEBS is <code>{html.escape(str(player))}</code>"
            + (
                f", trained with seed {meta.get('train_seed')} at commit <code>"
                f"{html.escape(str(meta.get('commit') or '?'))[:12]}</code>"
                if meta
                else ""
            )
            + ".</p>"
        )
    figures = "\n".join(
        figure_html(gif, f"{display_name(name)} against {demo.evader}: a polygon game, then a Gibson map game", 980)
        for name, gif in gifs.items()
    )
    body = (
        f"<h1>pebs demo</h1><p>A pursuer sees the evader only along unobstructed lines of sight, so it has to "
        f"reason about where the evader may be: the <em>contaminated region</em>. PEBS learns a belief of that "
        f"region from its images and renders it; RLS (the randomized lion's strategy) and the planner are "
        f"scripted. Each played {demo.games} games against the {html.escape(demo.evader)} evader on unseen "
        f"polygons and {demo.games} on Gibson floor plans (eval seed {demo.seed}).</p>"
        f"<h2>Results</h2>{markdown_table_html(table)}{provenance}"
        f"<h2>Games</h2>{figures}<h2>The images a player sees (the paper's Fig. 3)</h2>"
        f"{figure_html(fig3, 'Fig. 3: the game and each player its three image channels', 980)}"
        f"<p>Commit <code>{html.escape(code_commit() or '?')}</code>.</p>"
    )
    page = (
        f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>pebs demo</title>"
        f"<style>{STYLE}</style></head><body>{body}{LOADED_SCRIPT}</body></html>"
    )
    return atomic_write_text(path, page)


def train_and_evaluate(cfg: DictConfig, directory) -> None:
    """The smoke preset's training in ``directory/train``, then its pursuer against rash."""
    from hydra import compose

    from pebs.baselines.learned import LearnedPlayer
    from pebs.baselines.scripted import make_player
    from pebs.config import TEST_SET
    from pebs.evaluation import play_episodes, summarize
    from pebs.players import add_player_transforms
    from pebs.training import run_training

    train_cfg = compose(config_name="train", overrides=[f"experiment={cfg.demo.train_preset}"])
    train_dir = directory / "train"
    trainer = run_training(train_cfg, train_dir)
    env = make_env(
        train_cfg.env,
        batch_size=min(cfg.demo.eval_episodes, 20),
        pool_size=cfg.demo.eval_episodes,
        **TEST_SET,
    )
    config = env.base_env.config
    pursuer = LearnedPlayer("pursuer", env.base_env.bank, config, checkpoint=str(train_dir))
    evader = make_player("evader", "rash", env.base_env.bank, config, seed=1)
    add_player_transforms(env, pursuer, evader)
    episodes, _ = play_episodes(env, pursuer, evader, cfg.demo.eval_episodes, seed=0, progress=False)
    summary = summarize(episodes)
    summary["pursuer_belief_iou"] = pursuer.belief_iou
    atomic_write_json(directory / "eval_learned_vs_rash.json", summary)
    print(
        f"trained {trainer.epoch} epochs ({trainer.env_steps} env-steps); learned pursuer vs rash on "
        f"{summary['episodes']} unseen polygons: SR {summary['success_rate']:.2f}, CT {summary['capture_time']:.2f}"
    )
    print(f"results: {directory}")
    print(f"  training: {train_dir} (checkpoints/, logs/ as CSV, learning_curves.png, belief_*.png)")
    print(f"  evaluation: {directory / 'eval_learned_vs_rash.json'}")


if __name__ == "__main__":
    main()
