"""sac_cnn_rnn: slices within one episode, a hidden state that resets at is_init in collection
and in pebs-eval, memory of the past (not of the future), and replay memory equal to the
memory the policy acted with."""

from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from training_helpers import small_test_env

from pebs.baselines.learned import LearnedPlayer
from pebs.baselines.scripted import make_player
from pebs.evaluation import play_episodes
from pebs.losses.base import EnvInfo, algorithm_config, make_learner
from pebs.losses.sac_recurrent import SLICE_END_KEY, TRAJECTORY_KEY
from pebs.players import add_player_transforms
from pebs.training import Trainer, run_training

SMALL = [
    "algo=sac_cnn_rnn",
    "algo.encoder_channels=8",
    "algo.feature_dim=16",
    "algo.rnn_hidden=16",
    "algo.sequence_length=6",
    "algo.burn_in=2",
]


@pytest.fixture(scope="module")
def config(smoke_config):
    """The quiet smoke preset with a small sac_cnn_rnn, then the test's overrides."""
    return partial(smoke_config, *SMALL, quiet=True)


def learner(**params):
    cfg = algorithm_config(
        "sac_cnn_rnn",
        overrides={
            "encoder_channels": 8,
            "feature_dim": 16,
            "rnn_hidden": 16,
            "hidden": 32,
            "sequence_length": 6,
            "burn_in": 2,
            **params,
        },
    )
    torch.manual_seed(0)
    return make_learner(cfg, ("pursuer",), EnvInfo(resolution=64, max_steps=20))


@pytest.fixture(scope="module")
def collected(tmp_path_factory, config):
    """A trainer after 4 epochs of collection (partial resets every ~20 steps), and the data."""
    trainer = Trainer(config(), tmp_path_factory.mktemp("rnn"))
    collector = trainer.make_collector()
    batches = iter(collector)
    data = []
    for _ in range(4):
        with torch.no_grad():
            batch = next(batches)
        trainer.store(batch)
        data.append(batch)
    collector.shutdown()
    yield trainer, torch.cat(data, dim=1)
    trainer.close()


@pytest.mark.slow  # collects 4 epochs
def test_hidden_state_is_zero_at_every_is_init_in_collection(collected):
    _, data = collected
    first = data["is_init"].squeeze(-1)
    assert first.sum() > first.shape[0]  # episodes restarted by partial resets too, not only the first
    for agent in ("pursuer", "evader"):
        state = data[agent, "recurrent_state"]
        assert torch.equal(state[first], torch.zeros_like(state[first]))
        assert bool((state[~first].abs().sum((-1, -2)) > 0).all())  # carried everywhere else
        # the state a step starts from is the one the previous step wrote
        nxt = data["next", agent, "recurrent_state"]
        assert torch.equal(state[:, 1:][~first[:, 1:]], nxt[:, :-1][~first[:, 1:]])


@pytest.mark.slow  # collects 4 epochs
def test_sampled_slices_never_span_two_episodes(collected):
    trainer, _ = collected
    buffer, agent_learner = trainer.buffers["pursuer"], trainer.learners["pursuer"]
    for _ in range(20):
        batch = buffer.sample(agent_learner.replay_batch_size(48))
        ends = batch.get(SLICE_END_KEY).reshape(-1)
        assert bool(ends[-1])
        starts = torch.cat([torch.ones(1, dtype=torch.bool), ends[:-1]])
        slice_of = starts.long().cumsum(0) - 1
        ids = batch.get(TRAJECTORY_KEY).reshape(-1)
        done = batch["next", "pursuer", "done"].reshape(-1)
        first = batch["is_init"].reshape(-1)
        for k in range(int(slice_of.max()) + 1):
            rows = slice_of == k
            assert len(set(ids[rows].tolist())) == 1  # one trajectory
            assert not bool(first[rows][1:].any())  # an episode starts only at a slice's first step
            assert not bool(done[rows][:-1].any())  # and ends only at its last
            assert int(rows.sum()) <= 6


def _trajectory(n_steps, seed=0):
    """A fake episode of the pursuer's inputs ``[n_steps]`` (images of 0/1, observations)."""
    g = torch.Generator().manual_seed(seed)
    pixels = torch.randint(0, 2, (n_steps + 1, 3, 64, 64), generator=g, dtype=torch.uint8)
    observation = torch.rand(n_steps + 1, 5, generator=g)
    return pixels, observation


def _act(policy, pixels, observation, agent="pursuer"):
    """Step the acting policy through a sequence from an episode start: actions, memories, states."""
    state = torch.zeros(1, 1, 16)
    actions, memories, states = [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for t in range(pixels.shape[0]):
            td = TensorDict(
                {
                    (agent, "pixels"): pixels[t : t + 1],
                    (agent, "observation"): observation[t : t + 1],
                    (agent, "recurrent_state"): state,
                    "is_init": torch.tensor([[t == 0]]),
                },
                batch_size=[1],
            )
            td = policy(td)
            states.append(state[0])
            state = td["next", agent, "recurrent_state"]
            actions.append(td[agent, "action"][0])
            memories.append(td[agent, "memory"][0])
    return torch.stack(actions), torch.stack(memories), torch.stack(states)


def test_the_action_depends_on_earlier_steps_and_not_on_later_ones():
    policy = learner().policy("pursuer")
    pixels, observation = _trajectory(6)
    actions, _, _ = _act(policy, pixels, observation)
    changed = observation.clone()
    changed[2] = torch.rand(5)
    later, _, _ = _act(policy, pixels, changed)
    assert torch.equal(actions[:2], later[:2])  # steps before the change do not see it
    assert not torch.allclose(actions[3:], later[3:])  # steps after it remember it


def test_replay_memory_equals_the_memory_the_policy_acted_with():
    rnn = learner()
    n = 6
    pixels, observation = _trajectory(n)
    _, memory, states = _act(rnn.policy("pursuer"), pixels, observation)
    agent = "pursuer"
    for episode_start in (True, False):  # a slice from the episode's start, and one from mid-episode
        offset = 0 if episode_start else 1
        steps = slice(offset, offset + n - 1)
        nxt = slice(offset + 1, offset + n)
        length = n - 1
        batch = TensorDict(
            {
                (agent, "pixels"): pixels[steps],
                (agent, "observation"): observation[steps],
                (agent, "recurrent_state"): states[steps],
                "is_init": torch.tensor([[episode_start]] + [[False]] * (length - 1)),
                SLICE_END_KEY: torch.tensor([[False]] * (length - 1) + [[True]]),
                ("next", agent, "pixels"): pixels[nxt],
                ("next", agent, "observation"): observation[nxt],
            },
            batch_size=[length],
        )
        with torch.no_grad():
            train = rnn.prepare(batch)
        trained = slice(offset, offset + length) if episode_start else slice(offset + 2, offset + length)  # burn-in 2
        assert train.shape[0] == (length if episode_start else length - 2)
        torch.testing.assert_close(train[agent, "memory"], memory[trained], rtol=0, atol=1e-5)
        shifted = slice(trained.start + 1, trained.stop + 1)
        torch.testing.assert_close(train["next", agent, "memory"], memory[shifted], rtol=0, atol=1e-5)


@pytest.mark.slow  # a training
def test_pebs_eval_carries_the_hidden_state_and_resets_it_at_each_episode(tmp_path, config):
    run_training(config("train.epochs=2"), tmp_path / "run")
    env = small_test_env(3)
    player = LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(tmp_path / "run"))
    evader = make_player("evader", "rash", env.base_env.bank, env.base_env.config)
    add_player_transforms(env, player, evader)
    seen = []

    def spy(td):
        seen.append((td["is_init"].reshape(-1).clone(), td["pursuer", "recurrent_state"].clone()))
        return player(td)

    spy.in_keys = player.in_keys
    play_episodes(env, spy, evader, 6, seed=0, progress=False)  # two rounds of three episodes
    starts = [k for k, (first, _) in enumerate(seen) if bool(first.all())]
    assert len(starts) == 2 and starts[0] == 0
    for k, (first, state) in enumerate(seen):
        assert torch.equal(state[first], torch.zeros_like(state[first]))
        if k not in starts:
            assert bool((state.abs().sum((-1, -2)) > 0).all())
    # a player that holds each decision for 3 moves steps its memory once a decision, as in training
    holding = LearnedPlayer(
        "pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(tmp_path / "run"), action_repeat=3
    )
    seen.clear()

    def spy_holding(td):
        seen.append((td["is_init"].reshape(-1).clone(), td["pursuer", "recurrent_state"].clone()))
        return holding(td)

    spy_holding.in_keys = holding.in_keys
    play_episodes(env, spy_holding, evader, 3, seed=0, progress=False)
    states = torch.stack([state for _, state in seen])  # [moves, B, 1, H], one round from its reset
    moved = (states[1:] != states[:-1]).flatten(2).any(-1)  # [moves - 1, B]: the state changed before move t + 1
    assert bool(moved[::3].all()) and not bool(moved[1::3].any()) and not bool(moved[2::3].any())


@pytest.mark.slow  # an app in a subprocess
def test_bad_sequence_lengths_are_one_sentence(tmp_path, run_cli):
    short = run_cli(
        "pebs-train",
        "experiment=smoke",
        "algo=sac_cnn_rnn",
        "algo.sequence_length=4",
        "algo.burn_in=4",
        f"hydra.run.dir={tmp_path / 'a'}",
        cwd=tmp_path,
    )
    assert short.returncode != 0 and "Traceback" not in short.stderr
    assert short.stderr.strip() == (
        "error: sac_cnn_rnn: sequence_length=4 must be longer than burn_in=4 (and burn_in "
        "at least 0); raise algo.sequence_length or lower algo.burn_in."
    )
    long = run_cli(
        "pebs-train",
        "experiment=smoke",
        "algo=sac_cnn_rnn",
        "algo.sequence_length=32",
        f"hydra.run.dir={tmp_path / 'b'}",
        cwd=tmp_path,
    )
    assert long.returncode != 0 and "Traceback" not in long.stderr
    assert long.stderr.strip() == (
        "error: sac_cnn_rnn: sequence_length=32 is longer than an episode (20 decisions: "
        "env.max_steps=20 / env.action_repeat=1); set algo.sequence_length to at most 20."
    )


def test_a_batch_of_slices_shorter_than_the_burn_in_still_trains():
    """Every slice mid-episode and shorter than the burn-in (seen at epoch 114 of a pebs_quick
    run): the update trains on all of their steps instead of failing on none."""
    rnn = learner()
    pixels, observation = _trajectory(4)
    agent = "pursuer"
    batch = TensorDict(
        {
            (agent, "pixels"): pixels[:4],
            (agent, "observation"): observation[:4],
            (agent, "recurrent_state"): torch.rand(4, 1, 16),
            "is_init": torch.zeros(4, 1, dtype=torch.bool),
            SLICE_END_KEY: torch.tensor([[False], [True], [False], [True]]),  # two slices of 2 < burn-in 2 + 1
            ("next", agent, "pixels"): pixels[1:5],
            ("next", agent, "observation"): observation[1:5],
        },
        batch_size=[4],
    )
    train = rnn.prepare(batch)
    assert train.shape[0] == 4 and bool(torch.isfinite(train[agent, "memory"]).all())
