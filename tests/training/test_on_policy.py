"""The on-policy path of the learner seam, proven by ``algo=ippo``: the trainer keeps the last
rollout ``[B', T]`` instead of a replay buffer, learns from it once, and GAE runs along T."""

import numpy as np
import pytest
import torch

from pebs.training import Trainer


@pytest.fixture
def trainer(smoke_config, tmp_path):
    """An IPPO trainer of the quiet smoke preset (8 sub-envs, 64 env-steps a batch: T = 8)."""

    def make(*overrides):
        made = Trainer(smoke_config("algo=ippo", "algo.hidden=16", *overrides, quiet=True), tmp_path)
        made.collected = next(iter(made.make_collector()))
        return made

    yield make


def test_an_on_policy_learner_learns_from_the_last_rollout_once(trainer):
    made = trainer()
    assert made.buffers == {}  # no replay buffer for it
    made.store(made.collected)
    rollout = made.rollouts["pursuer"]
    assert rollout.batch_size == torch.Size([8, 8])  # sub-envs x decisions, in time order
    assert ("pursuer", "action_log_prob") in rollout.keys(True)
    updates = made.update_learners()
    assert made.updates == {"pursuer": 2, "evader": 2}  # train.updates_per_epoch minibatches each
    assert all(np.isfinite(v) for u in updates for v in u.values())
    assert made.update_learners() == []  # a rollout is learnt from once
    made.close()


def test_gae_runs_along_each_sub_env_in_time_order(trainer):
    made = trainer()
    made.store(made.collected)
    learner = made.learners["pursuer"]
    rollout = made.rollouts["pursuer"]
    next(learner.rollout_batches(rollout, 16))  # computes the advantages, once, on the rollout
    p = learner.params
    with torch.no_grad():
        value = learner.critic(rollout.clone())["pursuer", "state_value"].squeeze(-1)
        next_value = learner.critic(rollout["next"].clone())["pursuer", "state_value"].squeeze(-1)
    reward = rollout["next", "pursuer", "reward"].squeeze(-1)
    done = rollout["next", "pursuer", "done"].squeeze(-1).float()
    terminated = rollout["next", "pursuer", "terminated"].squeeze(-1).float()
    expected = torch.zeros_like(reward)
    running = torch.zeros(reward.shape[0])
    for t in reversed(range(reward.shape[1])):  # GAE's recursion, by hand
        delta = reward[:, t] + p.gamma * (1 - terminated[:, t]) * next_value[:, t] - value[:, t]
        running = delta + p.gamma * p.lmbda * (1 - done[:, t]) * running
        expected[:, t] = running
    torch.testing.assert_close(rollout["pursuer", "advantage"].squeeze(-1), expected, rtol=1e-4, atol=1e-6)


def test_with_demonstrations_ppo_learns_only_where_its_own_policy_played(trainer):
    made = trainer("train.expert_share=0.25", "algo.imitation_weight=1")
    made.store(made.collected)
    rollout = made.rollouts["pursuer"]
    assert rollout.batch_size[0] == 8  # every sub-env kept: the expert's games are demonstrations
    acted = rollout["pursuer", "acted"][:, 0, 0].numpy()
    # the expert pursuer plays the evader learner's block; the pursuer's own policy the rest
    np.testing.assert_array_equal(acted, ~made.expert_games["evader"])
    np.testing.assert_array_equal(rollout["pursuer", "expert"][:, 0, 0].numpy(), ~acted)
    learner = made.learners["pursuer"]
    batch = next(learner.rollout_batches(rollout, 64))  # the whole rollout, shuffled
    scalars = learner.update(batch)
    assert np.isfinite(scalars["pursuer/loss_imitation"]) and np.isfinite(scalars["pursuer/loss_objective"])
    made.close()
