"""Evaluation: play many episodes between two players and report SPEC §6 metrics.

- Success rate (SR): share of episodes with capture before T.
- Capture time (CT): capture step / T; a timeout counts as 1.0.
- Each metric: mean, standard deviation over episodes, 95 % confidence interval (Wilson
  score interval for SR, normal interval of the mean for CT).

Episodes are played in rounds of B sub-envs. Round r, sub-env b plays episode
``r * B + b`` on polygon ``pool[(r * B + b) % len(pool)]`` (the env's sequential order),
from start positions drawn by the env's seeded generator; a round lasts until every
sub-env is done, and only the first N episodes *by index* count (not the first N to
finish, which would favour short games). The same seed gives the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


@dataclass
class EpisodeRecord:
    """One evaluated episode."""

    episode: int
    polygon: str
    captured: bool
    steps: int  # capture step (1..T) or T on timeout
    capture_time: float  # steps / T if captured else 1.0


@dataclass
class Recording:
    """Everything needed to draw one episode: positions per step and the pursuer's images."""

    episode: int
    polygon: object  # shapely Polygon
    positions: list = field(default_factory=list)  # per step: (2, 2) [player, (x, y)]
    pursuer_pixels: list = field(default_factory=list)  # per step: (3, R, R) uint8
    captured: bool = False


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(episodes: list[EpisodeRecord]) -> dict:
    """SR and CT with std and 95 % CIs over ``episodes`` (a timeout is CT 1.0)."""
    n = len(episodes)
    if n == 0:
        raise ValueError("no episodes to summarise; eval.episodes must be positive")
    captured = np.array([e.captured for e in episodes], dtype=np.float64)
    capture_time = np.array([e.capture_time for e in episodes], dtype=np.float64)
    ct_mean = float(capture_time.mean())
    ct_std = float(capture_time.std())
    ct_half = Z_95 * float(capture_time.std(ddof=1)) / math.sqrt(n) if n > 1 else float("nan")
    sr_low, sr_high = wilson_interval(int(captured.sum()), n)
    return {
        "episodes": n,
        "success_rate": float(captured.mean()),
        "success_rate_std": float(captured.std()),
        "success_rate_ci95": [sr_low, sr_high],
        "capture_time": ct_mean,
        "capture_time_std": ct_std,
        # CT lies in [0, 1], so is its interval
        "capture_time_ci95": [max(0.0, ct_mean - ct_half), min(1.0, ct_mean + ct_half)],
    }


def pooled_summary(results: list[dict]) -> dict:
    """One row from several evaluation jobs of the same match-up (different eval seeds, or
    learned players trained with different seeds).

    ``results`` are ``pebs-eval`` results (``eval.json``: ``seed``, ``episodes_detail``, and per
    learned player ``players.<side>.train_seed``). Returns :func:`summarize` over all their
    episodes pooled, plus the spread between the jobs: ``seeds`` (eval seeds), ``train_seeds``
    (per job, its learned players' training seeds; only when some player was learned),
    ``success_rate_over_seeds`` / ``capture_time_over_seeds`` ``[mean, std]`` of the per-job
    means (std 0 for one job), and those means, ``success_rate_per_seed`` / ``capture_time_per_seed``.
    """
    if not results:
        raise ValueError("no evaluation results to pool")
    episodes = [EpisodeRecord(**e) for r in results for e in r["episodes_detail"]]
    per_seed = [summarize([EpisodeRecord(**e) for e in r["episodes_detail"]]) for r in results]
    out = summarize(episodes)
    out["seeds"] = [r["seed"] for r in results]
    train_seeds = [
        [p["train_seed"] for p in r.get("players", {}).values() if p.get("train_seed") is not None] for r in results
    ]
    if any(train_seeds):
        out["train_seeds"] = [seeds[0] if len(seeds) == 1 else seeds for seeds in train_seeds]
    for key in ("success_rate", "capture_time"):
        values = np.array([s[key] for s in per_seed])
        out[f"{key}_over_seeds"] = [float(values.mean()), float(values.std())]
        out[f"{key}_per_seed"] = [float(v) for v in values]
    return out


def play_episodes(
    env, pursuer, evader, episodes: int, seed: int, record: int = 0, progress: bool = True
) -> tuple[list[EpisodeRecord], list[Recording]]:
    """Play ``episodes`` games of ``pursuer`` against ``evader`` in ``env`` (see :func:`_play`).

    Torch's generator is seeded with ``seed`` for the games (learned players sample their
    actions from it) and restored afterwards, so the caller's random stream is untouched.
    """
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        return _play(env, pursuer, evader, episodes, seed, record, progress)


@torch.no_grad()
def _play(
    env, pursuer, evader, episodes: int, seed: int, record: int, progress: bool
) -> tuple[list[EpisodeRecord], list[Recording]]:
    """Play ``episodes`` games of ``pursuer`` against ``evader`` in ``env``.

    ``env`` is the transformed env of :func:`pebs.envs.pursuit_evasion.make_env` with
    ``polygon_order="sequential"``; the players are callables writing
    ``(agent, "action")``. The first ``record`` episodes are also returned as
    :class:`Recording`.
    """
    if episodes <= 0:
        raise ValueError(f"eval.episodes={episodes} must be a positive number of episodes")
    base = env.base_env
    b = base.batch_size[0]
    max_steps = base.config.max_steps
    env.set_seed(seed)
    base.restart_sequential_order()  # episode k plays on pool polygon k % len(pool)
    records: list[EpisodeRecord] = []
    recordings: list[Recording] = []
    rounds = math.ceil(episodes / b)
    bar = tqdm(total=episodes, desc="episodes", disable=not progress, leave=False)
    for r in range(rounds):
        td = env.reset()
        first = r * b
        n_here = min(b, episodes - first)
        done = np.zeros(b, dtype=bool)
        steps = np.full(b, max_steps, dtype=np.int64)
        captured = np.zeros(b, dtype=bool)
        names = [base.bank.info[int(i)].name for i in base.polygon_indices]
        watched = [Recording(first + k, base.polygon(k)) for k in range(min(record - len(recordings), n_here))]
        for recording in watched:
            recording.positions.append(base.positions[recording.episode - first])
            recording.pursuer_pixels.append(td["pursuer", "pixels"][recording.episode - first].numpy().copy())
        for t in range(1, max_steps + 1):
            td = evader(pursuer(td))
            td = env.step(td)
            nxt = td["next"]
            now_done = nxt["done"].squeeze(-1).numpy() & ~done
            now_captured = nxt["terminated"].squeeze(-1).numpy() & now_done
            steps[now_done] = t
            captured[now_captured] = True
            for recording in watched:
                k = recording.episode - first
                if not done[k]:
                    recording.positions.append(base.positions[k])
                    recording.pursuer_pixels.append(nxt["pursuer", "pixels"][k].numpy().copy())
                    recording.captured = bool(captured[k])
            bar.update(int(now_done[:n_here].sum()))
            done |= now_done
            if done[:n_here].all():
                break
            td = nxt
        for k in range(n_here):
            records.append(
                EpisodeRecord(
                    first + k, names[k], bool(captured[k]), int(steps[k]), steps[k] / max_steps if captured[k] else 1.0
                )
            )
        recordings.extend(watched)
    bar.close()
    return records, recordings


def recorded_belief(pursuer, recording: Recording) -> np.ndarray | None:
    """The belief ``pursuer`` renders on each state of ``recording`` ``(T, R, R)`` in [0, 1]
    (:meth:`~pebs.baselines.learned.LearnedPlayer.rendered_belief`), or None for a player
    without one (a scripted player, a learner without a belief)."""
    render = getattr(pursuer, "rendered_belief", None)
    return render(np.stack(recording.pursuer_pixels)) if render is not None else None


__all__ = [
    "EpisodeRecord",
    "Recording",
    "summarize",
    "pooled_summary",
    "wilson_interval",
    "play_episodes",
    "recorded_belief",
]
