"""maddpg: centralised critics that read the true state and the opponent's action,
decentralised actors that read neither, noise only while collecting, and an evaluation
player built without critics."""

from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pebs.baselines.learned import LearnedPlayer
from pebs.envs.pursuit_evasion import make_env
from pebs.losses.base import EnvInfo, algorithm_config, make_learner
from pebs.training import run_training

AGENTS = ("pursuer", "evader")


def learner(**params):
    cfg = algorithm_config("maddpg", overrides={"encoder_channels": 8, "feature_dim": 16, "hidden": 32, **params})
    torch.manual_seed(0)
    return make_learner(cfg, AGENTS, EnvInfo(resolution=64, max_steps=20))


def batch(n=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    td = TensorDict({"state": torch.rand(n, 5, generator=g)}, batch_size=[n])
    for agent in AGENTS:
        td[agent, "pixels"] = torch.randint(0, 2, (n, 3, 64, 64), generator=g, dtype=torch.uint8)
        td[agent, "observation"] = torch.rand(n, 5, generator=g)
        td[agent, "action"] = torch.rand(n, 2, generator=g) * 2 - 1
    return td


def test_critic_reads_the_state_and_the_opponents_action_and_the_actor_reads_neither():
    maddpg = learner()
    critic = maddpg.losses["pursuer"].value_network
    td = batch()
    for key in ("state", ("evader", "action"), ("evader", "observation")):
        td[key] = td[key].clone().requires_grad_(True)
    with maddpg.losses["pursuer"].value_network_params.to_module(critic):
        value = critic(td)["pursuer", "state_action_value"].sum()
    grads = torch.autograd.grad(value, [td["state"], td["evader", "action"], td["evader", "observation"]])
    assert all(bool((g.abs().sum(-1) > 0).all()) for g in grads)
    actor = maddpg.policy("pursuer")
    assert set(actor.in_keys) == {("pursuer", "pixels"), ("pursuer", "observation")}
    td = batch()
    before = actor(td.clone())["pursuer", "action"]
    other = td.clone()
    other["state"] = torch.rand(4, 5)
    other["evader", "action"] = -other["evader", "action"]
    other["evader", "observation"] = torch.rand(4, 5)
    assert torch.equal(actor(other)["pursuer", "action"], before)


def test_mlp_actors_read_the_observation_alone():
    assert set(learner(encoder="mlp").policy("evader").in_keys) == {("evader", "observation")}


def test_noise_explores_while_collecting_anneals_and_is_off_in_the_policy():
    maddpg = learner(sigma_init=0.5, sigma_end=0.1, noise_annealing_steps=100)
    td = batch()
    with set_exploration_type(ExplorationType.RANDOM):
        clean = maddpg.policy("pursuer")(td.clone())["pursuer", "action"]
        noisy = maddpg.exploration_policy("pursuer")(td.clone())["pursuer", "action"]
    assert not torch.allclose(clean, noisy) and bool((noisy.abs() <= 1).all())
    maddpg.observe_collection(50)
    assert abs(float(maddpg.noise["pursuer"].sigma) - 0.3) < 1e-5
    maddpg.observe_collection(500)
    assert abs(float(maddpg.noise["evader"].sigma) - 0.1) < 1e-6


@pytest.fixture(scope="module")
def config(smoke_config):
    """The quiet smoke preset for 2 epochs of a small maddpg, then the test's overrides."""
    return partial(
        smoke_config, "train.epochs=2", "algo=maddpg", "algo.encoder_channels=8", "algo.feature_dim=16", quiet=True
    )


@pytest.mark.slow  # a training
def test_evaluation_builds_the_actors_alone(tmp_path, config):
    trainer = run_training(config(), tmp_path)
    assert list(trainer.learners) == ["pursuer+evader"] and trainer.sides["pursuer"] is trainer.sides["evader"]
    sigma = float(trainer.sides["pursuer"].noise["pursuer"].sigma)
    assert sigma < 0.3  # annealed by the 128 env-steps collected
    env = make_env(batch_size=2, pool_size=2, resolution=64, n_vertices=20, n_reflex=5, split="test", max_steps=20)
    player = LearnedPlayer("evader", env.base_env.bank, env.base_env.config, checkpoint=str(tmp_path))
    assert not hasattr(player.learner, "losses") and not hasattr(player.learner, "noise")
    assert all(name.startswith("actors.") for name in player.learner.state_dict())
    assert not {"state", ("pursuer", "observation"), ("pursuer", "action")} & set(player.in_keys)


@pytest.mark.slow  # an app in a subprocess
def test_maddpg_with_one_learned_side_says_it_trains_both(tmp_path, run_cli):
    out = run_cli(
        "pebs-train", "experiment=smoke", "algo=maddpg", "pursuer=rls", f"hydra.run.dir={tmp_path}", cwd=tmp_path
    )
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        "error: algorithm 'maddpg' trains both players; set pursuer=learned and evader=learned, both with maddpg."
    )
