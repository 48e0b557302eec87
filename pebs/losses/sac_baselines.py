"""The paper's feed-forward SAC baselines (SPEC §7): the same SAC as ``sac_pebs``
(:mod:`pebs.losses.sac`, same settings), other inputs.

- ``sac_mlp``: the observation vector alone (the floor of every learned table);
- ``sac_mlp_lidar``: the observation plus K range readings from the own position to the
  walls (:class:`~pebs.envs.observations.LidarRanges`);
- ``sac_mlp_sampling``: the observation plus M points drawn from the player's contaminated
  region (:class:`~pebs.envs.observations.RegionPoints`), redrawn at every replay sample;
- ``sac_cnn``: PEBS's 4-layer CNN on the 3-channel image straight into SAC: no decoder,
  renderer or belief loss; the critic's loss (and the cloning loss) train the encoder, not the
  actor's (:class:`~pebs.losses.sac.ActorFromCriticSACLoss`, as SAC-AE and DrQ do). With the
  actor's loss in too, the actor drove the unbounded features to where the critics
  over-estimate: in the benchmark's first three ``sac_cnn`` trainings (d1e7f14, 1ce6a95) the
  actor's Q reached about 160 (a game's return is at most about 2) and the critic's loss
  21-27, where every other learner's stayed below 0.08.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from pebs.envs.observations import LidarRanges, RegionPoints
from pebs.envs.transforms import BeliefImages
from pebs.losses.base import adam, register_algorithm
from pebs.losses.sac import OBSERVATION_DIM, ActorFromCriticSACLoss, SACLearner
from pebs.modules.belief import BeliefEncoder


@register_algorithm("sac_mlp")
class SACMLPLearner(SACLearner):
    """SAC on ``(agent, "observation")`` alone."""


@register_algorithm("sac_mlp_lidar")
class SACMLPLidarLearner(SACLearner):
    """SAC on the observation and ``(agent, "lidar")`` ``[B, K]`` range readings."""

    @dataclass
    class Params(SACLearner.Params):
        n_rays: int = 32  # range readings K, ray k at angle 2 pi k / K from +x (count)

        def __post_init__(self):
            if self.n_rays < 1:
                raise ValueError(f"sac_mlp_lidar: n_rays={self.n_rays} must be at least 1; set algo.n_rays.")

    def input_keys(self):
        keys = [(self.agent, "lidar"), (self.agent, "observation")]
        return keys, keys, self.params.n_rays + OBSERVATION_DIM

    def input_transform(self, bank):
        return LidarRanges(bank, n_rays=self.params.n_rays, agents=(self.agent,))

    def acting_transform(self, bank):
        if bank is None:
            raise ValueError("sac_mlp_lidar acts on the map's walls: pass the env's polygon bank to policy().")
        return self.input_transform(bank)


class _Flatten(nn.Module):
    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return points.flatten(-2)


@register_algorithm("sac_mlp_sampling")
class SACMLPSamplingLearner(SACLearner):
    """SAC on the observation and M points sampled from the own contaminated region."""

    @dataclass
    class Params(SACLearner.Params):
        n_samples: int = 32  # points M drawn from the contaminated region per state (count)

        def __post_init__(self):
            if self.n_samples < 1:
                raise ValueError(
                    f"sac_mlp_sampling: n_samples={self.n_samples} must be at least 1; set algo.n_samples."
                )

    def build_inputs(self) -> None:
        agent = self.agent
        self.flatten = TensorDictModule(
            _Flatten(), in_keys=[(agent, "region_points")], out_keys=[(agent, "region_points_flat")]
        )

    def input_keys(self):
        keys = [(self.agent, "region_points_flat"), (self.agent, "observation")]
        return keys, keys, 2 * self.params.n_samples + OBSERVATION_DIM

    def input_transform(self, bank):
        # replay draws come from their own stream, apart from the acting draws
        return RegionPoints(self.env_info.resolution, self.params.n_samples, seed=self.seed + 1, agents=(self.agent,))

    def acting_transform(self, bank):
        return RegionPoints(self.env_info.resolution, self.params.n_samples, seed=self.seed, agents=(self.agent,))

    def acting_modules(self):
        return [self.flatten]

    def encode(self, td: TensorDictBase) -> TensorDictBase:
        return self.flatten(td)


@register_algorithm("sac_cnn")
class SACCNNLearner(SACLearner):
    """SAC on the observation and CNN features of ``(agent, "pixels")``, the encoder trained
    by the critic's loss (no belief supervision; see the module docstring)."""

    loss_class = ActorFromCriticSACLoss

    @dataclass
    class Params(SACLearner.Params):
        feature_dim: int = 128  # CNN feature vector size (PEBS's belief_dim)
        encoder_channels: int = 32  # conv channels of the 4-layer encoder
        encoder_lr: float = 3e-4  # Adam learning rate, encoder

    def build_inputs(self) -> None:
        p = self.params
        self.encoder = TensorDictModule(
            BeliefEncoder(self.env_info.resolution, belief_dim=p.feature_dim, channels=p.encoder_channels),
            in_keys=[(self.agent, "pixels")],
            out_keys=[(self.agent, "features")],
        )

    def input_keys(self):
        keys = [(self.agent, "features"), (self.agent, "observation")]
        return keys, keys, self.params.feature_dim + OBSERVATION_DIM

    def input_optimizers(self):
        return {"encoder": adam(self.encoder.parameters(), lr=self.params.encoder_lr)}

    def input_transform(self, bank):
        return BeliefImages(bank, self_radius_px=self.env_info.self_radius_px, agents=(self.agent,))

    def acting_modules(self):
        return [self.encoder]

    def encode(self, td: TensorDictBase) -> TensorDictBase:
        return self.encoder(td)


__all__ = ["SACMLPLearner", "SACMLPLidarLearner", "SACMLPSamplingLearner", "SACCNNLearner"]
