"""SAC-PEBS with memory: ``sac_pebs_rnn``, the PEBS belief into a GRU before the policy (issue 29).

Per player, per decision t (beyond the paper; :mod:`pebs.losses.sac_pebs` and the recurrent
machinery of :mod:`pebs.losses.sac_recurrent`, each used as it is):

- belief: ``(agent, "pixels")`` -> ``(agent, "belief")`` b_t -> 32 points -> rendered belief,
  supervised by the contaminated channel with SAC-PEBS's belief image loss;
- memory: a one-layer GRU on ``[b_t detached, observation]`` -> m_t ``[rnn_hidden]``, its
  state carried by the env from one decision to the next and zeroed at each ``is_init``;
- policy and twin critics: 3-layer MLPs on ``[m_t, observation]`` (SAC, TanhNormal target point).

What trains what: the belief image loss trains the encoder and decoder (as in ``sac_pebs``);
the SAC losses train the GRU, the actor and the critics, and reach the encoder only with
``rl_into_belief`` (the GRU then reads b_t with its graph). With ``imitation_into_belief``
(default) the cloning loss also trains the encoder: on the demonstration rows the GRU runs
again on the belief with its graph, so the cloning gradient reaches the belief through the
memory, as it reaches it through the actor in ``sac_pebs``.

Replay and update are ``sac_cnn_rnn``'s (slices of ``sequence_length`` decisions, R2D2's
stored state with a burn-in); the belief loss, like the SAC losses, runs on the trained steps
of each slice (a mid-episode slice's burn-in steps only warm the GRU up).
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

from pebs.losses.base import adam, register_algorithm
from pebs.losses.sac import OBSERVATION_DIM
from pebs.losses.sac_pebs import SACPEBSLearner
from pebs.losses.sac_recurrent import RecurrentParams, RecurrentSACLearner


@register_algorithm("sac_pebs_rnn")
class SACPEBSRNNLearner(RecurrentSACLearner, SACPEBSLearner):
    """SAC on a GRU memory of the PEBS belief and the observation (see the module docstring)."""

    @dataclass
    class Params(RecurrentParams, SACPEBSLearner.Params):
        rnn_lr: float = 3e-4  # Adam learning rate, GRU

    def memory_input_keys(self):
        belief = (self.agent, "belief") if self.params.rl_into_belief else (self.agent, "belief_sg")
        return [belief, (self.agent, "observation")], self.params.belief_dim + OBSERVATION_DIM

    def input_optimizers(self):
        return {**super().input_optimizers(), "memory": adam(self.gru.parameters(), lr=self.params.rnn_lr)}

    def demonstration_inputs(self, demos: TensorDictBase) -> TensorDictBase:
        if self.params.imitation_into_belief and not self.params.rl_into_belief:
            # the GRU read the detached belief: run it again on the belief with its graph
            agent = self.agent
            demos.set((agent, "belief_sg"), demos.get((agent, "belief")))
            self.remember(self.rnn_input(demos))
        return demos


__all__ = ["SACPEBSRNNLearner"]
