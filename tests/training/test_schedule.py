"""The two-step schedule: three stages in one run dir, each from the one before, each kept;
a finished stage is skipped on resume."""

import json
import shutil
from functools import partial

import pytest
import torch

from pebs.checkpoints import learner_from_checkpoint
from pebs.training import run_training
from pebs.training.schedule import stage_dirs


@pytest.fixture(scope="module")
def config(smoke_config):
    """The quiet smoke preset on the two-step schedule, 4 epochs of sac_mlp, then the test's overrides."""
    return partial(smoke_config, "train.schedule=two_step", "train.epochs=4", "algo=sac_mlp", quiet=True)


def metadata(run):
    manifest = sorted((run / "checkpoints").glob("epoch*/manifest.json"))[-1]
    return json.loads(manifest.read_text())["metadata"]


@pytest.mark.slow  # a training
def test_two_step_runs_three_stages_each_from_the_one_before(tmp_path, config):
    last = run_training(config(), tmp_path)
    first, second, third = stage_dirs(tmp_path)
    assert third == tmp_path and last.epoch == 2  # shares 0.25, 0.25, 0.5 of 4 epochs
    assert metadata(first)["agents"] == ["evader"] and "pursuer" not in metadata(first)["players"]
    assert metadata(second)["agents"] == ["pursuer"] and metadata(second)["players"]["evader"]["frozen"] is True
    assert metadata(third)["agents"] == ["evader", "pursuer"]
    # stage 2 played stage 1's evader unchanged
    stage1, _ = learner_from_checkpoint(first, "evader")
    stage2, _ = learner_from_checkpoint(second, "evader")
    for (key, a), (_, b) in zip(stage1.state_dict().items(), stage2.state_dict().items()):
        assert torch.equal(a, b), key
    # a killed last stage resumes in that stage: the finished stages are skipped, not retrained
    kept = {
        d: sorted(p.stat().st_mtime_ns for p in (d / "checkpoints").glob("*/manifest.json")) for d in (first, second)
    }
    shutil.rmtree(tmp_path / "checkpoints")
    (tmp_path / "progress.json").unlink()
    again = run_training(config("resume=true"), tmp_path)
    assert again.epoch == 2
    for d in (first, second):
        assert sorted(p.stat().st_mtime_ns for p in (d / "checkpoints").glob("*/manifest.json")) == kept[d]


def test_two_step_refuses_an_algorithm_that_trains_both_sides(tmp_path, config):
    with pytest.raises(ValueError, match="trains one player at a time, but maddpg trains both"):
        run_training(config("algo=maddpg"), tmp_path)
