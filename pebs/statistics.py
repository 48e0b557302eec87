"""Interval estimates over training seeds, as the field reports them (``rliable``: Agarwal et
al., "Deep RL at the edge of the statistical precipice", NeurIPS 2021).

A learned row of a table has one score per training seed (its SR or CT over that seed's
evaluation episodes). :func:`seed_intervals` gives the mean and the interquartile mean (IQM)
of those scores with stratified-bootstrap 95 % confidence intervals; :func:`improvement`
the probability that a run of one method scores higher than a run of another, P(X > Y)
(ties count half), with its bootstrap CI. With few seeds these intervals are wide, and the
IQM of 3 scores trims nothing (it is their mean): that is what they say, not a defect.
A scripted player's row is one run (its numbers do not depend on a training seed).

Every bootstrap draws from numpy's global generator seeded with ``seed`` for the call and
restored after it (rliable 1.2's resamplers call ``np.random.choice`` and ignore the
``random_state`` they are handed), so a table repeats exactly whatever ran before it.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np

__all__ = ["seed_intervals", "improvement", "rank_agreement", "mcnemar_exact", "BOOTSTRAP_REPS"]

BOOTSTRAP_REPS = 2000  # stratified-bootstrap resamples (rliable's default is 50,000; 2,000 keeps a table to seconds)


@contextlib.contextmanager
def _seeded_global_rng(seed: int):
    """numpy's global generator seeded with ``seed`` inside, its caller's state restored after."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _scores(values) -> np.ndarray:
    """Scores as rliable wants them: ``[runs, tasks]`` (one task: the row's match-up)."""
    return np.asarray(values, dtype=float).reshape(-1, 1)


def seed_intervals(values, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict[str, float]:
    """``mean``, ``mean_ci`` ``[low, high]``, ``iqm``, ``iqm_ci`` of per-seed scores."""
    from rliable import library, metrics

    def aggregates(scores):
        return np.array([metrics.aggregate_mean(scores), metrics.aggregate_iqm(scores)])

    with warnings.catch_warnings(), _seeded_global_rng(seed):  # arch deprecates random_state, which rliable passes on
        warnings.simplefilter("ignore", FutureWarning)
        point, interval = library.get_interval_estimates(
            {"row": _scores(values)}, aggregates, reps=reps, random_state=np.random.RandomState(seed)
        )
    (mean, iqm), ci = point["row"], interval["row"]
    return {
        "mean": float(mean),
        "mean_ci": [float(ci[0, 0]), float(ci[1, 0])],
        "iqm": float(iqm),
        "iqm_ci": [float(ci[0, 1]), float(ci[1, 1])],
    }


def improvement(better, worse, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, list[float]]:
    """P(a run of ``better`` scores above a run of ``worse``) and its 95 % CI."""
    from rliable import library, metrics

    with warnings.catch_warnings(), _seeded_global_rng(seed):  # as in seed_intervals
        warnings.simplefilter("ignore", FutureWarning)
        point, interval = library.get_interval_estimates(
            {"pair": (_scores(better), _scores(worse))},
            metrics.probability_of_improvement,
            reps=reps,
            random_state=np.random.RandomState(seed),
        )
    ci = np.asarray(interval["pair"]).reshape(-1)
    return float(point["pair"]), [float(ci[0]), float(ci[1])]


def rank_agreement(ours: dict[str, float], paper: dict[str, float]) -> dict | None:
    """Kendall's tau between our ordering and the paper's over the names both have
    (``None`` with fewer than 3): ``tau``, ``p_value``, ``methods``."""
    from scipy.stats import kendalltau

    shared = [name for name in ours if name in paper and ours[name] is not None]
    if len(shared) < 3:
        return None
    result = kendalltau([ours[n] for n in shared], [paper[n] for n in shared])
    return {"tau": float(result.statistic), "p_value": float(result.pvalue), "methods": shared}


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """McNemar's exact test of two players on the same games: the two-sided p-value that the
    games only one of them wins (``only_a`` won by the first, ``only_b`` by the second) split
    as unevenly as they do if each were as likely to win such a game (a binomial test with
    p = 1/2; 1.0 when no game is won by just one of them)."""
    from scipy.stats import binomtest

    discordant = only_a + only_b
    if discordant == 0:
        return 1.0
    return float(binomtest(only_a, discordant, 0.5).pvalue)
