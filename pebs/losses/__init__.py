"""Objectives: the learner seam (:mod:`pebs.losses.base`), SAC and its learners.

Importing the package registers every algorithm (``sac_pebs``, ``sac_mlp``,
``sac_mlp_lidar``, ``sac_mlp_sampling``, ``sac_cnn``, ``sac_cnn_rnn``, ``sac_pebs_rnn``,
``sac_pebs_viewpoints``, ``sac_pebs_viewpoint_anchors``, ``maddpg``, ``ippo``) and stores their Hydra schemas.
"""

from pebs.losses import (  # noqa: F401  (register the algorithms)
    ippo,
    maddpg,
    sac_baselines,
    sac_pebs,
    sac_pebs_rnn,
    sac_pebs_viewpoint_anchors,
    sac_pebs_viewpoints,
    sac_recurrent,
)
from pebs.losses.base import ALGORITHMS, EnvInfo, Learner, make_learner, register_algorithm

__all__ = ["ALGORITHMS", "EnvInfo", "Learner", "make_learner", "register_algorithm"]
