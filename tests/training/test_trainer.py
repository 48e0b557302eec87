"""A few epochs of the smoke preset: logs, checkpoints, resume round trip, learned players."""

import csv
import json

import numpy as np
import pytest
import torch
from training_helpers import assert_same_training_state

from pebs.baselines.learned import LearnedPlayer
from pebs.baselines.steering import GeodesicSteering
from pebs.checkpoints import load_learner_state
from pebs.envs.pursuit_evasion import make_env
from pebs.losses.base import EnvInfo, make_learner
from pebs.players import side_algorithm_config
from pebs.training import Trainer, run_training
from pebs.training.curriculum import stage_reflex


@pytest.fixture(scope="module")
def trained(tmp_path_factory, smoke_config):
    run_dir = tmp_path_factory.mktemp("smoke")
    cfg = smoke_config("train.epochs=4")
    trainer = run_training(cfg, run_dir)
    return cfg, run_dir, trainer


@pytest.mark.slow  # a training
def test_smoke_run_writes_logs_checkpoints_progress_and_plots(trained):
    cfg, run_dir, trainer = trained
    assert trainer.epoch == 4 and trainer.env_steps == 4 * cfg.train.frames_per_epoch
    progress = json.loads((run_dir / "progress.json").read_text())
    assert progress["epoch"] == 4 and progress["env_steps"] == trainer.env_steps
    assert progress["updates"] == {"pursuer": 8, "evader": 8}  # min_buffer is reached by the first epoch
    checkpoints = sorted(p.name for p in (run_dir / "checkpoints").iterdir() if not p.name.startswith("."))
    assert len(checkpoints) == 2 and checkpoints[-1].endswith("4")
    scalars = run_dir / "logs" / "sac_pebs" / "scalars"
    rows = list(csv.reader(open(scalars / "pursuer" / "belief_iou.csv")))
    assert len(rows) == 4 and all(0.0 <= float(r[1]) <= 1.0 for r in rows)  # one row per epoch
    assert (scalars / "eval" / "success_rate.csv").exists()
    assert (scalars / "pursuer" / "average_return.csv").exists()
    for picture in ("learning_curves.png", "belief_pursuer.png", "belief_evader.png"):
        assert (run_dir / picture).stat().st_size > 5_000


def test_curriculum_stages(smoke_config):
    cfg = smoke_config()
    assert [stage_reflex(cfg, e) for e in (0, 2, 3, 5, 6, 60)] == [5, 5, 10, 10, 15, 20]
    paper = smoke_config("train.curriculum_every=200")
    assert [stage_reflex(paper, e) for e in (0, 199, 200, 400, 600, 10_000)] == [5, 5, 10, 15, 20, 20]


@pytest.mark.slow  # a training
def test_resume_restores_parameters_optimisers_and_counters(trained, smoke_config):
    cfg, run_dir, trainer = trained
    fresh = Trainer(smoke_config("train.epochs=4"), run_dir)
    assert fresh.resume()
    assert (fresh.epoch, fresh.env_steps, fresh.updates) == (trainer.epoch, trainer.env_steps, trainer.updates)
    assert fresh.env.base_env.pool_reflex == trainer.env.base_env.pool_reflex
    assert fresh.history == trainer.history
    assert_same_training_state(trainer, fresh)
    fresh.close()
    # and it carries on from there
    more = run_training(smoke_config("train.epochs=6", "resume=true"), run_dir)
    assert more.epoch == 6 and more.env_steps == 6 * cfg.train.frames_per_epoch


def test_resume_without_checkpoint_says_so(tmp_path, smoke_config):
    with pytest.raises(FileNotFoundError, match="start_fresh_if_missing"):
        run_training(smoke_config("resume=true"), tmp_path)


@pytest.mark.slow  # needs the module's training
def test_checkpoint_that_does_not_fit_is_a_clear_error(trained, smoke_config):
    _, run_dir, _ = trained
    cfg = smoke_config("algo.hidden=32")
    learner = make_learner(side_algorithm_config(cfg, "pursuer"), ("pursuer",), EnvInfo(64))
    with pytest.raises(ValueError, match="does not fit the sac_pebs networks of the pursuer: .* has shape"):
        load_learner_state(learner, run_dir, "pursuer")


@pytest.mark.slow  # a training, then pebs-eval in a subprocess
def test_learned_players_load_into_pebs_eval(trained, tmp_path, run_cli):
    _, run_dir, _ = trained
    for side, other in (("pursuer", "evader=static"), ("evader", "pursuer=random")):
        out = run_cli(
            "pebs-eval",
            f"{side}=learned",
            f"{side}.checkpoint={run_dir}",
            other,
            "eval.episodes=3",
            "env.pool_size=3",
            "eval.progress=false",
            f"hydra.run.dir={tmp_path / side}",
        )
        assert out.returncode == 0, out.stderr
        assert f"note: env.resolution=64, from the {side} checkpoint" in out.stdout  # the user did not say
        result = json.loads((tmp_path / side / "eval.json").read_text())
        assert result["episodes"] == 3 and result[side] == "learned"
        step = result["players"][side]["step"]
        assert step in (4, 6)  # the resume test may have carried the run on to epoch 6
        assert result["players"][side]["label"] == f"sac_pebs@{run_dir} (epoch {step})"
        assert 0.0 <= result[f"{side}_belief_iou"] <= 1.0


@pytest.mark.slow  # a training, then pebs-eval in a subprocess
def test_sampling_learned_player_repeats_per_eval_seed(trained, tmp_path, run_cli):
    _, run_dir, _ = trained
    details = []
    for k in range(2):  # the default samples the policy; the seed fixes the samples
        out = run_cli(
            "pebs-eval",
            "pursuer=learned",
            f"pursuer.checkpoint={run_dir}",
            "evader=random",
            "env.resolution=64",
            "eval.episodes=4",
            "env.pool_size=4",
            "eval.progress=false",
            "eval.seed=3",
            f"hydra.run.dir={tmp_path / str(k)}",
        )
        assert out.returncode == 0, out.stderr
        result = json.loads((tmp_path / str(k) / "eval.json").read_text())
        assert result["config"]["pursuer"]["deterministic"] is False
        details.append((result["episodes_detail"], result["pursuer_belief_iou"]))
    assert details[0] == details[1]


def collect_and_store(trainer):
    """One epoch collected by the trainer's own collector and stored; returns the batch [B, T]."""
    collector = trainer.make_collector()
    with torch.no_grad():
        data = next(iter(collector))
    collector.shutdown()
    trainer.store(data)
    return data


@pytest.mark.slow  # collects and stores
def test_expert_share_mixes_scripted_opponents_into_collection(tmp_path, smoke_config):
    cfg = smoke_config("train.expert_share=0.25", "env.action_repeat=2")
    trainer = Trainer(cfg, tmp_path)
    games = trainer.expert_games
    assert games["pursuer"].tolist() == [True, True] + [False] * 6  # vs the expert (rash) evader
    assert games["evader"].tolist() == [False, False, True, True] + [False] * 4  # vs the RLS pursuer
    data = collect_and_store(trainer)
    # a learner stores only the transitions its own policy played: 6 of 8 rows each
    rows = data.shape[1]
    assert len(trainer.buffers["pursuer"]) == len(trainer.buffers["evader"]) == 6 * rows
    # the rash evader freezes while hidden: in the pursuer's expert games the evader's target
    # is its own position whenever it is not seen
    evader_obs = data["evader", "observation"][:2]
    hidden = evader_obs[..., 2] == 0
    assert hidden.any()
    assert torch.allclose(data["evader", "action"][:2][hidden], evader_obs[hidden][:, :2] * 2 - 1, atol=1e-5)
    trainer.close()


def test_expert_share_too_large_is_a_clear_error(tmp_path, smoke_config):
    with pytest.raises(ValueError, match=r"train.expert_share=0.75 must give 1 to 4 of the 8 sub-envs"):
        Trainer(smoke_config("train.expert_share=0.75"), tmp_path)


def test_an_expert_share_that_fills_the_batch_says_so(tmp_path, capsys, smoke_config):
    """Two blocks of 4 in 8 sub-envs leave no self-play game: allowed, with a note naming the share."""
    trainer = Trainer(smoke_config("train.expert_share=0.5"), tmp_path)
    assert sum(rows.sum() for rows in trainer.expert_games.values()) == 8
    note = capsys.readouterr().out
    assert "train.expert_share=0.5 gives all 8 sub-envs to the expert blocks" in note
    assert "a share of at most 0.375 keeps some" in note  # 3 of 8 per block: 2 self-play sub-envs
    trainer.close()
    Trainer(smoke_config("train.expert_share=0.25"), tmp_path / "quarter").close()
    assert "expert blocks" not in capsys.readouterr().out


@pytest.mark.slow  # collects and stores
@pytest.mark.parametrize("demonstration_games", [True, False])
def test_a_cloning_learner_against_a_fixed_opponent_gets_its_experts_games(tmp_path, smoke_config, demonstration_games):
    """The two-step schedule's stage 2 (a pursuer against a frozen evader) and any scripted
    opponent: its expert only ever played a learning opponent, so without these games the
    pursuer would have no demonstrations at all."""
    cfg = smoke_config(
        "evader=static",
        "train.expert_share=0.25",
        "algo.imitation_weight=1.0",
        f"train.demonstration_games={str(demonstration_games).lower()}",
    )
    trainer = Trainer(cfg, tmp_path)
    assert trainer.expert_games["pursuer"].tolist() == [True, True] + [False] * 6  # vs the rash evader
    data = collect_and_store(trainer)
    flags = trainer.buffers["pursuer"][:]["pursuer", "expert"].reshape(8, data.shape[1])
    if demonstration_games:  # RLS plays the pursuer against the static evader in rows 2-3
        assert trainer.expert_games["evader"].tolist() == [False, False, True, True] + [False] * 4
        assert flags[2:4].all() and not flags[:2].any() and not flags[4:].any()
    else:
        assert "evader" not in trainer.expert_games and not flags.any()
    trainer.close()


@pytest.mark.slow  # needs the module's training
def test_learned_player_holds_its_target_for_the_trained_decision_interval(trained):
    _, run_dir, _ = trained
    env = make_env(batch_size=4, pool_size=2, resolution=64, n_reflex=5)
    player = LearnedPlayer(
        "pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(run_dir), deterministic=False, action_repeat=3
    )
    td = env.reset()
    actions = []
    for t in range(5):
        td["is_init"] = torch.tensor([t == 0 or (t == 4 and b == 0) for b in range(4)]).unsqueeze(-1)
        actions.append(player(td)[("pursuer", "action")].clone())
    assert torch.equal(actions[0], actions[1]) and torch.equal(actions[0], actions[2])  # held 3 moves
    assert not torch.equal(actions[3], actions[0])  # a new (sampled) decision
    assert torch.equal(actions[4][1:], actions[3][1:])  # still held
    assert not torch.equal(actions[4][0], actions[3][0])  # a new episode decides at once


def pursuer_of_a_saved_run(cfg, tmp_path, **player_settings):
    """The LearnedPlayer pursuer of a fresh run of ``cfg`` saved once, untrained."""
    trainer = Trainer(cfg, tmp_path)
    checkpoint = trainer.save()
    trainer.close()
    env = make_env(batch_size=2, pool_size=2, resolution=64, n_reflex=5)
    return LearnedPlayer(
        "pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(checkpoint), **player_settings
    )


@pytest.mark.parametrize("play_every, override, expected", [(None, None, 3), (1, None, 1), (1, 2, 2)])
def test_a_checkpoint_plays_at_its_runs_play_interval(tmp_path, smoke_config, play_every, override, expected):
    """Trained every 3 moves: it plays every 3 unless the run set train.play_action_repeat
    (saved in the checkpoint); the player's own action_repeat overrides both."""
    overrides = ["env.action_repeat=3"] + ([f"train.play_action_repeat={play_every}"] if play_every else [])
    player = pursuer_of_a_saved_run(smoke_config(*overrides), tmp_path, action_repeat=override)
    assert player.trained_action_repeat == 3 and player.action_repeat == expected


@pytest.mark.parametrize(
    "play_steering, override, expected",
    [(None, None, "straight"), ("geodesic", None, "geodesic"), ("geodesic", "straight", "straight")],
)
def test_a_checkpoint_plays_its_target_points_as_its_run_says(
    tmp_path, smoke_config, play_steering, override, expected
):
    """train.play_steering is saved in the checkpoint; the player's own steering overrides it."""
    overrides = [f"train.play_steering={play_steering}"] if play_steering else []
    player = pursuer_of_a_saved_run(smoke_config(*overrides), tmp_path, steering=override)
    assert player.steering == expected and (player._steer is not None) == (expected == "geodesic")


@pytest.mark.slow  # an evaluation
def test_the_evaluation_during_training_plays_the_run_s_steering(tmp_path, smoke_config):
    trainer = Trainer(smoke_config("train.play_steering=geodesic", "train.eval_episodes=4"), tmp_path)
    result = trainer.evaluate()
    steered = trainer._eval_players["pursuer"]  # played as pebs-eval plays a checkpoint of the run
    trainer.close()
    assert isinstance(steered, LearnedPlayer) and steered.steering == "geodesic"
    assert isinstance(steered._steer, GeodesicSteering) and 0.0 <= result["eval/success_rate"] <= 1.0


def test_an_unknown_play_steering_is_a_clear_error(tmp_path, smoke_config):
    with pytest.raises(ValueError, match=r"train.play_steering='sideways' is not a steering; use straight or geodesic"):
        Trainer(smoke_config("train.play_steering=sideways"), tmp_path)


def test_a_play_interval_below_one_is_a_clear_error(tmp_path, smoke_config):
    with pytest.raises(ValueError, match=r"train.play_action_repeat=0 must be at least 1 \(moves per decision\)"):
        Trainer(smoke_config("train.play_action_repeat=0"), tmp_path)


@pytest.mark.slow  # collects, stores and updates
def test_imitation_stores_flagged_expert_transitions_and_fits_them(tmp_path, smoke_config):
    cfg = smoke_config("train.expert_share=0.25", "algo.imitation_weight=1.0")
    trainer = Trainer(cfg, tmp_path)
    data = collect_and_store(trainer)
    rows = data.shape[1]
    # with imitation a learner also keeps the transitions its expert played for it, flagged
    buffer = trainer.buffers["pursuer"]
    assert len(buffer) == 8 * rows
    flags = buffer[:]["pursuer", "expert"].reshape(8, rows)  # stored row-major, sub-env by sub-env
    assert flags[2:4].all() and not flags[:2].any() and not flags[4:].any()  # the RLS rows
    learner = trainer.learners["pursuer"]
    demos = buffer[:][buffer[:]["pursuer", "expert"].reshape(-1)]
    from pebs.envs.transforms import BeliefImages

    batch = BeliefImages(trainer.bank, agents=("pursuer",))(demos.clone())
    losses = [learner.update(batch.clone())["pursuer/loss_imitation"] for _ in range(15)]
    assert losses[-1] < losses[0]  # the actor moves towards the expert's targets
    trainer.close()


@pytest.mark.slow  # collects and updates
def test_an_annealed_cloning_weight_falls_each_epoch_and_at_zero_updates_as_no_cloning(tmp_path, smoke_config):
    import copy

    cfg = smoke_config(
        "train.expert_share=0.25", "algo.imitation_weight=1.0", "train.epochs=4", "train.imitation_anneal_from=0.25"
    )
    trainer = Trainer(cfg, tmp_path)
    learner, collector = trainer.learners["pursuer"], trainer.make_collector()
    batches, scales = iter(collector), []
    for _ in range(cfg.train.epochs):
        trainer.run_epoch(batches)
        scales.append(learner.imitation_scale)
    collector.shutdown()
    assert scales == [1.0, 1.0, 0.5, 0.0]  # full weight up to epoch 1 of 0-3, none in the last
    # at scale 0 an update is the one of the same learner without cloning, to the bit
    batch = trainer.buffers["pursuer"].sample(16)
    assert batch["pursuer", "expert"].any()
    annealed, without = copy.deepcopy(learner), copy.deepcopy(learner)
    without.params.imitation_weight, without.imitation_scale = 0.0, 1.0
    for each in (annealed, without):
        torch.manual_seed(3)
        each.update(batch.clone())
    for (name, a), b in zip(annealed.state_dict().items(), without.state_dict().values()):
        assert torch.equal(a, b), name
    trainer.close()


def test_annealing_the_cloning_weight_of_no_cloning_learner_says_so(tmp_path, smoke_config):
    with pytest.raises(ValueError, match=r"train.imitation_anneal_from=0.5 anneals the cloning weight, and no learner"):
        Trainer(smoke_config("train.imitation_anneal_from=0.5"), tmp_path)


def test_expert_mix_plays_its_rows_and_labels_the_policys():
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModuleBase

    from pebs.training.experts import ExpertMix

    class Constant(TensorDictModuleBase):
        """Target point ``value`` in its active rows, ``-1`` (a corner) elsewhere."""

        in_keys, out_keys = [("pursuer", "observation")], [("pursuer", "action")]

        def __init__(self, value):
            super().__init__()
            self.value, self.active_rows = value, None

        def forward(self, td):
            rows = torch.ones(4, dtype=torch.bool) if self.active_rows is None else torch.from_numpy(self.active_rows)
            td.set(("pursuer", "action"), torch.where(rows.unsqueeze(-1), self.value, -1.0).expand(4, 2).clone())
            return td

    expert = Constant(0.5)
    mix = ExpertMix(
        "pursuer",
        Constant(-0.25),
        expert,
        rows=np.array([True, False, False, False]),
        label_rows=np.array([False, True, True, False]),
    )
    assert expert.active_rows.tolist() == [True, True, True, False]  # it computes where it plays or labels
    td = mix(TensorDict({("pursuer", "observation"): torch.zeros(4, 5)}, batch_size=[4]))
    assert td["pursuer", "action"][:, 0].tolist() == [0.5, -0.25, -0.25, -0.25]  # it plays only its rows
    assert td["pursuer", "expert_action"][:3, 0].tolist() == [0.5, 0.5, 0.5]  # and labels the policy's
    assert ("pursuer", "expert_action") in mix.out_keys


@pytest.mark.slow  # collects and stores
def test_expert_labels_flag_every_own_move_with_the_experts_action(tmp_path, smoke_config):
    """train.expert_labels (DAgger): the pursuer's own games are demonstrations too, labelled
    with what its expert (RLS in the smoke preset) would have played there."""
    cfg = smoke_config("train.expert_share=0.25", "algo.imitation_weight=1.0", "train.expert_labels=true")
    trainer = Trainer(cfg, tmp_path)
    data = collect_and_store(trainer)
    rows = data.shape[1]
    stored = trainer.buffers["pursuer"][:].reshape(8, rows)
    assert stored["pursuer", "expert"].all()  # its own games (0-1 vs rash, 4-7 self-play) and RLS's (2-3)
    played, labels = stored["pursuer", "action"], stored["pursuer", "expert_action"]
    assert torch.equal(labels[2:4], played[2:4])  # where RLS played, its label is what it played
    own = torch.cat([labels[:2], labels[4:]]), torch.cat([played[:2], played[4:]])
    assert not torch.allclose(*own) and own[0].abs().max() <= 1  # elsewhere what it would have played
    # the evader learner clones too (the same algo config): rash labels its own moves
    assert trainer.label_rows["evader"].tolist() == [False, False] + [True] * 6
    assert trainer.buffers["evader"][:]["evader", "expert"].all()
    trainer.close()


def test_expert_labels_without_a_cloning_learner_is_a_clear_error(tmp_path, smoke_config):
    with pytest.raises(ValueError, match=r"train.expert_labels=true labels the states of a cloning learner"):
        Trainer(smoke_config("train.expert_labels=true", "algo.imitation_weight=0"), tmp_path)


@pytest.mark.parametrize("into_belief", [True, False])
def test_imitation_gradient_reaches_the_encoder_only_when_asked(into_belief):
    from pebs.losses.sac_pebs import SACPEBSLearner

    torch.manual_seed(0)
    learner = SACPEBSLearner(("pursuer",), EnvInfo(64), imitation_weight=1.0, imitation_into_belief=into_belief)
    env = make_env(batch_size=6, pool_size=2, resolution=64, n_reflex=5)
    batch = env.reset()
    batch["pursuer", "action"] = torch.rand(6, 2) * 2 - 1
    batch["pursuer", "expert"] = torch.tensor([True, False, True, True, False, False]).unsqueeze(-1)
    learner.belief(batch)
    learner._stop_gradient(batch)
    learner.imitation_loss(batch).backward()
    encoder_grads = [p.grad for p in learner.encoder.parameters()]
    actor_grads = [p.grad for p in learner.actor.parameters()]
    assert all(g is not None and g.abs().sum() > 0 for g in actor_grads)
    if into_belief:  # every encoder weight gets a cloning gradient
        assert all(g is not None and g.abs().sum() > 0 for g in encoder_grads)
    else:  # the belief stays the image loss's alone
        assert all(g is None for g in encoder_grads)


def test_imitation_loss_is_the_mean_log_likelihood_over_the_expert_rows_alone():
    from pebs.losses.sac_pebs import SACPEBSLearner

    torch.manual_seed(0)
    learner = SACPEBSLearner(("pursuer",), EnvInfo(64), imitation_weight=1.0)
    env = make_env(batch_size=6, pool_size=2, resolution=64, n_reflex=5)
    batch = env.reset()
    batch["pursuer", "action"] = torch.rand(6, 2) * 2 - 1
    flags = torch.tensor([True, False, True, True, False, False])
    batch["pursuer", "expert"] = flags.unsqueeze(-1)
    learner.encode(batch)
    loss = learner.imitation_loss(batch)
    # the reference: the actor's log-density on the flagged rows only
    rows = batch[flags]
    dist = learner.actor.get_dist(rows.set(("pursuer", "belief_sg"), rows["pursuer", "belief"]))
    expected = -dist.log_prob(rows["pursuer", "action"].clamp(-1 + 1e-3, 1 - 1e-3)).mean()
    torch.testing.assert_close(loss, expected)
    batch["pursuer", "expert"] = torch.zeros(6, 1, dtype=torch.bool)  # no demonstration: no loss
    assert float(learner.imitation_loss(batch).detach()) == 0.0


@pytest.mark.slow  # torch.compile
def test_a_compiled_update_equals_the_eager_one():
    """train.compile=true (compile_updates: torch.compile of the belief encoder in updates)
    changes the speed, not the numbers: the same batch gives the same losses and parameters."""
    from pebs.envs.transforms import BeliefImages
    from pebs.losses.sac_pebs import SACPEBSLearner

    env = make_env(batch_size=8, pool_size=2, resolution=32, n_vertices=16, n_reflex=3)
    td = env.reset()
    for agent in ("pursuer", "evader"):
        td[agent, "action"] = torch.rand(8, 2) * 2 - 1
    batch = env.step(td)
    batch["pursuer", "expert"] = torch.tensor([True, False] * 4).unsqueeze(-1)
    batch = BeliefImages(env.bank, agents=("pursuer",))(
        batch.exclude(("pursuer", "pixels"), ("next", "pursuer", "pixels"))
    )
    learners = []
    for compiled in (False, True):
        torch.manual_seed(0)
        learner = SACPEBSLearner(("pursuer",), EnvInfo(32), imitation_weight=1.0, encoder_channels=8, hidden=32)
        if compiled:
            assert learner.compile_updates()
        learners.append(learner)
    # one checkpoint format: a run trained either way (or before train.compile existed) loads
    assert list(learners[0].state_dict()) == list(learners[1].state_dict())
    assert not any(key.startswith("_update_encoder") for key in learners[0].state_dict())
    metrics = []
    for learner in learners:
        torch.manual_seed(1)  # the SAC loss samples actions
        metrics.append([learner.update(batch.clone()) for _ in range(2)])
    for eager, compiled in zip(*metrics):
        for key in eager:
            assert compiled[key] == pytest.approx(eager[key], rel=1e-4, abs=1e-5), key
    for (name, a), b in zip(learners[0].named_parameters(), learners[1].parameters()):
        layer = name.split(".conv.")[1].split(".")[0] if ".conv." in name else None
        if layer is not None and int(layer) % 3 == 0 and name.endswith(".bias"):  # conv, norm, relu, conv, ...
            # a conv bias just before an instance norm has no effect and a zero gradient up to
            # float noise, which Adam scales to a full step: its value is that noise's sign
            continue
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=name)
