"""The viewpoint pursuer whose policy's components sit on its candidate steps:
``sac_pebs_viewpoint_anchors`` (issue 29, beyond the paper).

:mod:`pebs.losses.sac_pebs_viewpoints` gives the policy the step one decision takes towards each
of the map's 8 best viewpoints (by pixels of C cleared per move). On the last curriculum stage's
polygons 75 % of the planner's labels lie within 0.01 of one of those steps, yet a policy that
reads them, with one TanhNormal or a mixture of 4, puts its mean on one in under 5 % of the
states: an MLP has to reproduce a point it is given as an input, exactly, from a choice among
eight. This learner makes the choice the policy's: a mixture of ``n_viewpoints + 1``
TanhNormals, one centred on each candidate step (plus a learned correction of at most a few
hundredths) and one free component centred on the own position
(:func:`~pebs.modules.actor_critic.make_anchored_actor`); a row without a viewpoint gets no
weight. The weights, corrections and scales are what SAC and the cloning loss train. A sample
(how the players play) draws a candidate by its weight; the deterministic action is the
heaviest candidate's step.
"""

from __future__ import annotations

from dataclasses import dataclass

from pebs.envs.observations import VIEWPOINT_FEATURES
from pebs.losses.base import register_algorithm
from pebs.losses.sac_pebs_viewpoints import SACPEBSViewpointsLearner
from pebs.modules.actor_critic import make_anchored_actor


@register_algorithm("sac_pebs_viewpoint_anchors")
class SACPEBSViewpointAnchorsLearner(SACPEBSViewpointsLearner):
    """``sac_pebs_viewpoints`` with a policy anchored on its viewpoint steps (see the module docstring)."""

    @dataclass
    class Params(SACPEBSViewpointsLearner.Params):
        free_components: int = 1  # components centred on the own position, beside the n_viewpoints anchored ones

        def __post_init__(self):
            super().__post_init__()
            if self.free_components < 1:
                raise ValueError(
                    f"sac_pebs_viewpoint_anchors: free_components={self.free_components} must be at least 1 "
                    f"(the policy of a state without viewpoints); set algo.free_components."
                )
            if self.policy_components != 1 or self.actor_relative:
                raise ValueError(
                    f"sac_pebs_viewpoint_anchors: its components are the viewpoints' steps plus free_components "
                    f"centred on the own position, so policy_components={self.policy_components} and "
                    f"actor_relative={self.actor_relative} do not apply; leave them at 1 and false."
                )

    def build_actor(self, actor_keys: list, in_features: int):
        return make_anchored_actor(
            self.agent,
            actor_keys,
            anchor_key=(self.agent, "viewpoints"),
            n_anchors=self.params.n_viewpoints,
            point_columns=[VIEWPOINT_FEATURES.index("step_x"), VIEWPOINT_FEATURES.index("step_y")],
            valid_column=VIEWPOINT_FEATURES.index("valid"),
            in_features=in_features,
            hidden=self.params.hidden,
            free=self.params.free_components,
        )


__all__ = ["SACPEBSViewpointAnchorsLearner"]
