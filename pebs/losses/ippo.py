"""IPPO: independent PPO, one actor and one critic per player, learning from the last rollout.

The first on-policy learner of the seam (:attr:`~pebs.losses.base.Learner.on_policy`): the
trainer keeps no replay buffer for it; after each collection it hands over the rollout
``[B', T]`` of the sub-envs where this player's own policy acted, and draws its
``train.updates_per_epoch`` minibatches of ``train.batch_size`` decisions from
:meth:`IPPOLearner.rollout_batches` (a fresh permutation of the rollout each pass over it:
PPO's epochs are ``updates_per_epoch * batch_size / rollout size``).

Per player (BenchMARL's IPPO on our keys):

- actor: a 3-layer MLP on ``(agent, "observation")`` -> loc, scale of a Gaussian target point
  (``IndependentNormal``, not squashed; the env clips the target to [-1, 1]^2, SPEC §2),
  ``(agent, "action_log_prob")`` kept for the importance ratio;
- critic: a 3-layer MLP on the same observation -> ``(agent, "state_value")``;
- TorchRL's ``ClipPPOLoss`` (clipped surrogate, entropy bonus, smooth-L1 value loss) and
  ``GAE`` (``gamma``, ``lmbda``) on the player's nested keys, advantages computed once per
  rollout with the critic as it was, normalised per minibatch;
- optional behaviour cloning (``imitation_weight`` > 0, ``train.expert_share``): the rows a
  scripted expert played on this side are kept too, flagged; PPO learns only from the rows
  its own policy played (flagged ``(agent, "acted")``), the cloning loss
  ``-log pi(expert action)`` from the flagged ones (with ``train.expert_labels``, also its own
  moves, labelled).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from pebs.losses.base import EnvInfo, Learner, adam, expert_action, register_algorithm
from pebs.losses.sac import OBSERVATION_DIM
from pebs.modules.actor_critic import ACTION_DIM, mlp

__all__ = ["IPPOLearner"]


@register_algorithm("ippo")
class IPPOLearner(Learner):
    """Independent PPO on ``(agent, "observation")`` (see the module docstring)."""

    on_policy = True

    @dataclass
    class Params:
        hidden: int = 256  # actor / critic MLP width (units)
        gamma: float = 0.99  # discount per decision
        lmbda: float = 0.95  # GAE's lambda
        clip_epsilon: float = 0.2  # PPO's ratio clip
        entropy_coeff: float = 1e-3  # weight of the entropy bonus
        critic_coeff: float = 1.0  # weight of the value loss
        lr: float = 3e-4  # Adam learning rate, actor and critic
        max_grad_norm: float = 1.0  # gradient clipping (global norm)
        imitation_weight: float = 0.0  # weight of -log pi(expert action) on expert-flagged decisions

    def __init__(self, agents, env_info: EnvInfo, seed: int = 0, **params):
        super().__init__(agents, env_info, seed=seed, **params)
        if len(self.agents) != 1:
            raise ValueError(f"ippo trains one player per learner, got {self.agents}.")
        agent = self.agent = self.agents[0]
        p = self.params
        observation = [(agent, "observation")]
        head = TensorDictModule(
            nn.Sequential(mlp(OBSERVATION_DIM, 2 * ACTION_DIM, p.hidden, 3), NormalParamExtractor()),
            in_keys=observation,
            out_keys=[(agent, "loc"), (agent, "scale")],
        )
        self.actor = ProbabilisticActor(
            head,
            in_keys=[(agent, "loc"), (agent, "scale")],
            out_keys=[(agent, "action")],
            distribution_class=IndependentNormal,
            return_log_prob=True,
            log_prob_key=(agent, "action_log_prob"),
        )
        self.critic = ValueOperator(
            mlp(OBSERVATION_DIM, 1, p.hidden, 3), in_keys=observation, out_keys=[(agent, "state_value")]
        )
        self.ppo = ClipPPOLoss(
            self.actor,
            self.critic,
            clip_epsilon=p.clip_epsilon,
            entropy_coeff=p.entropy_coeff,
            critic_coeff=p.critic_coeff,
            normalize_advantage=True,
        )
        self.ppo.set_keys(
            action=(agent, "action"),
            sample_log_prob=(agent, "action_log_prob"),
            value=(agent, "state_value"),
            advantage=(agent, "advantage"),
            value_target=(agent, "value_target"),
            reward=(agent, "reward"),
            done=(agent, "done"),
            terminated=(agent, "terminated"),
        )
        self.ppo.make_value_estimator(ValueEstimators.GAE, gamma=p.gamma, lmbda=p.lmbda)
        self.optimizers = {} if self.acting_only else {"ppo": adam(self.ppo.parameters(), lr=p.lr)}

    # ------------------------------------------------------------------ the seam
    @property
    def uses_demonstrations(self) -> bool:
        return bool(self.params.imitation_weight)

    def stored_keys(self):
        keys = super().stored_keys() + [(self.agent, "action_log_prob")]
        return keys + ([(self.agent, "acted")] if self.uses_demonstrations else [])

    def policy(self, agent: str | None = None, bank=None) -> TensorDictSequential:
        """The env's tensordict -> ``(agent, "action")``: a sampled target point (the mean with
        ``deterministic=true``)."""
        if agent not in (None, self.agent):
            raise ValueError(f"this ippo learner plays the {self.agent}, not the {agent}.")
        return TensorDictSequential(self.actor)

    def acting_networks(self) -> list[nn.Module]:
        return [self.actor]

    def rollout_batches(self, rollout: TensorDictBase, batch_size: int) -> Iterator[TensorDictBase]:
        """Minibatches of ``batch_size`` decisions of ``rollout`` ``[B', T]`` (the sub-envs in
        their time order, so GAE runs along T), its advantages and value targets computed once
        with the critic as it is now; passes over the rollout in a fresh random order, without end."""
        with torch.no_grad():
            self.ppo.value_estimator(
                rollout,
                params=self.ppo.critic_network_params.detach(),
                target_params=self.ppo.target_critic_network_params,
            )
        flat = rollout.reshape(-1)
        while True:
            for rows in torch.randperm(flat.shape[0], device=flat.device).split(batch_size):
                yield flat[rows]

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step of the clipped surrogate, value and entropy losses (and the cloning
        loss) on a minibatch of the rollout."""
        acted = batch.get((self.agent, "acted"), None)
        own = batch if acted is None else batch[acted.reshape(-1)]
        total = torch.zeros((), device=batch.device)
        out = {}
        if own.numel():
            losses = self.ppo(own)
            total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            out.update(
                loss_objective=float(losses["loss_objective"].detach()),
                loss_critic=float(losses["loss_critic"].detach()),
                entropy=float(losses["entropy"]),
                kl_approx=float(losses["kl_approx"]),
                clip_fraction=float(losses["clip_fraction"]),
            )
        if self.params.imitation_weight:
            imitation = self.imitation_loss(batch)
            total = total + self.imitation_weight * imitation
            out["loss_imitation"] = float(imitation.detach())
        optimizer = self.optimizers["ppo"]
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        nn.utils.clip_grad_norm_(self.parameters(), self.params.max_grad_norm, foreach=True)
        optimizer.step()
        return {f"{self.agent}/{k}": v for k, v in out.items()}

    def imitation_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """-log pi(a_expert | s) averaged over the batch's expert-flagged rows (0 if none)."""
        flags = batch.get((self.agent, "expert"), None)
        if flags is None:
            return torch.zeros((), device=batch.device)
        flags = flags.reshape(-1)
        dist = self.actor.get_dist(batch.clone(False))
        log_prob = torch.where(flags, dist.log_prob(expert_action(batch, self.agent)).reshape(-1), 0.0)
        return -log_prob.sum() / flags.sum().clamp_min(1)
