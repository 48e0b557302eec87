"""SAC-PEBS: one player's belief encoder/decoder/renderer, SAC actor and twin critics.

Per player (``agent`` = ``"pursuer"`` or ``"evader"``), separate models, no weight
sharing (SPEC §7):

- belief: ``(agent, "pixels")`` -> ``(agent, "belief")`` [B, belief_dim] -> 32 points ->
  ``(agent, "belief_image")`` [B, R, R], supervised by the contaminated channel
  ``(agent, "pixels")[:, 2]`` with :func:`~pebs.modules.belief.belief_image_loss`;
- policy: 3-layer MLP on (belief, observation) -> TanhNormal target point;
- TorchRL's ``SACLoss`` with ``set_keys`` on the player's nested keys.

Design choice: SAC reads the belief *detached*: the encoder learns only from the image
loss, as a supervised state estimate, and the RL losses train the MLPs on top of it.
This keeps the critic's bootstrapped targets from reshaping the belief (``rl_into_belief``
switches the critic's gradient into the encoder on).

Optional imitation (``imitation_weight`` > 0): on transitions a scripted expert played on
this player's side (see :mod:`pebs.trainer`, ``train.expert_share``), the actor also
maximises the log-likelihood of the expert's action -- behaviour cloning next to SAC, whose
critic learns from the same transitions. With ``imitation_into_belief`` (default) the
cloning gradient also reaches the belief encoder: the image loss alone teaches the belief
the contaminated region but nothing of the walls, and a policy that cannot see walls walks
into them (offline, 3,000 cloning updates on RLS: SR against rash 0.12 detached, 0.33 with
the gradient in; README).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.objectives import SACLoss, SoftUpdate

from pebs.modules.actor_critic import make_actor, make_qvalue, sac_loss_keys
from pebs.modules.belief import belief_image_loss, belief_iou, make_belief_module

OBSERVATION_DIM = 5


@dataclass
class SACPEBSParams:
    """Hyper-parameters of one SAC-PEBS learner (the ``algo`` group)."""

    belief_dim: int = 128
    n_points: int = 32
    encoder_channels: int = 32
    hidden: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    belief_lr: float = 3e-4
    belief_loss_weight: float = 1.0
    alpha_init: float = 0.01
    max_grad_norm: float = 10.0
    rl_into_belief: bool = False
    belief_mask_free: bool = True
    imitation_weight: float = 0.0
    imitation_into_belief: bool = True
    actor_relative: bool = False


class _Detach(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.detach()


class SACPEBSLearner(nn.Module):
    """Models, losses and optimisers of one player.

    Args:
        agent: ``"pursuer"`` or ``"evader"``.
        resolution: image size R.
        name: the algo's short name (ignored; kept so the ``algo`` config instantiates as is).
        **hyper: fields of :class:`SACPEBSParams`.
    """

    def __init__(self, agent: str, resolution: int, name: str = "sac_pebs", **hyper):
        super().__init__()
        params = SACPEBSParams(**hyper)
        self.agent = agent
        self.resolution = resolution
        self.params = params
        self.belief = make_belief_module(agent, resolution, belief_dim=params.belief_dim,
                                         n_points=params.n_points, channels=params.encoder_channels,
                                         mask_free=params.belief_mask_free)
        self.encoder = self.belief[0]  # pixels -> belief only, for acting
        belief_key = (agent, "belief") if params.rl_into_belief else (agent, "belief_sg")
        self._stop_gradient = TensorDictModule(_Detach(), in_keys=[(agent, "belief")], out_keys=[(agent, "belief_sg")])
        in_keys = [belief_key, (agent, "observation")]
        in_features = params.belief_dim + OBSERVATION_DIM
        self.actor = make_actor(agent, in_keys, in_features=in_features, hidden=params.hidden,
                                relative_to_self=params.actor_relative)
        self.qvalue = make_qvalue(agent, in_keys, in_features=in_features, hidden=params.hidden)
        self.sac = SACLoss(self.actor, self.qvalue, num_qvalue_nets=2, alpha_init=params.alpha_init,
                           fixed_alpha=False)
        self.sac.set_keys(**sac_loss_keys(agent))
        self.sac.make_value_estimator(gamma=params.gamma)
        _ = self.sac.target_entropy  # created lazily otherwise; a checkpoint must find it
        self.target_updater = SoftUpdate(self.sac, tau=params.tau)
        self.optimizers = {
            "actor": torch.optim.Adam(self.sac.actor_network_params.flatten_keys().values(), lr=params.actor_lr),
            "critic": torch.optim.Adam(self.sac.qvalue_network_params.flatten_keys().values(), lr=params.critic_lr),
            "alpha": torch.optim.Adam([self.sac.log_alpha], lr=params.alpha_lr),
            "belief": torch.optim.Adam(self.belief.parameters(), lr=params.belief_lr),
        }

    # ------------------------------------------------------------------ acting
    def policy(self) -> TensorDictSequential:
        """Pixels and observation -> ``(agent, "action")`` (stochastic in collectors)."""
        return TensorDictSequential(self.encoder, self._stop_gradient, self.actor)

    # ------------------------------------------------------------------ learning
    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step of the belief and SAC losses on a rendered batch."""
        agent = self.agent
        self.belief(batch)
        self._stop_gradient(batch)
        with torch.no_grad():
            nxt = batch["next"]
            self.encoder(nxt)
            self._stop_gradient(nxt)
        target = batch[agent, "pixels"][:, 2].float()
        belief_loss = belief_image_loss(batch[agent, "belief_image"], target)
        sac_losses = self.sac(batch)
        imitation = self.imitation_loss(batch)
        total = (sac_losses["loss_actor"] + sac_losses["loss_qvalue"] + sac_losses["loss_alpha"]
                 + self.params.belief_loss_weight * belief_loss + self.params.imitation_weight * imitation)
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        total.backward()
        nn.utils.clip_grad_norm_(self.parameters(), self.params.max_grad_norm)
        for optimizer in self.optimizers.values():
            optimizer.step()
        self.target_updater.step()
        with torch.no_grad():
            iou = belief_iou(batch[agent, "belief_image"].detach(), target > 0.5).mean()
        return {
            "loss_actor": float(sac_losses["loss_actor"].detach()),
            "loss_qvalue": float(sac_losses["loss_qvalue"].detach()),
            "loss_alpha": float(sac_losses["loss_alpha"].detach()),
            "alpha": float(sac_losses["alpha"].detach()),
            "entropy": float(sac_losses["entropy"].detach()),
            "belief_loss": float(belief_loss.detach()),
            "belief_iou": float(iou),
            **({"loss_imitation": float(imitation.detach())} if self.params.imitation_weight else {}),
        }

    def imitation_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """-log pi(a_expert | s), averaged over the batch's demonstration rows (0 if none).

        Demonstrations are transitions a scripted expert played on this player's side,
        flagged ``(agent, "expert")`` by the trainer (``train.expert_share`` > 0 and
        ``algo.imitation_weight`` > 0). The expert's target point is clamped just inside
        (-1, 1), where the TanhNormal's density is finite.
        """
        key = (self.agent, "expert")
        flags = batch.get(key, None)
        if not self.params.imitation_weight or flags is None or not bool(flags.any()):
            return torch.zeros((), device=batch.device)
        demos = batch[flags.reshape(-1)]
        if self.params.imitation_into_belief and not self.params.rl_into_belief:
            # the actor reads the detached copy; give it the belief with its graph instead
            demos.set((self.agent, "belief_sg"), demos.get((self.agent, "belief")))
        with self.sac.actor_network_params.to_module(self.sac.actor_network, preserve_module_state=False):
            dist = self.sac.actor_network.get_dist(demos.clone(False))
        action = demos.get((self.agent, "action")).clamp(-1 + 1e-3, 1 - 1e-3)
        return -dist.log_prob(action).mean()

    # ------------------------------------------------------------------ checkpoints
    def full_state_dict(self) -> dict:
        """Models, target networks and optimiser states."""
        return {"modules": self.state_dict(),
                "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()}}

    def load_full_state_dict(self, state: dict) -> None:
        self.load_state_dict(state["modules"])
        for key, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state["optimizers"][key])
