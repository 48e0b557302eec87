"""Learned players: a policy trained by ``pebs-train``, loaded from a checkpoint, for either side.

``pebs-eval pursuer=learned pursuer.checkpoint=PATH``: PATH is a checkpoint directory
(``.../checkpoints/epoch_...``) or a run dir (its latest checkpoint is used). The networks
are rebuilt from the checkpoint's own metadata (algo config, resolution), so a player
needs no training config. It samples its SAC policy as in training (``play_episodes`` seeds
torch's generator with the evaluation seed, so the numbers repeat); ``deterministic=true`` acts with
the tanh of the Gaussian's mean instead, which plays worse: the mean target of a broad
policy often lies behind a wall, and a step towards it stops there (README).

A player trained with ``env.action_repeat=k`` decided every k moves; it keeps that decision
interval here (it holds its target point for k moves, restarting at each episode's first
step), so a k = 1 evaluation env plays it exactly as it was trained. ``action_repeat``
overrides the interval saved in the checkpoint.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.checkpoint import Checkpoint, CheckpointRotation
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pebs.config import EnvConfig
from pebs.envs.polygon_bank import PolygonBank
from pebs.modules.belief import belief_iou


def build_learner(algo_cfg, agent: str, resolution: int):
    """Instantiate the ``algo`` group's learner class for one player."""
    params = dict(algo_cfg)
    learner_class = hydra.utils.get_class(params.pop("_target_"))
    return learner_class(agent=agent, resolution=resolution, **params)


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint directory from a checkpoint path or a run dir; clear errors otherwise."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint '{path}' does not exist; give a checkpoint dir or a pebs-train run dir.")
    if (path / "manifest.json").exists():
        return path
    for candidate in (path / "checkpoints", path):
        if candidate.is_dir():
            latest = CheckpointRotation(candidate, keep_last=1_000_000, prefix="epoch").latest()
            if latest is not None:
                return latest
    raise FileNotFoundError(f"'{path}' holds no pebs-train checkpoint (no checkpoints/epoch_* with a manifest.json).")


def checkpoint_metadata(path: Path) -> dict:
    try:
        manifest = json.loads((path / "manifest.json").read_text())
        return manifest["metadata"]
    except (OSError, ValueError, KeyError) as error:
        raise ValueError(f"checkpoint '{path}' has no readable manifest.json metadata ({error}).") from None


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


class LearnedPlayer(TensorDictModuleBase):
    """A trained policy as a player: reads pixels and observation, writes the action."""

    needs_full_visibility = False

    def __init__(self, agent: str, bank: PolygonBank, env_config: EnvConfig, seed: int = 0,
                 checkpoint: str | None = None, frozen: bool = True, deterministic: bool = False,
                 action_repeat: int | None = None):
        super().__init__()
        if not checkpoint:
            raise ValueError(f"{agent}=learned needs {agent}.checkpoint=PATH (a checkpoint dir or a pebs-train run dir).")
        path = resolve_checkpoint(checkpoint)
        meta = checkpoint_metadata(path)
        if agent not in meta.get("agents", []):
            raise ValueError(f"checkpoint '{path}' holds no {agent} (it has {meta.get('agents')}); "
                             f"pick a run that trained the {agent}.")
        if int(meta["resolution"]) != env_config.resolution:
            raise ValueError(f"checkpoint '{path}' was trained at resolution {meta['resolution']} but "
                             f"env.resolution={env_config.resolution}; set env.resolution={meta['resolution']}.")
        self.agent = agent
        self.exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        self.learner = build_learner(meta["algo"], agent, env_config.resolution)
        self.load_into(self.learner, path, agent)
        self.learner.eval()
        self.policy = self.learner.policy()
        self.in_keys = list(self.policy.in_keys)
        self.out_keys = list(self.policy.out_keys)
        self._iou_sum = 0.0
        self._iou_count = 0
        self.action_repeat = int(meta.get("action_repeat", 1) if action_repeat is None else action_repeat)
        if self.action_repeat < 1:
            raise ValueError(f"{agent}.action_repeat={self.action_repeat} must be at least 1.")
        self._held_action: torch.Tensor | None = None
        self._moves_since_decision: torch.Tensor | None = None

    @staticmethod
    def load_into(learner, checkpoint: str | Path, agent: str) -> None:
        """Load ``agent``'s networks from a checkpoint into ``learner`` (shapes must fit)."""
        path = resolve_checkpoint(checkpoint)
        holder = {}

        class _Capture:
            def state_dict(self):
                return {}

            def load_state_dict(self, state):
                holder["state"] = state

        Checkpoint(**{agent: _Capture()}).load(path, components=[agent], map_location="cpu", strict="error")
        saved = holder["state"]["modules"]
        mismatch = shape_mismatch(learner.state_dict(), saved)
        if mismatch:
            raise ValueError(f"checkpoint '{path}' does not fit the {agent}'s networks: {mismatch}; "
                             f"use the algo settings it was trained with.")
        learner.load_state_dict(saved)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        with set_exploration_type(self.exploration), torch.no_grad():
            td = self.policy(td)
            if self.action_repeat > 1:
                self._hold(td)
            # the belief on every state it acts in: rendered, thresholded at 0.5, against the
            # true contaminated region (held-out states when the env plays test polygons)
            decoded = self.learner.belief[1:](td.select((self.agent, "belief"), (self.agent, "pixels")).clone())
            iou = belief_iou(decoded[self.agent, "belief_image"], td[self.agent, "pixels"][..., 2, :, :].bool())
            self._iou_sum += float(iou.sum())
            self._iou_count += iou.numel()
        return td

    def _hold(self, td: TensorDictBase) -> None:
        """Keep the previous target where the decision interval has not run out."""
        key = (self.agent, "action")
        action = td.get(key)
        first = td.get("is_init").reshape(-1)
        if self._held_action is None or self._held_action.shape != action.shape:
            self._held_action = action.clone()
            self._moves_since_decision = torch.zeros(action.shape[0], dtype=torch.long, device=action.device)
            first = torch.ones_like(first)
        decide = first | (self._moves_since_decision % self.action_repeat == 0)
        self._held_action = torch.where(decide.unsqueeze(-1), action, self._held_action)
        self._moves_since_decision = torch.where(decide, 1, self._moves_since_decision + 1)
        td.set(key, self._held_action.clone())

    @property
    def belief_iou(self) -> float | None:
        """Mean belief IoU over every state this player has acted in (None before acting)."""
        return self._iou_sum / self._iou_count if self._iou_count else None
