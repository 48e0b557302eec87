"""SAC with memory: the recurrent machinery (:class:`RecurrentSACLearner`) and ``sac_cnn_rnn``,
the paper's CNN+RNN baseline (SPEC §7).

Per decision t the learner's per-step inputs (``sac_cnn_rnn``: PEBS's 4-layer CNN on
``(agent, "pixels")``; ``sac_pebs_rnn``, :mod:`pebs.losses.sac_pebs_rnn`: the PEBS belief) and
the observation vector go through a one-layer GRU (TorchRL's ``GRUModule``), whose output m_t
``[rnn_hidden]`` is the player's memory; the SAC actor and twin critics read
``[m_t, observation]`` (the same SAC as the feed-forward learners).

**Acting.** The GRU runs one step at a time: it reads ``(agent, "recurrent_state")``
``[B, 1, rnn_hidden]`` and the root ``"is_init"`` (where True, the state is zeroed: an
episode's first decision, including sub-envs restarted by a partial reset) and writes
``("next", agent, "recurrent_state")``, which the env carries to the next step. The env
learns the key from the hidden-state primer (:meth:`env_transforms`, TorchRL's
``GRUModule.make_tensordict_primer``), which also zeroes it on every reset row. The trainer
and ``pebs-eval`` append it to the env they play in. The state moves once a decision, so a
player deciding at another interval than it was trained at feeds its memory a cadence it
never learned (``Learner.recurrent``: :class:`pebs.baselines.learned.LearnedPlayer` says so
in a note).

**Replay.** The buffer keeps the compact state of every decision (images are rendered at
sampling) with the GRU state it acted from and the collector's trajectory id. TorchRL's
``SliceSampler`` draws slices of up to ``sequence_length`` consecutive decisions of one
trajectory: a new episode is a new trajectory, so a slice never spans two episodes (it is
shorter at a trajectory's ends; the sampler marks each slice's last step).

**Update** (R2D2's stored state with burn-in):

1. the GRU runs over every slice without gradient from its stored state: the state before
   each of its steps (a one-layer GRU's output *is* its next state);
2. a slice that starts at an episode's first decision starts from the exact (zero) state
   and trains on every step; one that starts mid-episode starts from a stale stored state
   (written by older weights), so its first ``burn_in`` steps only warm the state up (in
   the rare batch where that leaves no step at all, every step trains);
3. the GRU runs with gradient over the trained steps from the warmed state (memory m_t),
   and without gradient over their next observations, starting from the state after the
   slice's first trained step (the next-state memory of the SAC target); the SAC losses
   (and an auxiliary loss, PEBS's belief loss) run on the trained steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import SliceSampler
from torchrl.modules import GRUModule, set_recurrent_mode
from torchrl.objectives import SACLoss

from pebs.losses.base import EnvInfo, adam, register_algorithm
from pebs.losses.sac import OBSERVATION_DIM, SACLearner
from pebs.losses.sac_baselines import SACCNNLearner

TRAJECTORY_KEY = ("collector", "traj_ids")  # written by TorchRL's Collector, unique per trajectory
SLICE_END_KEY = ("collector", "slice_end")  # written by the SliceSampler on each slice's last step


class _Concat(nn.Module):
    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.cat(inputs, dim=-1)


@dataclass
class RecurrentParams:
    """The memory's hyper-parameters; a recurrent learner's ``Params`` lists it first among its
    bases, so these fields come after the SAC ones."""

    rnn_hidden: int = 128  # GRU state size (units)
    sequence_length: int = 16  # decisions per sampled slice, burn-in included
    burn_in: int = 4  # first decisions of a mid-episode slice that only warm the GRU state up


class RecurrentSACLearner(SACLearner):
    """A SAC learner whose actor and critics read a GRU memory of its per-step inputs (see the
    module docstring). A subclass lists it before a feed-forward SAC learner, whose
    :meth:`encode` fills the per-step inputs, and declares :meth:`memory_input_keys`::

        class SACCNNRNNLearner(RecurrentSACLearner, SACCNNLearner): ...
    """

    recurrent = True
    # every SAC loss trains the memory and what it reads with a graph (the CNN of sac_cnn_rnn):
    # unlike sac_cnn's features the GRU's memory is bounded (tanh), and the critics stayed
    # fitted (sac_cnn_rnn's loss below 0.03 in all three pebs_quick trainings, sac_cnn's 21-27)
    loss_class = SACLoss

    def __init__(self, agents, env_info: EnvInfo, seed: int = 0, acting_only: bool = False, **params):
        p = self.Params(**params)
        if p.rnn_hidden < 1:
            raise ValueError(f"{self.name}: rnn_hidden={p.rnn_hidden} must be at least 1.")
        if p.burn_in < 0 or p.sequence_length <= p.burn_in:
            raise ValueError(
                f"{self.name}: sequence_length={p.sequence_length} must be longer than "
                f"burn_in={p.burn_in} (and burn_in at least 0); raise algo.sequence_length "
                f"or lower algo.burn_in."
            )
        episode = env_info.decisions_per_episode
        if p.sequence_length > episode:
            raise ValueError(
                f"{self.name}: sequence_length={p.sequence_length} is longer than an episode "
                f"({episode} decisions: env.max_steps={env_info.max_steps} / env.action_repeat="
                f"{env_info.action_repeat}); set algo.sequence_length to at most {episode}."
            )
        super().__init__(agents, env_info, seed=seed, acting_only=acting_only, **params)

    # ------------------------------------------------------------------ declared by subclasses
    def memory_input_keys(self) -> tuple[list[NestedKey], int]:
        """``(keys the GRU reads at each step, their total size)``, filled by :meth:`encode`."""
        raise NotImplementedError

    # ------------------------------------------------------------------ inputs
    def build_inputs(self) -> None:
        super().build_inputs()  # the per-step encoder first (parameter initialisation order)
        agent = self.agent
        keys, size = self.memory_input_keys()
        self.rnn_input = TensorDictModule(_Concat(), in_keys=keys, out_keys=[(agent, "rnn_input")])
        self.gru = GRUModule(
            input_size=size,
            hidden_size=self.params.rnn_hidden,
            in_keys=[(agent, "rnn_input"), (agent, "recurrent_state")],
            out_keys=[(agent, "memory"), ("next", agent, "recurrent_state")],
        )

    def input_keys(self):
        keys = [(self.agent, "memory"), (self.agent, "observation")]
        return keys, keys, self.params.rnn_hidden + OBSERVATION_DIM

    def acting_modules(self):
        return [*super().acting_modules(), self.rnn_input, self.gru]

    def acting_networks(self) -> list:
        return [*super().acting_networks(), self.gru]  # a module listed twice keeps its tensors once

    def encode(self, td: TensorDictBase) -> TensorDictBase:
        """The per-step inputs and ``(agent, "rnn_input")`` of every step of ``td`` (the memory
        itself runs over sequences: :meth:`prepare`)."""
        return self.rnn_input(super().encode(td))

    def env_transforms(self, agent: str) -> list:
        primer = self.gru.make_tensordict_primer()
        primer.reset_key = "_reset"  # the env's root reset flag (each agent has one too, all equal)
        return [primer]

    # ------------------------------------------------------------------ replay
    def stored_keys(self):
        return [*super().stored_keys(), "is_init", TRAJECTORY_KEY, (self.agent, "recurrent_state")]

    def make_sampler(self) -> SliceSampler:
        # init_key=None: the stored "is_init" keeps meaning "an episode's first decision"
        return SliceSampler(
            slice_len=self.params.sequence_length,
            traj_key=TRAJECTORY_KEY,
            strict_length=False,
            init_key=None,
            truncated_key=SLICE_END_KEY,
        )

    def replay_batch_size(self, requested: int) -> int:
        length = self.params.sequence_length
        return max(1, requested // length) * length

    # ------------------------------------------------------------------ update
    def _memory(self, td: TensorDictBase, starts: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """GRU outputs ``[N, rnn_hidden]`` over the flat steps of ``td`` (``(agent, "rnn_input")``
        filled), sequences starting where ``starts`` (bool ``[N]``) is True, each from ``state``
        ``[N, rnn_hidden]`` at its first step."""
        agent = self.agent
        steps = td.select((agent, "rnn_input")).copy()
        steps.set("is_init", starts.unsqueeze(-1))
        steps.set((agent, "recurrent_state"), state.unsqueeze(-2))
        with set_recurrent_mode(True):
            return self.gru(steps).get((agent, "memory"))

    def remember(self, train: TensorDictBase) -> TensorDictBase:
        """``(agent, "memory")`` of the trained steps :meth:`prepare` returned, run again from
        their ``(agent, "rnn_input")`` (e.g. one with another graph, for the cloning loss)."""
        agent = self.agent
        train.set(
            (agent, "memory"),
            self._memory(train, train.get((agent, "sequence_start")), train.get((agent, "state_before"))),
        )
        return train

    def prepare(self, batch: TensorDictBase) -> TensorDictBase:
        """The trained steps of the sampled slices with ``(agent, "memory")`` (gradient) and
        ``("next", agent, "memory")`` (none) filled (see the module docstring); where the GRU
        sequences of the trained steps start and the state each step starts from are kept as
        ``(agent, "sequence_start")`` and ``(agent, "state_before")`` (for :meth:`remember`)."""
        agent, burn_in = self.agent, self.params.burn_in
        batch = batch.reshape(-1)
        n = batch.shape[0]
        index = torch.arange(n, device=batch.device)
        ends = batch.get(SLICE_END_KEY).reshape(-1)
        starts = torch.ones_like(ends)
        starts[1:] = ends[:-1]
        slice_of = starts.long().cumsum(0) - 1
        first = index[starts][slice_of]  # each step's slice's first step
        position = index - first
        exact = batch.get("is_init").reshape(-1)[first]  # the slice starts an episode
        trained = exact | (position >= burn_in)
        if not bool(trained.any()):  # every slice starts mid-episode and is shorter than the burn-in:
            trained = torch.ones_like(trained)  # train on their stale-state steps rather than on none
        stored = batch.get((agent, "recurrent_state"))[:, 0]
        stored = torch.where(exact.unsqueeze(-1), torch.zeros_like(stored), stored)

        self.encode(batch)  # per-step inputs of every step (gradient only through the trained ones)
        with torch.no_grad():
            after = self._memory(batch.detach(), starts, stored)  # state after each step
        before = torch.cat([stored[:1], after[:-1]])  # state before each step, within a slice...
        before = torch.where(starts.unsqueeze(-1), stored, before)  # ...from the stored one at its start

        train = batch[trained]
        train_starts = trained & (starts | ~torch.cat([trained.new_zeros(1), trained[:-1]]))
        train_starts = train_starts[trained]
        train.set((agent, "sequence_start"), train_starts)
        train.set((agent, "state_before"), before[trained])
        self.remember(train)
        with torch.no_grad():
            nxt = train.get("next")
            self.encode(nxt)
            # the next observation of a trained step follows it: the sequence of next
            # observations starts from the state after the first trained step
            nxt.set((agent, "memory"), self._memory(nxt, train_starts, after[trained]))
        return train


@register_algorithm("sac_cnn_rnn")
class SACCNNRNNLearner(RecurrentSACLearner, SACCNNLearner):
    """SAC on a GRU memory of the CNN features and observations (see the module docstring);
    the SAC losses train the CNN and the GRU."""

    @dataclass
    class Params(RecurrentParams, SACCNNLearner.Params):
        pass

    def memory_input_keys(self):
        return [(self.agent, "features"), (self.agent, "observation")], self.params.feature_dim + OBSERVATION_DIM

    def input_optimizers(self):
        parameters = [*self.encoder.parameters(), *self.gru.parameters()]
        return {"encoder": adam(parameters, lr=self.params.encoder_lr)}


__all__ = ["RecurrentSACLearner", "RecurrentParams", "SACCNNRNNLearner", "TRAJECTORY_KEY", "SLICE_END_KEY"]
