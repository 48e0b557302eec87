"""sac_pebs_rnn: the PEBS belief into a GRU before the policy. Through the trainer: the belief
and cloning losses in its updates, a GRU state zero at every is_init and carried elsewhere.
Its gradients: the SAC losses train the GRU and not the belief, the cloning loss reaches the
belief through the GRU. Replay memory equal to the memory it acted with; what an export keeps;
the note of a player asked to decide at another interval than it was trained at. (Its export
round trip is tests/test_export.py's, which runs every registered algorithm.)"""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from training_helpers import got_gradient, small_test_env

from pebs.baselines.learned import LearnedPlayer
from pebs.losses.base import EnvInfo, algorithm_config, make_learner
from pebs.losses.sac_recurrent import SLICE_END_KEY
from pebs.training import Trainer, run_training

AGENT = "pursuer"
PARAMS = {"encoder_channels": 8, "belief_dim": 16, "n_points": 8, "rnn_hidden": 16, "sequence_length": 6, "burn_in": 2}
SMALL = ["algo=sac_pebs_rnn", *(f"algo.{k}={v}" for k, v in PARAMS.items())]


def learner(**params):
    cfg = algorithm_config("sac_pebs_rnn", overrides={**PARAMS, "hidden": 32, **params})
    torch.manual_seed(0)
    return make_learner(cfg, (AGENT,), EnvInfo(resolution=64, max_steps=20))


@pytest.fixture(scope="module")
def trained(smoke_config, tmp_path_factory):
    """A trainer after 3 epochs of collection and updates (24 steps: episodes of at most 20),
    with the experts in a quarter of the games and cloning on; the data and update scalars."""
    cfg = smoke_config(*SMALL, "train.expert_share=0.25", "algo.imitation_weight=1", quiet=True)
    trainer = Trainer(cfg, tmp_path_factory.mktemp("pebs_rnn"))
    collector = trainer.make_collector()
    batches = iter(collector)
    data, updates = [], []
    for _ in range(3):
        with torch.no_grad():
            batch = next(batches)
        trainer.store(batch)
        updates += trainer.update_learners()
        data.append(batch)
    collector.shutdown()
    yield trainer, torch.cat(data, dim=1), updates
    trainer.close()


@pytest.mark.slow  # a training
def test_its_updates_train_the_belief_and_clone_the_experts(trained):
    trainer, _, updates = trained
    assert trainer.updates == {"pursuer": 6, "evader": 6}  # 2 an epoch (the first fills min_buffer)
    for agent in ("pursuer", "evader"):
        for metric in ("belief_loss", "belief_iou", "loss_imitation", "loss_qvalue", "loss_actor"):
            values = torch.tensor([u[f"{agent}/{metric}"] for u in updates if f"{agent}/{metric}" in u])
            assert len(values) == 6 and bool(torch.isfinite(values).all()), (agent, metric)
        assert sorted(trainer.learners[agent].optimizers) == ["actor", "alpha", "belief", "critic", "memory"]


@pytest.mark.slow  # a training
def test_the_gru_state_is_zero_at_every_is_init_and_carried_elsewhere(trained):
    _, data, _ = trained
    first = data["is_init"].squeeze(-1)
    assert first.sum() > first.shape[0]  # episodes restarted by partial resets too, not only the first
    for agent in ("pursuer", "evader"):
        state = data[agent, "recurrent_state"]
        assert torch.equal(state[first], torch.zeros_like(state[first]))
        assert bool((state[~first].abs().sum((-1, -2)) > 0).all())
        nxt = data["next", agent, "recurrent_state"]  # a step starts from the state the previous one wrote
        assert torch.equal(state[:, 1:][~first[:, 1:]], nxt[:, :-1][~first[:, 1:]])


def test_acting_from_a_stale_state_at_is_init_is_acting_from_zero():
    policy = learner().policy(AGENT)
    g = torch.Generator().manual_seed(1)
    td = TensorDict(
        {
            (AGENT, "pixels"): torch.randint(0, 2, (3, 3, 64, 64), generator=g, dtype=torch.uint8),
            (AGENT, "observation"): torch.rand(3, 5, generator=g),
            "is_init": torch.ones(3, 1, dtype=torch.bool),
        },
        batch_size=[3],
    )
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        stale = policy(td.clone().set((AGENT, "recurrent_state"), torch.rand(3, 1, 16, generator=g)))
        zero = policy(td.clone().set((AGENT, "recurrent_state"), torch.zeros(3, 1, 16)))
        carried = policy(
            td.clone()
            .set((AGENT, "recurrent_state"), stale["next", AGENT, "recurrent_state"])
            .set("is_init", torch.zeros(3, 1, dtype=torch.bool))
        )
    assert torch.equal(stale[AGENT, "action"], zero[AGENT, "action"])
    assert torch.equal(stale["next", AGENT, "recurrent_state"], zero["next", AGENT, "recurrent_state"])
    assert not torch.allclose(carried[AGENT, "memory"], zero[AGENT, "memory"])  # a carried state is read


def _episode(n_steps, seed=0):
    """A fake episode of the pursuer's inputs ``[n_steps + 1]`` (images of 0/1, observations)."""
    g = torch.Generator().manual_seed(seed)
    pixels = torch.randint(0, 2, (n_steps + 1, 3, 64, 64), generator=g, dtype=torch.uint8)
    return pixels, torch.rand(n_steps + 1, 5, generator=g)


def _slices(pixels, observation, states=None, demonstrations=False):
    """Two slices (an episode's start, then mid-episode) of the steps ``[:-1]`` as a sampled batch."""
    n = pixels.shape[0] - 1
    half = n // 2
    g = torch.Generator().manual_seed(2)
    steps = TensorDict(
        {
            (AGENT, "pixels"): pixels[:-1],
            (AGENT, "observation"): observation[:-1],
            (AGENT, "action"): torch.rand(n, 2, generator=g) * 2 - 1,
            (AGENT, "recurrent_state"): torch.zeros(n, 1, 16) if states is None else states[:n],
            "is_init": torch.tensor([[k == 0] for k in range(n)]),
            SLICE_END_KEY: torch.tensor([[k in (half - 1, n - 1)] for k in range(n)]),
            ("next", AGENT, "pixels"): pixels[1:],
            ("next", AGENT, "observation"): observation[1:],
            ("next", AGENT, "reward"): torch.rand(n, 1, generator=g),
            ("next", AGENT, "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", AGENT, "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        batch_size=[n],
    )
    if demonstrations:
        steps[AGENT, "expert"] = torch.arange(n) % 2 == 0
        steps[AGENT, "expert_action"] = torch.rand(n, 2, generator=g) * 2 - 1
    return steps


def test_the_replay_memory_is_the_memory_it_acted_with():
    rnn = learner()
    pixels, observation = _episode(10)
    memories, states, state = [], [], torch.zeros(1, 1, 16)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        policy = rnn.policy(AGENT)
        for t in range(pixels.shape[0]):
            td = policy(
                TensorDict(
                    {
                        (AGENT, "pixels"): pixels[t : t + 1],
                        (AGENT, "observation"): observation[t : t + 1],
                        (AGENT, "recurrent_state"): state,
                        "is_init": torch.tensor([[t == 0]]),
                    },
                    [1],
                )
            )
            states.append(state[0])
            memories.append(td[AGENT, "memory"][0])
            state = td["next", AGENT, "recurrent_state"]
        memory = torch.stack(memories)
        train = rnn.prepare(_slices(pixels, observation, torch.stack(states)))
    # the first slice (steps 0-4) trains on every step, the second (5-9) after its burn-in of 2
    trained = torch.tensor([0, 1, 2, 3, 4, 7, 8, 9])
    torch.testing.assert_close(train[AGENT, "memory"], memory[trained], rtol=0, atol=1e-5)
    torch.testing.assert_close(train["next", AGENT, "memory"], memory[trained + 1], rtol=0, atol=1e-5)


def _gradients(rnn, loss_of):
    """Whether the belief encoder and the GRU get a gradient from ``loss_of(prepared batch)``."""
    pixels, observation = _episode(10)
    rnn.zero_grad(set_to_none=True)
    loss_of(rnn.prepare(_slices(pixels, observation, demonstrations=True))).backward()
    return got_gradient(rnn.encoder), got_gradient(rnn.gru)


def test_the_sac_losses_train_the_gru_and_not_the_belief():
    def sac(batch):
        losses = rnn.sac(batch)
        return losses["loss_actor"] + losses["loss_qvalue"]

    rnn = learner()
    assert _gradients(rnn, sac) == (False, True)
    assert _gradients(rnn, lambda batch: rnn.auxiliary_loss(batch)[0]) == (True, False)  # the belief loss
    rnn = learner(rl_into_belief=True)  # the GRU reads the belief with its graph
    assert _gradients(rnn, sac) == (True, True)


def test_the_cloning_loss_reaches_the_belief_through_the_gru():
    rnn = learner(imitation_weight=1.0)
    assert _gradients(rnn, rnn.imitation_loss) == (True, True)
    rnn = learner(imitation_weight=1.0, imitation_into_belief=False)
    assert _gradients(rnn, rnn.imitation_loss) == (False, True)


def test_an_export_keeps_the_belief_decoder_and_gru_and_no_critic():
    rnn = learner()
    kept = set(rnn.acting_state_dict())
    for module in (rnn.belief, rnn.gru, rnn.actor):  # the decoder: the belief IoU and image of a played state
        names = {f"{name}.{key}" for name, m in rnn.named_children() if m is module for key in m.state_dict()}
        assert names and names <= kept
    assert not any("qvalue" in key for key in kept)


@pytest.fixture(scope="module")
def run(smoke_config, tmp_path_factory):
    directory = tmp_path_factory.mktemp("pebs_rnn_run") / "run"
    run_training(smoke_config(*SMALL, "train.epochs=2", quiet=True), directory)
    return directory


@pytest.mark.slow  # a training
def test_a_player_asked_for_another_interval_says_what_it_was_trained_at(run, capsys):
    env = small_test_env()
    bank, config = env.base_env.bank, env.base_env.config
    LearnedPlayer(AGENT, bank, config, checkpoint=str(run))
    assert "note:" not in capsys.readouterr().out  # at the interval it was trained at: nothing to say
    player = LearnedPlayer(AGENT, bank, config, checkpoint=str(run), action_repeat=3)
    assert player.action_repeat == 3 and player.trained_action_repeat == 1  # it plays as asked
    assert capsys.readouterr().out == (
        f"note: the sac_pebs_rnn pursuer of '{player.checkpoint}' was trained deciding every move and plays "
        f"deciding every 3 moves; its GRU memory steps once a decision, so it now steps at a cadence it never "
        f"learned (pursuer.action_repeat=1 plays it as trained).\n"
    )
