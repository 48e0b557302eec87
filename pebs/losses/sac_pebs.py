"""SAC-PEBS: one player's belief encoder/decoder/renderer under SAC (SPEC §7, paper §V).

Per player (``agent`` = ``"pursuer"`` or ``"evader"``), separate models, no weight sharing:

- belief: ``(agent, "pixels")`` -> ``(agent, "belief")`` [B, belief_dim] -> 32 points ->
  ``(agent, "belief_image")`` [B, R, R], supervised by the contaminated channel
  ``(agent, "pixels")[:, 2]`` with :func:`~pebs.modules.belief.belief_image_loss`;
- policy: 3-layer MLP on (belief, observation) -> TanhNormal target point;
- TorchRL's ``SACLoss`` with ``set_keys`` on the player's nested keys (:mod:`pebs.losses.sac`).

Design choice: SAC reads the belief *detached*: the encoder learns only from the image
loss, as a supervised state estimate, and the RL losses train the MLPs on top of it.
This keeps the critic's bootstrapped targets from reshaping the belief (``rl_into_belief``
switches the critic's gradient into the encoder on; the actor's loss never reaches it:
:class:`~pebs.losses.sac.ActorFromCriticSACLoss`, which with the belief detached computes
exactly what ``SACLoss`` does).

With ``imitation_into_belief`` (default) the cloning gradient of the imitation loss also
reaches the belief encoder: the image loss alone teaches the belief the contaminated region
but nothing of the walls, and a policy that cannot see walls walks into them (offline, 3,000
cloning updates on RLS: SR against rash 0.12 detached, 0.33 with the gradient in; docs/algorithms.md, what pebs_quick adds).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase

from pebs.envs.transforms import BeliefImages
from pebs.losses.base import adam, register_algorithm
from pebs.losses.sac import OBSERVATION_DIM, ActorFromCriticSACLoss, SACLearner, detached
from pebs.modules.belief import belief_image_loss, belief_iou, make_belief_module


@register_algorithm("sac_pebs")
class SACPEBSLearner(SACLearner):
    """SAC on the PEBS belief (see the module docstring)."""

    loss_class = ActorFromCriticSACLoss

    @dataclass
    class Params(SACLearner.Params):
        belief_dim: int = 128  # belief vector size
        n_points: int = 32  # decoded points N
        encoder_channels: int = 32  # conv channels of the 4-layer belief encoder
        belief_lr: float = 3e-4  # Adam learning rate, belief encoder + decoder
        belief_loss_weight: float = 1.0  # weight of the belief image loss (BCE)
        rl_into_belief: bool = False  # let the critic loss train the belief encoder too
        belief_mask_free: bool = True  # rendered belief times the free space I(W) (walls hold no opponent)
        imitation_into_belief: bool = True  # the cloning gradient also trains the belief encoder (it learns the walls)

    def build_inputs(self) -> None:
        agent, p = self.agent, self.params
        self.belief = make_belief_module(
            agent,
            self.env_info.resolution,
            belief_dim=p.belief_dim,
            n_points=p.n_points,
            channels=p.encoder_channels,
            mask_free=p.belief_mask_free,
        )
        self.encoder = self.belief[0]  # pixels -> belief only, for acting
        self._stop_gradient = detached(agent, "belief")
        # the encoder as updates run it (compile_updates may compile it): a plain function, not a
        # second module (which would add its parameters to the checkpoint under a second name)
        self._update_encoder = self.encoder.module.forward

    def compile_updates(self) -> bool:
        # fixed batch shapes in updates (the replay batch): one compiled graph with gradients
        # and one without
        self._update_encoder = torch.compile(self.encoder.module.forward)
        return True

    def input_keys(self):
        belief_key = (self.agent, "belief") if self.params.rl_into_belief else (self.agent, "belief_sg")
        keys = [belief_key, (self.agent, "observation")]
        return keys, keys, self.params.belief_dim + OBSERVATION_DIM

    def input_optimizers(self):
        return {"belief": adam(self.belief.parameters(), lr=self.params.belief_lr)}

    def input_transform(self, bank):
        return BeliefImages(bank, self_radius_px=self.env_info.self_radius_px, agents=(self.agent,))

    def acting_modules(self):
        return [self.encoder, self._stop_gradient]

    def acting_networks(self) -> list:
        return [self.belief, self.actor]  # the decoder too: the belief IoU and image of a state it acted in

    def encode(self, td: TensorDictBase) -> TensorDictBase:
        agent = self.agent
        td.set((agent, "belief"), self._update_encoder(td.get((agent, "pixels"))))
        if torch.is_grad_enabled():  # with gradients: the belief image too, for the belief loss
            self.belief[1:](td)
        return self._stop_gradient(td)

    def auxiliary_loss(self, batch: TensorDictBase):
        agent = self.agent
        target = batch[agent, "pixels"][:, 2].float()
        loss = belief_image_loss(batch[agent, "belief_image"], target)
        with torch.no_grad():
            iou = belief_iou(batch[agent, "belief_image"].detach(), target > 0.5).mean()
        return self.params.belief_loss_weight * loss, {"belief_loss": loss.detach(), "belief_iou": iou}

    def demonstration_inputs(self, demos: TensorDictBase) -> TensorDictBase:
        if self.params.imitation_into_belief and not self.params.rl_into_belief:
            # the actor reads the detached copy; give it the belief with its graph instead
            demos.set((self.agent, "belief_sg"), demos.get((self.agent, "belief")))
        return demos

    def acting_metrics(self, td: TensorDictBase, agent: str) -> dict[str, torch.Tensor]:
        """The belief on a state just acted in: rendered, thresholded at 0.5, against the true
        contaminated region (held-out states when the env plays test polygons)."""
        return {"belief_iou": belief_iou(self.rendered_belief(td, agent), td[agent, "pixels"][..., 2, :, :].bool())}

    def rendered_belief(self, td: TensorDictBase, agent: str) -> torch.Tensor:
        acted = (agent, "belief") in td.keys(include_nested=True)
        states = td.select((agent, "pixels"), *([(agent, "belief")] if acted else [])).clone()
        # once it acted the encoder has run: decode and render that belief, do not encode again
        return (self.belief[1:] if acted else self.belief)(states)[agent, "belief_image"]

    def figures(self, batch: TensorDictBase, run_dir: Path) -> list[Path]:
        from pebs.plots import belief_figure

        agent = self.agent
        with torch.no_grad():
            self.belief(batch)
        path = Path(run_dir) / f"belief_{agent}.png"
        belief_figure(
            batch[agent, "pixels"].cpu().numpy(),
            batch[agent, "belief_image"].cpu().numpy(),
            path,
            title=f"{agent}: rendered belief vs true region",
        )
        return [path]


__all__ = ["SACPEBSLearner"]
