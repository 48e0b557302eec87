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

from pebs.baselines.steering import GeodesicSteering, check_steering
from pebs.checkpoints import checkpoint_metadata, is_export, read_modules, read_weights, resolve_checkpoint, run_of
from pebs.config import EnvConfig
from pebs.envs.polygon_bank import PolygonBank
from pebs.losses.base import EnvInfo, Learner, make_learner
from pebs.runs import player_training_setup

__all__ = [
    "LearnedPlayer",
    "learner_from_checkpoint",
    "load_learner_state",
    "shape_mismatch",
    "recurrent_interval_note",
]


def shape_mismatch(expected: dict, saved: dict) -> str:
    """First difference between two state dicts' keys or shapes ('' when they fit)."""
    missing = sorted(set(expected) - set(saved))
    unexpected = sorted(set(saved) - set(expected))
    if missing:
        return f"'{missing[0]}' is missing"
    if unexpected:
        return f"'{unexpected[0]}' is unexpected"
    for key, tensor in expected.items():
        if tuple(tensor.shape) != tuple(saved[key].shape):
            return f"'{key}' has shape {tuple(saved[key].shape)} but the config makes {tuple(tensor.shape)}"
    return ""


def load_learner_state(learner: Learner, checkpoint: str | Path, component: str, frozen: bool = False) -> None:
    """Load the networks saved as ``component`` of a checkpoint into ``learner`` (shapes must fit).

    An exported player holds only the acting networks: it loads into an acting-only learner,
    or into a full one that stays ``frozen`` (it only acts; its critics keep their initial
    values and are never used)."""
    path = resolve_checkpoint(checkpoint)
    if is_export(path):
        saved = read_weights(path, component)
        if not (learner.acting_only or frozen):
            raise ValueError(
                f"'{path}' is an exported player: it holds only what acts, so it can play or "
                f"be a frozen opponent but not train further; warm-start from its run dir."
            )
        mismatch = shape_mismatch(learner.acting_state_dict(), saved)
        if mismatch:
            raise ValueError(
                f"exported player '{path}' does not fit the {learner.name} networks of the "
                f"{component}: {mismatch}; use the algo settings it was trained with."
            )
        learner.load_state_dict(saved, strict=False)  # what acting reads; the rest is never used
        return
    saved = read_modules(path, component)
    expected = learner.state_dict()
    if learner.acting_only:  # a player without critics: the policies' part of the saved networks
        saved = {k: v for k, v in saved.items() if k in expected}
    mismatch = shape_mismatch(expected, saved)
    if mismatch:
        raise ValueError(
            f"checkpoint '{path}' does not fit the {learner.name} networks of the {component}: "
            f"{mismatch}; use the algo settings it was trained with."
        )
    learner.load_state_dict(saved)


def learner_from_checkpoint(
    checkpoint: str | Path,
    agent: str,
    env_info: EnvInfo | None = None,
    algo: str | None = None,
    acting_only: bool = False,
) -> tuple[Learner, dict]:
    """The learner that played ``agent`` in a checkpoint, rebuilt from its own metadata and
    loaded; returns it and the metadata. ``algo``: the algorithm the caller expects (an
    error when the checkpoint's differs); ``env_info``: defaults to the checkpoint's;
    ``acting_only``: build only its policies (see :class:`~pebs.losses.base.Learner`)."""
    path = resolve_checkpoint(checkpoint)
    meta = checkpoint_metadata(path)
    player = meta["players"].get(agent)
    if player is None:
        raise ValueError(
            f"checkpoint '{path}' holds no {agent} (it has {sorted(meta['players'])}); "
            f"pick a run that trained the {agent}."
        )
    name = player["algo"]["name"]
    if algo is not None and algo != name:
        raise ValueError(
            f"checkpoint '{path}' holds a {name} {agent} but {agent}.algo={algo}; "
            f"drop {agent}.algo (the checkpoint says which algorithm it is) or pick a {algo} run."
        )
    if env_info is None:
        env_info = EnvInfo.from_saved(meta["env"])
    component = player.get("learner", agent)
    learner_agents = tuple(player.get("learner_agents", (agent,)))
    learner = make_learner(player["algo"], learner_agents, env_info, acting_only=acting_only)
    load_learner_state(learner, path, component)
    return learner, meta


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
        self.agent = agent
        self.exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        self.learner, _ = learner_from_checkpoint(path, agent, algo=algo, acting_only=True)
        self.learner.eval()
        self.policy = self.learner.policy(agent, bank)
        self.in_keys = list(self.policy.in_keys)
        self.out_keys = list(self.policy.out_keys)
        run = run_of(path)
        self.train_seed, self.training = player_training_setup(path)
        self.step = meta.get("epoch")
        self.label = f"{self.learner.name}@{run}" + (f" (epoch {self.step})" if self.step is not None else "")
        self.checkpoint = str(path)
        self.measure = metrics  # the acting metrics cost a PEBS player its decoder and renderer every move
        self._metric_sums: dict[str, float] = {}
        self._metric_counts: dict[str, int] = {}
        self.trained_action_repeat = int(meta["env"].get("action_repeat", 1))
        # the run's train.play_action_repeat (older checkpoints: the interval it was trained at)
        saved_repeat = int(meta.get("play_action_repeat") or self.trained_action_repeat)
        self.action_repeat = int(saved_repeat if action_repeat is None else action_repeat)
        if self.action_repeat < 1:
            raise ValueError(f"{agent}.action_repeat={self.action_repeat} must be at least 1.")
        if self.learner.recurrent and self.action_repeat != self.trained_action_repeat:
            note = recurrent_interval_note(
                agent, self.learner.name, path, self.action_repeat, self.trained_action_repeat
            )
            print(f"note: {note}")
        self._held_action: torch.Tensor | None = None
        self._moves_since_decision: torch.Tensor | None = None
        # the run's train.play_steering (older checkpoints: straight, as trained)
        self.steering = check_steering(steering or meta.get("play_steering") or "straight", f"{agent}.steering")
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
