"""``pebs-bench``: throughput of the env against the naive loop, measured in one run.

    pebs-bench env.batch_size=256 env.n_vertices=40 bench.steps=200
    pebs-bench bench.target=player player=planner        # a scripted pursuer's decisions/s, RLS in turn

One env-step = both players moved, sight, capture, both contaminated regions and both
3 x R x R images. The env and the naive loop are timed in turn (``bench.turns`` slices of
each a repeat), ``bench.repeats`` times; ``speedup_vs_naive`` is the median of the
per-repeat ratios. The last stdout line is one JSON object.
"""

from __future__ import annotations

import json
import statistics
import time

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from tqdm import tqdm

import pebs.config  # noqa: F401  (registers the schemas)
import pebs.players  # noqa: F401  (registers the players' and algorithms' schemas)
from pebs.cli.common import CONFIG_PATH, reuse_freed_image_buffers, user_errors_are_one_line
from pebs.envs.naive_loop import NaiveLoop
from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.io import atomic_write_text


def _split(total: int, parts: int) -> list[int]:
    """``total`` as ``parts`` near-equal non-negative integers (the first ones larger)."""
    return [total // parts + (1 if k < total % parts else 0) for k in range(parts)]


def bench_env(cfg: DictConfig) -> dict:
    env = make_env(cfg.env)
    b = env.batch_size[0]
    torch.manual_seed(cfg.env.seed)
    td = env.reset()
    n_actions = 64  # cycled; drawing actions is not part of an env-step
    actions = [torch.rand(2, b, 2) * 2 - 1 for _ in range(n_actions)]

    def run(n_steps: int) -> float:
        """Seconds for ``n_steps`` batched env steps."""
        nonlocal td
        start = time.perf_counter()
        for t in range(n_steps):
            for k, agent in enumerate(AGENTS):
                td[agent, "action"] = actions[t % n_actions][k]
            td = env.step_and_maybe_reset(td)[1]
        return time.perf_counter() - start

    naive = None
    if cfg.bench.naive_env_steps > 0:
        base = env.base_env
        n_naive = min(b, 16)
        naive = NaiveLoop(
            [base.polygon(i) for i in range(n_naive)], cfg.env.resolution, cfg.env.step_length, cfg.env.capture_radius
        )
        naive_steps = max(1, cfg.bench.naive_env_steps // n_naive)
        naive_rng = np.random.default_rng(0)
        naive.step(naive_rng.uniform(-1, 1, size=(n_naive, 2, 2)))  # warm-up, like the env's

    def run_naive(n_steps: int) -> float:
        """Seconds for ``n_steps`` steps of the naive loop's ``n_naive`` games."""
        start = time.perf_counter()
        for _ in range(n_steps):
            naive.step(naive_rng.uniform(-1, 1, size=(n_naive, 2, 2)))
        return time.perf_counter() - start

    run(cfg.bench.warmup)
    # The env and the naive loop take turns, in bench.turns slices a repeat, so that each
    # ratio compares the two on the machine as it was in the same second (this machine's
    # speed drifts by +-15 % within a minute, and by more from one second to the next).
    turns = cfg.bench.turns
    env_slices = _split(cfg.bench.steps, turns)
    naive_slices = _split(naive_steps, turns) if naive is not None else [0] * turns
    rates, naive_rates = [], []
    for r in range(cfg.bench.repeats):
        env_s = naive_s = 0.0
        for env_n, naive_n in tqdm(
            list(zip(env_slices, naive_slices)), leave=False, desc=f"timing {r + 1}/{cfg.bench.repeats}"
        ):
            env_s += run(env_n)
            if naive_n:  # always 0 when the naive loop is skipped
                naive_s += run_naive(naive_n)
        rates.append(cfg.bench.steps * b / env_s)
        if naive is not None:
            naive_rates.append(naive_steps * n_naive / naive_s)
    result = {"env_steps_per_s": statistics.median(rates), "env_steps_per_s_repeats": rates}
    if naive is not None:
        result["naive_env_steps_per_s"] = statistics.median(naive_rates)
        result["naive_env_steps_per_s_repeats"] = naive_rates
        ratios = [rate / naive_rate for rate, naive_rate in zip(rates, naive_rates)]
        result["speedup_vs_naive"] = statistics.median(ratios)
        result["speedup_vs_naive_repeats"] = ratios
    result.update(
        batch_size=b,
        n_vertices=cfg.env.n_vertices,
        resolution=cfg.env.resolution,
        torch_threads=torch.get_num_threads(),
        turns=turns,
    )
    return result


def bench_train(cfg: DictConfig) -> dict:
    """Collection and update throughput of a training setup (e.g. ``experiment=pebs_quick``)."""
    import tempfile

    from pebs.training import Trainer

    with tempfile.TemporaryDirectory() as tmp, open_dict(cfg):
        cfg.train.wandb = False
        cfg.train.csv = False
        trainer = Trainer(cfg, tmp)
        collector = trainer.make_collector()
        batches = iter(collector)
        with torch.no_grad():  # fill the buffers so that updates can start
            while any(len(b) < cfg.train.min_buffer for b in trainer.buffers.values()):
                trainer.store(next(batches))
        collect_s = update_s = 0.0
        frames = updates = 0
        warmup, timed = cfg.bench.train_warmup_epochs, cfg.bench.train_epochs
        for k in tqdm(range(warmup + timed), desc="epochs", leave=False):
            epoch = trainer.run_epoch(batches)  # the training's own epoch: collect, store, update
            if k >= warmup:
                collect_s, update_s = collect_s + epoch.collect_s, update_s + epoch.update_s
                frames, updates = frames + epoch.frames, updates + len(epoch.updates)
        collector.shutdown()
        trainer.close()
    return {
        "updates_per_s": updates / update_s,
        "env_steps_per_s": frames / collect_s,
        "learners": {agent: learner.name for agent, learner in sorted(trainer.learners.items())},
        "batch_size": cfg.train.batch_size,
        "resolution": cfg.env.resolution,
        "device": cfg.device,
        "torch_threads": torch.get_num_threads(),
    }


def bench_player(cfg: DictConfig) -> dict:
    """Decisions per second of a scripted pursuer (``player=planner``) at ``bench.player_batch``
    sub-envs against ``bench.opponent``, and of ``bench.baseline`` (RLS) timed in turn with it
    in the same games: only the players' calls are timed, not the env."""
    from pebs.baselines.scripted import PURSUERS, make_player

    if cfg.player not in PURSUERS:
        raise ValueError(
            f"bench.target=player times a scripted pursuer; player={cfg.player!r} is not one of "
            f"{', '.join(sorted(PURSUERS))}."
        )
    with open_dict(cfg):
        cfg.env.batch_size = cfg.bench.player_batch
    params = OmegaConf.to_container(cfg.player_params, resolve=True)
    names = [cfg.player] + ([cfg.bench.baseline] if cfg.bench.baseline not in (None, cfg.player) else [])
    games = {}  # name -> [env, its pursuer, its evader, tensordict]: the same seeds, so the same polygons and starts
    for name in names:
        env = make_env(cfg.env)
        bank, env_config = env.base_env.bank, env.base_env.config
        pursuer = make_player(
            "pursuer", name, bank, env_config, seed=cfg.env.seed, **(params if name == cfg.player else {})
        )
        evader = make_player("evader", cfg.bench.opponent, bank, env_config, seed=cfg.env.seed)
        games[name] = [env, pursuer, evader, env.reset()]
    b = cfg.env.batch_size
    timed = {name: [] for name in names}

    def run(name: str, n_steps: int) -> float:
        """Seconds the pursuer ``name`` spent deciding over ``n_steps`` batched steps."""
        env, pursuer, evader, td = games[name]
        seconds = 0.0
        for _ in range(n_steps):
            start = time.perf_counter()
            pursuer(td)
            seconds += time.perf_counter() - start
            evader(td)
            td = env.step_and_maybe_reset(td)[1]
        games[name][3] = td
        return seconds

    for name in names:
        run(name, cfg.bench.warmup)
    slices = _split(cfg.bench.steps, cfg.bench.turns)
    for r in range(cfg.bench.repeats):
        seconds = dict.fromkeys(names, 0.0)
        for n in tqdm(slices, leave=False, desc=f"timing {r + 1}/{cfg.bench.repeats}"):
            for name in names:  # in turn: both see the machine as it was in the same second
                seconds[name] += run(name, n)
        for name in names:
            timed[name].append(cfg.bench.steps * b / seconds[name])
    result = {
        "player": cfg.player,
        "decisions_per_s": statistics.median(timed[cfg.player]),
        "decisions_per_s_repeats": timed[cfg.player],
    }
    baseline = cfg.bench.baseline
    if baseline in timed and baseline != cfg.player:
        ratios = [a / c for a, c in zip(timed[cfg.player], timed[baseline])]
        result.update(
            {
                "baseline": baseline,
                "baseline_decisions_per_s": statistics.median(timed[baseline]),
                "baseline_decisions_per_s_repeats": timed[baseline],
                "ratio_to_baseline": statistics.median(ratios),
            }
        )
    result.update(
        batch_size=b, opponent=cfg.bench.opponent, n_vertices=cfg.env.n_vertices, resolution=cfg.env.resolution
    )
    return result


@hydra.main(version_base=None, config_path=CONFIG_PATH, config_name="bench")
@user_errors_are_one_line
def main(cfg: DictConfig) -> None:
    reuse_freed_image_buffers()
    if cfg.bench.turns < 1:
        raise ValueError(
            f"bench.turns={cfg.bench.turns} must be at least 1 (slices a repeat, in which the timed parts take turns)."
        )
    if cfg.bench.target == "env":
        result = bench_env(cfg)
    elif cfg.bench.target == "train":
        result = bench_train(cfg)
    elif cfg.bench.target == "player":
        result = bench_player(cfg)
    else:
        raise ValueError(f"bench.target={cfg.bench.target!r} is unknown; valid targets: env, train, player")
    result["config"] = OmegaConf.to_container(cfg, resolve=True)
    line = json.dumps(result)
    if cfg.bench.out:
        atomic_write_text(cfg.bench.out, line + "\n")
    print(line)


if __name__ == "__main__":
    main()
