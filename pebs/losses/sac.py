"""SAC for one player on declared input keys: the shared machinery of the SAC learners.

Per player, separate models (SPEC §7): a 3-layer MLP actor (TanhNormal target point) and
twin 3-layer MLP critics on the learner's input keys, TorchRL's ``SACLoss`` with
``set_keys`` on the player's nested keys, a soft target update, Adam per part, global
gradient clipping. A subclass declares its inputs:

- :meth:`SACLearner.build_inputs`: its encoder modules (built first: parameter
  initialisation follows construction order, so a subclass's numbers do not move when this
  base class changes);
- :meth:`SACLearner.input_keys`: ``(actor keys, critic keys, feature size)``;
- :meth:`SACLearner.encode`: fills those keys on a batch (and on ``batch["next"]`` without
  gradients) before the losses (:meth:`SACLearner.prepare` calls it; a learner on
  sequences overrides ``prepare``, see :mod:`pebs.losses.sac_recurrent`);
- :meth:`SACLearner.auxiliary_loss`: an extra loss and its metrics (PEBS: the belief loss).

Optional imitation (``imitation_weight`` > 0): on transitions a scripted expert played on
this player's side (``train.expert_share``), the actor also maximises the log-likelihood of
the expert's action -- behaviour cloning next to SAC, whose critic learns from the same
transitions (docs/algorithms.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.objectives import SACLoss, SoftUpdate

from pebs.losses.base import ComputeInputs, EnvInfo, Learner, adam, expert_action
from pebs.modules.actor_critic import make_actor, make_qvalue, sac_loss_keys

OBSERVATION_DIM = 5


class Detach(nn.Module):
    """Identity without gradient: the actor reads an encoder's output without training it."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.detach()


class ActorFromCriticSACLoss(SACLoss):
    """TorchRL's ``SACLoss`` whose actor loss reads the batch detached: it trains the actor's
    weights alone, and inputs computed with a graph (an encoder's features) learn from the
    critic's loss only, as SAC-AE and DrQ train their encoders. Through the critic's input,
    the actor's loss would otherwise move the features to where the critics over-estimate."""

    def actor_loss(self, tensordict: TensorDictBase):
        return super().actor_loss(tensordict.detach())


class SACLearner(Learner):
    """SAC on ``(agent, "observation")`` plus the subclass's input keys (see the module docstring)."""

    loss_class: type[SACLoss] = SACLoss  # the SAC loss module (ActorFromCriticSACLoss: encoders from the critic alone)

    @dataclass
    class Params:
        hidden: int = 256  # actor / critic MLP width (units)
        gamma: float = 0.99  # discount per decision
        tau: float = 0.005  # target-network soft-update rate
        actor_lr: float = 3e-4  # Adam learning rate, actor
        critic_lr: float = 3e-4  # Adam learning rate, twin critics
        alpha_lr: float = 3e-4  # Adam learning rate, SAC temperature
        alpha_init: float = 0.01  # initial SAC temperature (rewards per step are ~1/T, so 0.2 would drown them)
        max_grad_norm: float = 10.0  # gradient clipping (global norm)
        imitation_weight: float = 0.0  # weight of -log pi(expert action) on expert-played transitions
        actor_relative: bool = False  # centre the policy's target on the own position (the action stays absolute)
        policy_components: int = 1  # the policy's TanhNormals: 1, or K > 1 for a mixture that holds K candidate targets

    def __init__(self, agents, env_info: EnvInfo, seed: int = 0, **params):
        super().__init__(agents, env_info, seed=seed, **params)
        if len(self.agents) != 1:
            raise ValueError(f"{self.name} trains one player per learner, got {self.agents}.")
        agent = self.agent = self.agents[0]
        p = self.params
        self.build_inputs()
        actor_keys, critic_keys, in_features = self.input_keys()
        self.actor = self.build_actor(actor_keys, in_features)
        self.qvalue = make_qvalue(agent, critic_keys, in_features=in_features, hidden=p.hidden)
        self.sac = self.loss_class(
            self.actor, self.qvalue, num_qvalue_nets=2, alpha_init=p.alpha_init, fixed_alpha=False
        )
        self.sac.set_keys(**sac_loss_keys(agent))
        self.sac.make_value_estimator(gamma=p.gamma)
        _ = self.sac.target_entropy  # created lazily otherwise; a checkpoint must find it
        self.target_updater = SoftUpdate(self.sac, tau=p.tau)
        self.optimizers = {
            "actor": adam(self.sac.actor_network_params.flatten_keys().values(), lr=p.actor_lr),
            "critic": adam(self.sac.qvalue_network_params.flatten_keys().values(), lr=p.critic_lr),
            "alpha": adam([self.sac.log_alpha], lr=p.alpha_lr),
            **self.input_optimizers(),
        }

    # ------------------------------------------------------------------ declared by subclasses
    def build_inputs(self) -> None:
        """Build the encoder modules (none: the actor reads the observation alone)."""

    def build_actor(self, actor_keys: list, in_features: int):
        """The policy on the actor's input keys (one TanhNormal, or a mixture of ``policy_components``)."""
        p = self.params
        return make_actor(
            self.agent,
            actor_keys,
            in_features=in_features,
            hidden=p.hidden,
            relative_to_self=p.actor_relative,
            components=p.policy_components,
        )

    def input_keys(self) -> tuple[list, list, int]:
        """``(actor in_keys, critic in_keys, total feature size)``; the observation comes last."""
        keys = [(self.agent, "observation")]
        return keys, keys, OBSERVATION_DIM

    def input_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Optimisers of the encoder modules."""
        return {}

    def encode(self, td: TensorDictBase) -> TensorDictBase:
        """Fill the actor's and critics' input keys of ``td`` (with gradients where training)."""
        return td

    def acting_modules(self) -> list:
        """The modules between the env's tensordict and the actor when acting."""
        return []

    def acting_networks(self) -> list:
        return [*self.acting_modules(), self.actor]

    def auxiliary_loss(self, batch: TensorDictBase) -> tuple[torch.Tensor | None, dict]:
        """An extra loss on the encoded batch and its metrics (``None``: none)."""
        return None, {}

    def demonstration_inputs(self, demos: TensorDictBase) -> TensorDictBase:
        """The demonstration rows as the cloning loss reads them (e.g. with an encoder's graph)."""
        return demos

    # ------------------------------------------------------------------ the seam
    @property
    def uses_demonstrations(self) -> bool:
        return bool(self.params.imitation_weight)

    def policy(self, agent: str | None = None, bank=None) -> TensorDictSequential:
        """The env's tensordict -> ``(agent, "action")`` (stochastic in collectors)."""
        if agent not in (None, self.agent):
            raise ValueError(f"this {self.name} learner plays the {self.agent}, not the {agent}.")
        modules = list(self.acting_modules())
        transform = self.acting_transform(bank)
        if transform is not None:
            modules.insert(0, ComputeInputs(transform))
        return TensorDictSequential(*modules, self.actor)

    def acting_transform(self, bank):
        """The input transform run inside the policy (the env renders images itself: ``None``)."""
        return None

    def prepare(self, batch: TensorDictBase) -> TensorDictBase:
        """The sampled batch with the actor's and critics' inputs filled: the transitions the
        losses run on (here all of them; gradients into the encoders from ``batch`` only)."""
        self.encode(batch)
        with torch.no_grad():
            self.encode(batch["next"])
        return batch

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step of the SAC (and auxiliary, imitation) losses on a batch."""
        batch = self.prepare(batch)
        auxiliary, metrics = self.auxiliary_loss(batch)
        sac_losses = self.sac(batch)
        imitation = self.imitation_loss(batch)
        total = sac_losses["loss_actor"] + sac_losses["loss_qvalue"] + sac_losses["loss_alpha"]
        if auxiliary is not None:
            total = total + auxiliary
        total = total + self.imitation_weight * imitation
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        total.backward()
        nn.utils.clip_grad_norm_(self.parameters(), self.params.max_grad_norm, foreach=True)
        for optimizer in self.optimizers.values():
            optimizer.step()
        self.target_updater.step()
        out = {
            "loss_actor": float(sac_losses["loss_actor"].detach()),
            "loss_qvalue": float(sac_losses["loss_qvalue"].detach()),
            "loss_alpha": float(sac_losses["loss_alpha"].detach()),
            "alpha": float(sac_losses["alpha"].detach()),
            "entropy": float(sac_losses["entropy"].detach()),
            **{k: float(v) for k, v in metrics.items()},
            **({"loss_imitation": float(imitation.detach())} if self.params.imitation_weight else {}),
        }
        return {f"{self.agent}/{k}": v for k, v in out.items()}

    def imitation_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """-log pi(a_expert | s), averaged over the batch's demonstration rows (0 if none).

        Demonstrations are transitions a scripted expert played on this player's side, or
        labelled (``train.expert_labels``), flagged ``(agent, "expert")`` by the trainer, its
        action in ``(agent, "expert_action")``. The expert's target point is clamped
        just inside (-1, 1), where the TanhNormal's density is finite. The log-likelihood is
        taken on every row and averaged over the flagged ones: the batch keeps its shape (no
        copy of its images by a boolean index, and fixed shapes for a compiled update).
        """
        key = (self.agent, "expert")
        flags = batch.get(key, None)
        if not self.params.imitation_weight or flags is None:
            return torch.zeros((), device=batch.device)
        flags = flags.reshape(-1)
        demos = self.demonstration_inputs(batch.clone(False))
        with self.sac.actor_network_params.to_module(self.sac.actor_network, preserve_module_state=False):
            dist = self.sac.actor_network.get_dist(demos)
        action = expert_action(demos, self.agent).clamp(-1 + 1e-3, 1 - 1e-3)
        log_prob = torch.where(flags, dist.log_prob(action).reshape(-1), 0.0)
        return -log_prob.sum() / flags.sum().clamp_min(1)


def detached(agent: str, key: str) -> TensorDictModule:
    """``(agent, key)`` -> ``(agent, key + "_sg")`` without gradient."""
    return TensorDictModule(Detach(), in_keys=[(agent, key)], out_keys=[(agent, f"{key}_sg")])


__all__ = ["SACLearner", "ActorFromCriticSACLoss", "Detach", "detached", "OBSERVATION_DIM"]
