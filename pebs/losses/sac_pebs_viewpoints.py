"""SAC-PEBS that also reads the map's viewpoints: ``sac_pebs_viewpoints`` (issue 29, beyond the paper).

The planner pursuer (:mod:`pebs.baselines.planner`) catches the rash evader in every test game
by scoring the map's fixed viewpoints (reflex corners inset, triangle centroids) by the pixels
of its contaminated region C each clears per geodesic move. A PEBS pursuer has to learn that
computation from pixels; nine levers on how it is trained left it at about 0.70. This learner
gives its actor and critics the computation's first step as input, next to the PEBS belief and
the observation: :class:`~pebs.envs.observations.ViewpointInputs`, the ``n_viewpoints`` best
viewpoints by pixels of C cleared per move, each with the step one decision takes towards it
along the shortest path, what it clears and how far it is (``[M, 8]``, flattened).

What it reads is the player's own information (its region C, which the env renders as the
images' third channel, and its position) and the map (public: its viewpoints and what each
sees): no opponent state, so it is a player of the same game. It is not the planner: no
lookahead, no memory of what this round cleared, no fixed route; the policy still chooses
its target point, and SAC and the cloning loss (of the planner's moves) train it. The inputs
cost about 0.35 ms a state, and replay would describe 8 times the states the env does an epoch, so the env
computes them (an env transform) and the replay buffer stores them with each transition.

``round_memory=true`` adds the planner's memory: :class:`~pebs.envs.observations.RoundMemory`
keeps the pixels the player cleared in this round, and each viewpoint also says what it clears
that the round never cleared (the planner without that memory catches rash in 0.750 of Table
III's games, with it in all of them).
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from pebs.envs.observations import ROUND_FEATURES, VIEWPOINT_FEATURES, RoundMemory, ViewpointInputs
from pebs.losses.base import register_algorithm
from pebs.losses.sac_pebs import SACPEBSLearner


@register_algorithm("sac_pebs_viewpoints")
class SACPEBSViewpointsLearner(SACPEBSLearner):
    """SAC on the PEBS belief, the map's best viewpoints and the observation (see the module docstring)."""

    @dataclass
    class Params(SACPEBSLearner.Params):
        n_viewpoints: int = 8  # viewpoints M the policy reads, best first by pixels of C cleared per move (count)
        round_memory: bool = False  # also remember what the round cleared (RoundMemory, 2 more columns)

        def __post_init__(self):
            if self.n_viewpoints < 1:
                raise ValueError(
                    f"sac_pebs_viewpoints: n_viewpoints={self.n_viewpoints} must be at least 1; set algo.n_viewpoints."
                )

    def build_inputs(self) -> None:
        super().build_inputs()
        agent = self.agent
        self.flatten_viewpoints = TensorDictModule(
            nn.Flatten(-2), in_keys=[(agent, "viewpoints")], out_keys=[(agent, "viewpoints_flat")]
        )

    def input_keys(self):
        keys, _, size = super().input_keys()
        belief, observation = keys
        keys = [belief, (self.agent, "viewpoints_flat"), observation]
        return keys, keys, size + self.params.n_viewpoints * self.n_viewpoint_features

    @property
    def n_viewpoint_features(self) -> int:
        """Columns per viewpoint of ``(agent, "viewpoints")``."""
        return len(VIEWPOINT_FEATURES) + (len(ROUND_FEATURES) if self.params.round_memory else 0)

    def env_transforms(self, agent: str) -> list:
        # the step towards a viewpoint walks one trained decision, wherever the player plays
        memory = [RoundMemory(agents=(agent,))] if self.params.round_memory else []
        return [
            *memory,
            ViewpointInputs(
                n_viewpoints=self.params.n_viewpoints,
                decision_moves=self.env_info.action_repeat,
                agents=(agent,),
                round_memory=self.params.round_memory,
            ),
        ]

    def stored_keys(self):
        agent = self.agent
        return [*super().stored_keys(), (agent, "viewpoints"), ("next", agent, "viewpoints")]

    def acting_modules(self):
        return [*super().acting_modules(), self.flatten_viewpoints]

    def encode(self, td: TensorDictBase) -> TensorDictBase:
        return self.flatten_viewpoints(super().encode(td))


__all__ = ["SACPEBSViewpointsLearner"]
