"""Every registered algorithm through the learner seam: a few smoke epochs, the resume round
trip, and pebs-eval loading it without ``algo=`` or ``env.resolution=``. A new algorithm is
tested by being registered."""

import json
from dataclasses import fields
from functools import partial
from pathlib import Path

import pytest
import torch
from training_helpers import assert_same_training_state, got_gradient, small_test_env

from pebs.baselines.learned import LearnedPlayer
from pebs.baselines.scripted import make_player
from pebs.checkpoints import learner_from_checkpoint
from pebs.cli.common import CONFIG_PATH
from pebs.evaluation import play_episodes
from pebs.losses import ALGORITHMS
from pebs.players import add_player_transforms
from pebs.training import Trainer, run_training


@pytest.fixture(scope="module")
def config(smoke_config):
    """The quiet smoke preset for 2 epochs, then the test's overrides."""
    return partial(smoke_config, "train.epochs=2", quiet=True)


def test_every_conf_algo_file_is_a_registered_algorithm():
    files = sorted(p.stem for p in (Path(CONFIG_PATH) / "algo").glob("*.yaml"))
    assert files == sorted(ALGORITHMS)


# small encoders keep the test fast; each applies to the algorithms that have the key
SMALL = {
    "encoder_channels": 8,
    "feature_dim": 16,
    "belief_dim": 16,
    "n_rays": 8,
    "n_samples": 8,
    "rnn_hidden": 16,
    "sequence_length": 8,
    "burn_in": 2,
}


def small(name):
    keys = {f.name for f in fields(ALGORITHMS[name].Params)}
    return [f"algo.{k}={v}" for k, v in SMALL.items() if k in keys]


@pytest.mark.slow  # a training
@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_algorithm_trains_resumes_and_loads_into_pebs_eval(name, tmp_path, config):
    run_dir = tmp_path / "run"
    overrides = [f"algo={name}", "train.expert_share=0.25", "algo.imitation_weight=1", *small(name)]
    trainer = run_training(config(*overrides), run_dir)
    # one learner per side, or one for both (maddpg); 2 epochs x 2 updates after the first fills the buffer
    keys = ["pursuer+evader"] if ALGORITHMS[name].owns_both_sides else ["pursuer", "evader"]
    assert trainer.epoch == 2 and trainer.updates == {key: 4 for key in keys}
    for agent in ("pursuer", "evader"):
        assert trainer.sides[agent].name == name
    history = trainer.history[-1]
    for agent in ("pursuer", "evader"):
        losses = [key for key in history if key.startswith(f"{agent}/loss_")]
        assert losses and all(torch.isfinite(torch.tensor(history[key])) for key in losses)
    # resume: parameters, optimiser states and counters survive the round trip
    fresh = Trainer(config(*overrides), run_dir)
    assert fresh.resume()
    assert (fresh.epoch, fresh.env_steps, fresh.updates) == (trainer.epoch, trainer.env_steps, trainer.updates)
    assert_same_training_state(trainer, fresh)
    fresh.close()
    # the learned player rebuilds it from the checkpoint alone (pebs-eval's path: no algo=; the
    # CLI's resolution from the checkpoint is tested in test_trainer) and plays
    env = small_test_env()
    player = LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(run_dir))
    assert player.learner.name == name and player.label == f"{name}@{run_dir} (epoch 2)"
    trained = trainer.sides["pursuer"].state_dict()
    for key, value in player.learner.state_dict().items():  # a player may build less (no critics)
        assert torch.equal(trained[key], value), key
    evader = make_player("evader", "rash", env.base_env.bank, env.base_env.config)
    add_player_transforms(env, player, evader)
    episodes, _ = play_episodes(env, player, evader, 2, seed=0, progress=False)
    assert len(episodes) == 2


@pytest.mark.slow  # a training
def test_a_mixture_policy_trains_and_its_checkpoint_plays_the_same_mixture(tmp_path, config):
    """algo.policy_components=3: both sides' policies are 3-component mixtures in training, in
    the checkpoint and in the player pebs-eval rebuilds from it (no algo= given)."""
    run_dir = tmp_path / "run"
    trainer = run_training(
        config(
            "algo=sac_pebs",
            "algo.policy_components=3",
            "train.expert_share=0.25",
            "algo.imitation_weight=1",
            *small("sac_pebs"),
        ),
        run_dir,
    )
    history = trainer.history[-1]
    assert all(torch.isfinite(torch.tensor(history[f"{a}/loss_imitation"])) for a in ("pursuer", "evader"))
    env = small_test_env()
    player = LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(run_dir))
    assert player.learner.params.policy_components == 3
    td = env.reset()
    player.learner.encode(td)
    with torch.no_grad():
        dist = player.learner.actor.get_dist(td)
    assert dist.weights.shape == (2, 3)
    evader = make_player("evader", "rash", env.base_env.bank, env.base_env.config)
    add_player_transforms(env, player, evader)
    episodes, _ = play_episodes(env, player, evader, 2, seed=0, progress=False)
    assert len(episodes) == 2


@pytest.mark.slow  # a training
def test_the_viewpoint_pursuer_stores_the_viewpoints_it_read_and_plays_with_them(tmp_path, config):
    """pursuer.algo=sac_pebs_viewpoints beside a sac_pebs evader: its replay buffer keeps the
    viewpoint inputs of each transition, root and next, as the env computed them from the
    stored compact state; the player rebuilt from the checkpoint appends the transform and plays."""
    from pebs.envs.observations import ViewpointInputs

    run_dir = tmp_path / "run"
    trainer = run_training(
        config(
            "algo=sac_pebs",
            "pursuer.algo=sac_pebs_viewpoints",
            "train.expert_share=0.25",
            "algo.imitation_weight=1",
            *small("sac_pebs"),
        ),
        run_dir,
    )
    assert (trainer.sides["pursuer"].name, trainer.sides["evader"].name) == ("sac_pebs_viewpoints", "sac_pebs")
    stored = trainer.buffers["pursuer"].storage[:64]
    assert ("evader", "viewpoints") not in stored.keys(True)
    fresh = ViewpointInputs(
        trainer.bank, trainer.cfg.env, n_viewpoints=8, decision_moves=trainer.env_info.action_repeat
    )
    for part in (stored, stored["next"]):
        written = part["pursuer", "viewpoints"]
        assert written.shape == (64, 8, 8) and bool((written[..., 7] == 1).any())
        again = fresh.fill(part.select("polygon_index", ("pursuer", "observation"), ("pursuer", "contaminated")))
        torch.testing.assert_close(again["pursuer", "viewpoints"], written, rtol=0, atol=0)
    env = small_test_env()
    player = LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(run_dir))
    assert [type(t).__name__ for t in player.env_transforms()] == ["ViewpointInputs"]
    evader = make_player("evader", "rash", env.base_env.bank, env.base_env.config)
    add_player_transforms(env, player, evader)
    episodes, _ = play_episodes(env, player, evader, 2, seed=0, progress=False)
    assert len(episodes) == 2


@pytest.mark.slow  # a training
def test_the_anchored_pursuer_with_round_memory_trains_and_plays_with_its_memory(tmp_path, config):
    """pursuer.algo=sac_pebs_viewpoint_anchors with round_memory: its env remembers the round
    (RoundMemory before ViewpointInputs), its buffer keeps 10 columns per viewpoint, and the
    player rebuilt from the checkpoint appends both transforms and plays."""
    run_dir = tmp_path / "run"
    trainer = run_training(
        config(
            "algo=sac_pebs",
            "pursuer.algo=sac_pebs_viewpoint_anchors",
            "+pursuer.params.round_memory=true",
            "train.expert_share=0.25",
            "algo.imitation_weight=1",
            *small("sac_pebs"),
        ),
        run_dir,
    )
    pursuer = trainer.sides["pursuer"]
    assert pursuer.name == "sac_pebs_viewpoint_anchors" and pursuer.params.round_memory
    stored = trainer.buffers["pursuer"].storage[:64]
    assert stored["pursuer", "viewpoints"].shape == (64, 8, 10)
    assert bool((stored["pursuer", "viewpoints"][..., 8] > 0).any())  # views of pixels the round never cleared
    env = small_test_env()
    player = LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(run_dir))
    assert [type(t).__name__ for t in player.env_transforms()] == ["RoundMemory", "ViewpointInputs"]
    evader = make_player("evader", "rash", env.base_env.bank, env.base_env.config)
    add_player_transforms(env, player, evader)
    episodes, _ = play_episodes(env, player, evader, 2, seed=0, progress=False)
    assert len(episodes) == 2


@pytest.mark.slow  # a training
def test_two_sides_train_two_algorithms_each_with_its_own_parameters(tmp_path, config):
    cfg = config(
        "pursuer.algo=sac_cnn", "evader.algo=sac_mlp_lidar", "+evader.params.n_rays=8", "+pursuer.params.feature_dim=16"
    )
    trainer = run_training(cfg, tmp_path)
    pursuer, evader = trainer.sides["pursuer"], trainer.sides["evader"]
    assert (pursuer.name, evader.name) == ("sac_cnn", "sac_mlp_lidar")
    assert pursuer.params.feature_dim == 16 and evader.params.n_rays == 8
    assert pursuer.params.hidden == evader.params.hidden == 64  # the preset's algo.hidden reaches both
    assert trainer.updates == {"pursuer": 4, "evader": 4}
    meta = json.loads(sorted((tmp_path / "checkpoints").glob("epoch*/manifest.json"))[-1].read_text())["metadata"]
    assert meta["players"]["evader"]["algo"]["n_rays"] == 8 and meta["env"]["resolution"] == 64
    assert meta["commit"] is None or len(meta["commit"]) >= 40


@pytest.mark.slow  # a training
def test_a_frozen_side_is_saved_with_the_run(tmp_path, config):
    first = run_training(config("algo=sac_mlp"), tmp_path / "first")
    second = run_training(
        config("algo=sac_mlp", f"evader.checkpoint={tmp_path / 'first'}", "evader.frozen=true"), tmp_path / "second"
    )
    assert sorted(second.learners) == ["pursuer"] and sorted(second.sides) == ["evader", "pursuer"]
    meta = json.loads(sorted((tmp_path / "second" / "checkpoints").glob("epoch*/manifest.json"))[-1].read_text())[
        "metadata"
    ]
    assert meta["players"]["evader"]["frozen"] is True and meta["agents"] == ["pursuer"]
    for (key, a), (_, b) in zip(
        first.sides["evader"].state_dict().items(), second.sides["evader"].state_dict().items()
    ):
        assert torch.equal(a, b), key


@pytest.mark.slow  # a training
@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_algorithm_trains_with_full_visibility(name, tmp_path, config):
    """Table I's learned rows train with env.full_visibility=true (the region is the revealed disk)."""
    trainer = Trainer(config(f"algo={name}", "env.full_visibility=true", *small(name)), tmp_path)
    collector = trainer.make_collector()
    data = next(iter(collector))
    collector.shutdown()
    assert bool(data["next", "pursuer", "observation"][..., 2].all())  # the opponent is always seen
    trainer.store(data)
    updates = trainer.update_learners()
    trainer.close()
    assert updates and all(torch.isfinite(torch.tensor(v)) for u in updates for v in u.values())


@pytest.mark.slow  # an app in a subprocess
def test_unknown_algorithm_on_a_side_lists_the_registered_ones(tmp_path, run_cli):
    out = run_cli("pebs-train", "experiment=smoke", "pursuer.algo=sac_foo", f"hydra.run.dir={tmp_path}", cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        f"error: unknown algorithm 'sac_foo'; registered algorithms: {', '.join(sorted(ALGORITHMS))}."
    )
    group = run_cli("pebs-train", "algo=sac_foo", f"hydra.run.dir={tmp_path}", cwd=tmp_path)
    assert group.returncode != 0 and "sac_mlp_lidar" in group.stderr and "Traceback" not in group.stderr


@pytest.mark.slow  # an app in a subprocess
def test_an_algorithm_on_a_scripted_side_is_an_error_naming_the_side(tmp_path, run_cli):
    out = run_cli(
        "pebs-train",
        "experiment=smoke",
        "pursuer=rls",
        "pursuer.algo=sac_cnn",
        f"hydra.run.dir={tmp_path}",
        cwd=tmp_path,
    )
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "pursuer.algo" in out.stderr


@pytest.mark.slow  # an app in a subprocess
def test_unknown_parameter_of_a_side_is_one_sentence(tmp_path, run_cli):
    out = run_cli(
        "pebs-train",
        "experiment=smoke",
        "pursuer.algo=sac_mlp",
        "+pursuer.params.n_rays=8",
        f"hydra.run.dir={tmp_path}",
        cwd=tmp_path,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.startswith("error: unknown parameter(s) n_rays for algorithm 'sac_mlp'; valid parameters: ")


@pytest.mark.slow  # a training
def test_checkpoints_bad_or_old_are_handled_through_the_cli(tmp_path, config, run_cli):
    trainer = run_training(config("algo=sac_mlp"), tmp_path / "run")
    manifest = sorted((tmp_path / "run" / "checkpoints").glob("epoch*/manifest.json"))[-1]
    # a resolution the user set that the checkpoint contradicts names both
    out = run_cli(
        "pebs-eval",
        "pursuer=learned",
        f"pursuer.checkpoint={tmp_path / 'run'}",
        "env.resolution=128",
        f"hydra.run.dir={tmp_path / 'eval0'}",
        cwd=tmp_path,
    )
    assert out.returncode == 2 and out.stderr.strip() == (
        f"error: env.resolution=128 but the pursuer checkpoint '{manifest.parent}' was trained at resolution 64; "
        "drop env.resolution or set it to 64."
    )
    # a checkpoint written before the learner seam (one algo for every side) still loads
    data = json.loads(manifest.read_text())
    new_format = data["metadata"]
    old = dict(
        data,
        metadata={
            "algo": new_format["players"]["pursuer"]["algo"],
            "resolution": 64,
            "agents": ["evader", "pursuer"],
            "epoch": 2,
            "env_steps": 128,
            "action_repeat": 1,
        },
    )
    manifest.write_text(json.dumps(old))
    learner, meta = learner_from_checkpoint(manifest.parent, "pursuer")
    assert learner.name == "sac_mlp" and meta["env"] == {"resolution": 64, "action_repeat": 1}
    for (key, a), (_, b) in zip(trainer.sides["pursuer"].state_dict().items(), learner.state_dict().items()):
        assert torch.equal(a, b), key
    manifest.write_text(json.dumps(data))
    # an algorithm that is not registered (nor importable) is one sentence naming it
    data["metadata"]["players"]["pursuer"]["algo"]["name"] = "sac_gone"
    data["metadata"]["players"]["pursuer"]["algo"]["_target_"] = "nowhere.Gone"
    manifest.write_text(json.dumps(data))
    out = run_cli(
        "pebs-eval",
        "pursuer=learned",
        f"pursuer.checkpoint={manifest.parent}",
        "eval.episodes=2",
        "env.pool_size=2",
        f"hydra.run.dir={tmp_path / 'eval'}",
        cwd=tmp_path,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.startswith("error: algorithm 'sac_gone': cannot import its class 'nowhere.Gone'")


def _one_step_batch():
    """One env step of six sub-envs, half of them flagged as the pursuer expert's."""
    from pebs.envs.pursuit_evasion import make_env

    torch.manual_seed(0)
    env = make_env(batch_size=6, pool_size=2, resolution=64, n_reflex=5)
    batch = env.reset()
    for agent in ("pursuer", "evader"):
        batch[agent, "action"] = torch.rand(6, 2) * 2 - 1
    batch = env.step(batch)
    batch["pursuer", "expert"] = torch.tensor([True, False, True, True, False, False]).unsqueeze(-1)
    return batch


def _small_learner(learner_class, **params):
    from pebs.losses.base import EnvInfo
    from pebs.losses.sac_pebs import SACPEBSLearner

    sizes = {"belief_dim": 16, "n_points": 8} if issubclass(learner_class, SACPEBSLearner) else {"feature_dim": 16}
    torch.manual_seed(0)
    return learner_class(
        ("pursuer",), EnvInfo(64), imitation_weight=1.0, encoder_channels=8, hidden=32, **sizes, **params
    )


def _gradients(learner_class, loss_of, **params):
    """Whether a learner's encoder and actor get a gradient from ``loss_of(learner, batch)``."""
    learner = _small_learner(learner_class, **params)
    loss_of(learner, learner.prepare(_one_step_batch())).backward()
    return got_gradient(learner.encoder), got_gradient(learner.actor)


def _actor_loss(learner, batch):
    return learner.sac(batch)["loss_actor"]


def _critic_loss(learner, batch):
    return learner.sac(batch)["loss_qvalue"]


def test_sac_cnn_trains_its_encoder_from_the_critic_and_the_cloning_not_the_actor():
    """The actor's loss reaches its encoder through the critic's input unless the loss reads the
    batch detached (ActorFromCriticSACLoss): with it, the features diverged (sac_cnn's docstring)."""
    from torchrl.objectives import SACLoss

    from pebs.losses.sac_baselines import SACCNNLearner

    def cloning(learner, batch):
        return learner.imitation_loss(batch)

    assert _gradients(SACCNNLearner, _actor_loss) == (False, True)
    assert _gradients(SACCNNLearner, _critic_loss) == (True, False)
    assert _gradients(SACCNNLearner, cloning) == (True, True)
    both = type("SACCNNActorIntoEncoder", (SACCNNLearner,), {"loss_class": SACLoss})
    assert _gradients(both, _actor_loss) == (True, True)  # what it trained with before


def test_sac_pebs_loss_is_sacloss_with_a_detached_belief_and_the_critics_alone_with_rl_into_belief():
    """PEBS's actor loss on the detached batch computes what SACLoss did (one update, bit for bit:
    the committed PEBS trainings stand); with rl_into_belief the critic's gradient reaches the
    belief encoder and the actor's does not, as its docs say."""
    from torchrl.objectives import SACLoss

    from pebs.losses.sac_pebs import SACPEBSLearner

    before = type("SACPEBSWithSACLoss", (SACPEBSLearner,), {"loss_class": SACLoss})
    states = []
    for learner_class in (SACPEBSLearner, before):
        learner = _small_learner(learner_class)
        torch.manual_seed(1)
        learner.update(_one_step_batch())
        states.append(learner.state_dict())
    assert states[0].keys() == states[1].keys()
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0] if torch.is_tensor(states[0][k]))

    assert _gradients(SACPEBSLearner, _actor_loss, rl_into_belief=True) == (False, True)
    assert _gradients(SACPEBSLearner, _critic_loss, rl_into_belief=True) == (True, False)
    assert _gradients(SACPEBSLearner, _actor_loss) == (False, True)
    assert _gradients(SACPEBSLearner, _critic_loss) == (False, False)  # the belief detached: its loss alone


def test_each_sac_learner_declares_its_loss():
    from torchrl.objectives import SACLoss

    from pebs.losses.sac import ActorFromCriticSACLoss

    declared = {name: ALGORITHMS[name].loss_class for name in ALGORITHMS if hasattr(ALGORITHMS[name], "loss_class")}
    assert declared == {
        "sac_mlp": SACLoss,
        "sac_mlp_lidar": SACLoss,
        "sac_mlp_sampling": SACLoss,
        "sac_cnn": ActorFromCriticSACLoss,
        "sac_pebs": ActorFromCriticSACLoss,
        "sac_pebs_viewpoints": ActorFromCriticSACLoss,  # sac_pebs's, with more inputs
        "sac_pebs_viewpoint_anchors": ActorFromCriticSACLoss,  # and a policy anchored on them
        "sac_cnn_rnn": SACLoss,  # the recurrent learners: every SAC loss trains the memory
        "sac_pebs_rnn": SACLoss,
    }
