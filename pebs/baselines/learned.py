"""Learned players: a policy trained by ``pebs-train``, loaded from a checkpoint, for either side.

``pebs-eval pursuer=learned pursuer.checkpoint=PATH``: PATH is a checkpoint directory
(``.../checkpoints/epoch_...``), a run dir (its latest checkpoint is used) or an exported
player (safetensors weights and a ``player.json``); :mod:`pebs.checkpoints` reads both. Checkpoints
describe themselves (:func:`~pebs.checkpoints.checkpoint_metadata`): each side's algorithm and parameters,
the env settings its policy depends on (resolution, decision interval) and the code's
commit, so a player is rebuilt through the algorithm registry without being told ``algo=``.
It samples its SAC policy as in training (``play_episodes`` seeds torch's generator with the
evaluation seed, so the numbers repeat); ``deterministic=true`` acts with the tanh of the
Gaussian's mean instead, which plays worse: the mean target of a broad policy often lies
behind a wall, and a step towards it stops there (docs/players.md).

A player trained with ``env.action_repeat=k`` decided every k moves; it keeps that decision
interval here (it holds its target point for k moves, restarting at each episode's first
step), so a k = 1 evaluation env plays it exactly as it was trained, unless its run set
``train.play_action_repeat`` (saved in the checkpoint): then it decides at that interval
(``pebs_quick``: trained every 6 moves, plays every move, which captures the rash evader
in 0.63 of the games instead of 0.38; docs/notes/2026-12-16-what-makes-the-pursuer-learn.md). ``action_repeat`` overrides both,
also for a recurrent player (``sac_cnn_rnn``, ``sac_pebs_rnn``), whose GRU memory steps once a
decision, so another interval changes what its memory sees between two steps: it plays, and
says in a ``note:`` line the interval it was trained at (``pebs_quick``: trained every 6
moves, played every move).

``steering`` says how its target point is played (:mod:`pebs.baselines.steering`):
``straight``, the env's action as in training, or ``geodesic``, a waypoint walked to along
the shortest path in W; null takes the run's ``train.play_steering`` (saved in the
checkpoint; straight for older ones).

``metrics=false`` (``+pursuer.metrics=false``; not in the group file, so that plans made
before it stay the same) skips the learner's acting metrics (PEBS: its belief IoU, a decoder
and renderer pass every move), e.g. for the demo.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pebs.baselines.steering import GeodesicSteering
from pebs.checkpoints import checkpoint_metadata, learner_from_checkpoint, play_settings, resolve_checkpoint, run_of
from pebs.config import EnvConfig
from pebs.envs.polygon_bank import PolygonBank
from pebs.losses.base import Learner
from pebs.runs import player_training_setup
from pebs.world.navigation import check_steering

__all__ = ["LearnedPlayer", "recurrent_interval_note"]


def _moves(k: int) -> str:
    return "every move" if k == 1 else f"every {k} moves"


def recurrent_interval_note(agent: str, name: str, path: Path, plays: int, trained: int) -> str:
    """The sentence a recurrent player says when it decides at another interval than it was
    trained at: its memory then steps at a cadence it never learned."""
    return (
        f"the {name} {agent} of '{path}' was trained deciding {_moves(trained)} and plays deciding "
        f"{_moves(plays)}; its GRU memory steps once a decision, so it now steps at a cadence it never "
        f"learned ({agent}.action_repeat={trained} plays it as trained)."
    )


class LearnedPlayer(TensorDictModuleBase):
    """A trained policy as a player: reads what its policy reads, writes the action.

    ``label`` names it in tables (``"sac_cnn@runs/train/..."``) and ``step`` is the
    checkpoint's epoch.
    """

    needs_full_visibility = False

    def __init__(
        self,
        agent: str,
        bank: PolygonBank,
        env_config: EnvConfig,
        seed: int = 0,
        checkpoint: str | None = None,
        frozen: bool = True,
        deterministic: bool = False,
        action_repeat: int | None = None,
        algo: str | None = None,
        params: dict | None = None,
        steering: str | None = None,
        metrics: bool = True,
    ):
        super().__init__()
        if not checkpoint:
            raise ValueError(
                f"{agent}=learned needs {agent}.checkpoint=PATH (a checkpoint dir or a pebs-train run dir)."
            )
        path = resolve_checkpoint(checkpoint)
        meta = checkpoint_metadata(path)
        resolution = int(meta["env"]["resolution"])
        if resolution != env_config.resolution:
            raise ValueError(
                f"checkpoint '{path}' was trained at resolution {resolution} but "
                f"env.resolution={env_config.resolution}; set env.resolution={resolution}."
            )
        if params:
            raise ValueError(
                f"{agent}.params applies to training; a {agent} loaded from '{path}' keeps the "
                f"parameters it was trained with."
            )
        learner, _ = learner_from_checkpoint(path, agent, algo=algo, acting_only=True)
        learner.eval()
        run = run_of(path)
        self.train_seed, self.training_setup = player_training_setup(path)
        self.step = meta.get("epoch")
        self.label = f"{learner.name}@{run}" + (f" (epoch {self.step})" if self.step is not None else "")
        self.checkpoint = str(path)
        self.trained_action_repeat = int(meta["env"].get("action_repeat", 1))
        action_repeat, steering = play_settings(meta, action_repeat, steering)
        if action_repeat < 1:
            raise ValueError(f"{agent}.action_repeat={action_repeat} must be at least 1.")
        if learner.recurrent and action_repeat != self.trained_action_repeat:
            note = recurrent_interval_note(agent, learner.name, path, action_repeat, self.trained_action_repeat)
            print(f"note: {note}")
        self.trained_steering = str(meta["env"].get("steering", "straight"))  # how the env walked its targets
        if self.trained_steering == "geodesic" and steering != "geodesic":
            print(
                f"note: the {agent} of '{path}' was trained with env.steering=geodesic (its targets are "
                f"waypoints) but plays with {agent}.steering={steering}; set {agent}.steering=geodesic "
                f"to play it as it was trained."
            )
        self._play(agent, learner, bank, env_config, deterministic, action_repeat, steering, metrics)

    @classmethod
    def from_learner(
        cls,
        agent: str,
        learner: Learner,
        bank: PolygonBank,
        env_config: EnvConfig,
        steering: str = "straight",
        action_repeat: int = 1,
    ) -> LearnedPlayer:
        """The player of a learner in training (the trainer's evaluations): it samples its policy
        every ``action_repeat`` moves of the env it plays in, as ``pebs-eval`` plays a checkpoint,
        its target played by ``steering``, without acting metrics."""
        player = cls.__new__(cls)
        TensorDictModuleBase.__init__(player)
        player.train_seed, player.training_setup, player.step, player.checkpoint = None, None, None, None
        player.label = learner.name
        player.trained_action_repeat = learner.env_info.action_repeat
        player._play(agent, learner, bank, env_config, False, action_repeat, steering, metrics=False)
        return player

    def _play(self, agent, learner, bank, env_config, deterministic, action_repeat, steering, metrics) -> None:
        """Set up acting: ``learner``'s policy for ``agent``, deciding every ``action_repeat``
        moves, its target played by ``steering``; ``metrics``: measure its acting metrics."""
        self.agent = agent
        self.learner = learner
        self.exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        self.policy = learner.policy(agent, bank)
        self.in_keys = list(self.policy.in_keys)
        self.out_keys = list(self.policy.out_keys)
        self.measure = metrics  # the acting metrics cost a PEBS player its decoder and renderer every move
        self._metric_sums: dict[str, float] = {}
        self._metric_counts: dict[str, int] = {}
        self.action_repeat = int(action_repeat)
        self._held_action: torch.Tensor | None = None
        self._moves_since_decision: torch.Tensor | None = None
        self.steering = check_steering(steering, f"{agent}.steering")
        self._steer = GeodesicSteering(agent, bank, env_config) if self.steering == "geodesic" else None

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        with set_exploration_type(self.exploration), torch.no_grad():
            if self.action_repeat > 1:
                decide = self._decisions(td)
                # state the policy carries to the next step (a recurrent state) moves only on a
                # decision, as in training, where one env-step was one decision
                carried = {
                    key: td.get(key[1:]).clone()
                    for key in self.policy.out_keys
                    if isinstance(key, tuple) and key[0] == "next" and key[1:] in self.policy.in_keys
                }
                td = self.policy(td)
                self._hold(td, decide)
                for key, before in carried.items():
                    after = td.get(key)
                    rows = decide.reshape(-1, *([1] * (after.ndim - 1)))
                    td.set(key, torch.where(rows, after, before.to(after.device)))
            else:
                td = self.policy(td)
            if self._steer is not None:
                td = self._steer(td)
            for key, values in (self.learner.acting_metrics(td, self.agent) if self.measure else {}).items():
                self._metric_sums[key] = self._metric_sums.get(key, 0.0) + float(values.sum())
                self._metric_counts[key] = self._metric_counts.get(key, 0) + values.numel()
        return td

    def _decisions(self, td: TensorDictBase) -> torch.Tensor:
        """Rows ``[B]`` (bool) that decide this move: an episode's first, then every k-th."""
        first = td.get("is_init").reshape(-1)
        if self._moves_since_decision is None or self._moves_since_decision.shape != first.shape:
            self._moves_since_decision = torch.zeros(first.shape[0], dtype=torch.long, device=first.device)
            self._held_action = None
            return torch.ones_like(first)
        return first | (self._moves_since_decision.to(first.device) % self.action_repeat == 0)

    def _hold(self, td: TensorDictBase, decide: torch.Tensor) -> None:
        """Keep the previous target where the decision interval has not run out."""
        key = (self.agent, "action")
        action = td.get(key)
        decide = decide.to(action.device)
        if self._held_action is None:
            self._held_action = action.clone()
        self._held_action = torch.where(decide.unsqueeze(-1), action, self._held_action)
        self._moves_since_decision = torch.where(decide, 1, self._moves_since_decision.to(action.device) + 1)
        td.set(key, self._held_action.clone())

    @torch.no_grad()
    def rendered_belief(self, pixels: np.ndarray) -> np.ndarray | None:
        """The belief it renders on states given by its images ``pixels`` ``(K, 3, R, R)`` (as
        the env writes them): ``(K, R, R)`` in [0, 1], or None for a player without a belief."""
        device = next(self.learner.parameters()).device
        states = TensorDict({(self.agent, "pixels"): torch.as_tensor(pixels, device=device)}, batch_size=[len(pixels)])
        image = self.learner.rendered_belief(states, self.agent)
        return None if image is None else image.cpu().numpy()

    def env_transforms(self) -> list:
        """Transforms its policy needs in the env it plays in (a recurrent policy's primer)."""
        return self.learner.env_transforms(self.agent)

    @property
    def metrics(self) -> dict[str, float]:
        """Mean of each of the learner's acting metrics over every state this player acted in."""
        return {k: self._metric_sums[k] / self._metric_counts[k] for k in self._metric_sums if self._metric_counts[k]}

    @property
    def belief_iou(self) -> float | None:
        """Mean belief IoU over every state this player has acted in (None before acting, or
        for an algorithm without a belief)."""
        return self.metrics.get("belief_iou")
