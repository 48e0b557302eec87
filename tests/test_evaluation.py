"""Metrics of SPEC §6 on hand-made episodes, and the evaluator's determinism."""

import math

import numpy as np
import pytest

from pebs.evaluation import EpisodeRecord, pooled_summary, summarize, wilson_interval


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


def test_pooled_summary_pools_episodes_and_reports_the_spread_between_seeds():
    seed_a = [episode(0, True, 30), episode(1, False, 150)]
    seed_b = [episode(0, True, 15), episode(1, True, 60), episode(2, True, 45)]
    results = [
        {"seed": 0, "episodes_detail": [vars(e) for e in seed_a]},
        {"seed": 1, "episodes_detail": [vars(e) for e in seed_b]},
    ]
    pooled = pooled_summary(results)
    whole = summarize(seed_a + seed_b)
    for key in ("episodes", "success_rate", "capture_time", "capture_time_std", "success_rate_ci95"):
        assert pooled[key] == whole[key]
    assert pooled["seeds"] == [0, 1]
    assert pooled["success_rate_over_seeds"] == pytest.approx([0.75, 0.25])  # per seed 0.5 and 1.0
    per_seed_ct = [(0.2 + 1.0) / 2, (0.1 + 0.4 + 0.3) / 3]
    assert pooled["capture_time_over_seeds"] == pytest.approx([np.mean(per_seed_ct), np.std(per_seed_ct)])


def test_no_episodes_is_an_error():
    with pytest.raises(ValueError, match="eval.episodes"):
        summarize([])


def test_play_episodes_seeds_sampling_and_leaves_the_callers_stream_alone():
    import torch

    from pebs.envs.pursuit_evasion import make_env
    from pebs.evaluation import play_episodes

    env = make_env(batch_size=2, pool_size=2, resolution=64, n_reflex=5, polygon_order="sequential", max_steps=5)

    def sampler(agent):  # a player drawing its targets from torch's global generator
        def act(td):
            td[agent, "action"] = torch.rand(2, 2) * 2 - 1
            return td

        return act

    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    _, first = play_episodes(env, sampler("pursuer"), sampler("evader"), 2, seed=7, record=2, progress=False)
    assert torch.equal(torch.rand(3), expected_next)  # the caller's stream is untouched
    _, second = play_episodes(env, sampler("pursuer"), sampler("evader"), 2, seed=7, record=2, progress=False)
    _, other = play_episodes(env, sampler("pursuer"), sampler("evader"), 2, seed=8, record=2, progress=False)
    paths = [np.stack(r.positions) for r in first]
    assert all(np.array_equal(a, np.stack(b.positions)) for a, b in zip(paths, second))  # same seed, same moves
    assert not all(np.array_equal(a[1:], np.stack(b.positions)[1:]) for a, b in zip(paths, other))


def test_a_recorded_games_strip_is_written_with_256_colours(tmp_path):
    """pebs-eval's Fig. 5 strip is the figure re-encoded with a palette (pebs.plots.palette_png):
    one is committed per recorded evaluation of the benchmark, and the report embeds it as is."""
    import io

    import torch
    from PIL import Image

    from pebs.envs.pursuit_evasion import make_env
    from pebs.evaluation import play_episodes
    from pebs.plots import episode_strip, palette_png

    env = make_env(batch_size=1, pool_size=1, resolution=64, n_reflex=5, polygon_order="sequential", max_steps=4)

    def still(agent):
        def act(td):
            td[agent, "action"] = torch.zeros(1, 2)
            return td

        return act

    _, recordings = play_episodes(env, still("pursuer"), still("evader"), 1, seed=0, record=1, progress=False)
    strip = episode_strip(recordings[0], tmp_path / "episode_0000_strip.png", n_snapshots=3)
    image = Image.open(strip)
    assert image.mode == "P" and len(image.getcolors(256)) <= 256
    again = Image.open(io.BytesIO(palette_png(strip.read_bytes())))
    assert np.array_equal(np.asarray(again.convert("RGB")), np.asarray(image.convert("RGB")))  # no pixel changes
    assert not list(tmp_path.glob(".*.tmp"))
