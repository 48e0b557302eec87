"""Metrics of SPEC §6 on hand-made episodes, and the evaluator's determinism."""
import math

import pytest

from pebs.evaluation import EpisodeRecord, summarize, wilson_interval


def episode(i, captured, steps, horizon=150):
    return EpisodeRecord(i, "p", captured, steps, steps / horizon if captured else 1.0)


def test_metrics_on_hand_made_episodes_timeouts_count_as_one():
    episodes = [episode(0, True, 30), episode(1, True, 75), episode(2, False, 150), episode(3, True, 15)]
    s = summarize(episodes)
    assert s["episodes"] == 4
    assert s["success_rate"] == pytest.approx(0.75)
    assert s["success_rate_std"] == pytest.approx(math.sqrt(0.75 * 0.25))
    cts = [0.2, 0.5, 1.0, 0.1]
    mean = sum(cts) / 4
    assert s["capture_time"] == pytest.approx(mean)
    assert s["capture_time_std"] == pytest.approx(math.sqrt(sum((c - mean) ** 2 for c in cts) / 4))
    sample_std = math.sqrt(sum((c - mean) ** 2 for c in cts) / 3)
    lo, hi = s["capture_time_ci95"]
    assert hi - mean == pytest.approx(1.959963984540054 * sample_std / 2)
    assert lo < mean < hi
    sr_lo, sr_hi = s["success_rate_ci95"]
    assert 0 <= sr_lo < 0.75 < sr_hi <= 1


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 20)[0] == 0.0
    assert wilson_interval(20, 20)[1] == 1.0


def test_no_episodes_is_an_error():
    with pytest.raises(ValueError, match="eval.episodes"):
        summarize([])
