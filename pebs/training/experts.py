"""Scripted experts inside self-play: where they play, where they only label, what is stored.

``train.expert_share`` > 0 gives each learning side a block of the batch's sub-envs where it
meets the scripted expert of the other side (``expert_evader``, rash by default, for the
pursuer learner; ``expert_pursuer``, RLS, for the evader learner); with
``train.demonstration_games`` a cloning learner whose opponent does not learn gets a block
where its own expert plays its side (its demonstrations). ``train.expert_labels`` (DAgger)
has the expert label the moves of the cloning learner's own policy in every game it plays;
``train.imitation_anneal_from`` lowers the cloning weight to 0 over the last epochs
(:func:`imitation_scale`).
Rows are sub-env indices ``(B,)``, in fixed blocks: the pursuer's first, then the evader's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pebs.envs.pursuit_evasion import AGENTS

__all__ = ["ExpertRows", "ExpertMix", "other_agent", "imitation_scale"]


def other_agent(agent: str) -> str:
    return AGENTS[1 - AGENTS.index(agent)]


def imitation_scale(cfg: DictConfig, epoch: int) -> float:
    """The share of each cloning learner's ``algo.imitation_weight`` in epoch ``epoch`` (counted
    from 0, of ``train.epochs``): 1 up to epoch ``train.imitation_anneal_from * train.epochs``,
    then falling linearly to 0 at the last epoch; 1 throughout where it is null. The experts
    still play their share of the games: late in training the critic learns from their
    transitions and the actor no longer clones them."""
    start = cfg.train.get("imitation_anneal_from")
    if start is None:
        return 1.0
    start = float(start)
    if not 0.0 <= start < 1.0:
        raise ValueError(
            f"train.imitation_anneal_from={start:g} must be a share of train.epochs in [0, 1) (where the "
            "cloning weight starts falling to 0 at the last epoch), or null for a constant weight."
        )
    first, last = start * int(cfg.train.epochs), int(cfg.train.epochs) - 1
    if epoch <= first:
        return 1.0
    return max(0.0, (last - epoch) / (last - first)) if last > first else 0.0


class ExpertRows:
    """Which sub-envs of a training batch an expert plays or labels, per side.

    Args:
        cfg: the training config (``train.expert_share``, ``train.demonstration_games``,
            ``train.expert_labels``, ``train.imitation_anneal_from``, ``env.batch_size``).
        learning: the sides whose learner learns, in AGENTS order.
        clones: whether the learner of a learning side clones its expert (keeps demonstrations).

    ``games``: per side, the rows ``(B,)`` where that side meets the other side's expert;
    ``labels``: per side, the rows where its expert labels its own policy's moves;
    ``anneals_imitation``: whether the cloning weight falls late in training (:func:`imitation_scale`).
    """

    def __init__(self, cfg: DictConfig, learning: Sequence[str], clones: Callable[[str], bool]):
        self.batch_size = int(cfg.env.batch_size)
        self.games = self._games(cfg, list(learning), clones)
        self.labels = self._labels(cfg, list(learning), clones)
        self.anneals_imitation = self._anneals(cfg, list(learning), clones)

    def _games(self, cfg, learning, clones) -> dict[str, np.ndarray]:
        share = float(cfg.train.expert_share)
        b = self.batch_size
        if not share:
            return {}
        n = int(round(share * b))
        sides = list(learning)
        if cfg.train.demonstration_games:
            sides += [other_agent(a) for a in learning if other_agent(a) not in learning and clones(a)]
        if share < 0 or n < 1 or n * len(sides) > b:
            raise ValueError(
                f"train.expert_share={share} must give 1 to {b // len(sides)} of the "
                f"{b} sub-envs per expert block ({', '.join(sides)}); pick a share in "
                f"(0, {1 / len(sides):g}]."
            )
        if n * len(sides) == b:  # allowed (a run may want only expert games), but easy to miss
            print(
                f"note: train.expert_share={share:g} gives all {b} sub-envs to the expert blocks "
                f"({', '.join(sides)}): no sub-env plays the learners' own match-up (self-play, or "
                f"the configured opponent); a share of at most {(b - 1) // len(sides) / b:g} keeps some."
            )
        games = {}
        for k, agent in enumerate(sides):
            rows = np.zeros(b, dtype=bool)
            rows[k * n : (k + 1) * n] = True
            games[agent] = rows
        return games

    def _labels(self, cfg, learning, clones) -> dict[str, np.ndarray]:
        if not cfg.train.get("expert_labels", False):
            return {}
        labelled = {agent: self.own_rows(agent) for agent in learning if clones(agent)}
        if not labelled:
            raise ValueError(
                "train.expert_labels=true labels the states of a cloning learner, and no learner "
                "clones; set algo.imitation_weight above 0 (or train.expert_labels=false)."
            )
        return labelled

    @staticmethod
    def _anneals(cfg, learning, clones) -> bool:
        if cfg.train.get("imitation_anneal_from") is None:
            return False
        imitation_scale(cfg, 0)  # a bad share fails here, not in the last curriculum stage
        if not any(clones(agent) for agent in learning):
            raise ValueError(
                f"train.imitation_anneal_from={cfg.train.imitation_anneal_from} anneals the cloning weight, and no "
                "learner clones; set algo.imitation_weight above 0 (or train.imitation_anneal_from=null)."
            )
        return True

    def own_rows(self, agent: str) -> np.ndarray:
        """Rows ``(B,)`` where ``agent``'s own policy acts (not replaced by an expert)."""
        rows = np.ones(self.batch_size, dtype=bool)
        opponent_games = self.games.get(other_agent(agent))
        if opponent_games is not None:
            rows &= ~opponent_games
        return rows

    @property
    def in_expert_game(self) -> np.ndarray:
        """Rows ``(B,)`` where some expert plays."""
        rows = np.zeros(self.batch_size, dtype=bool)
        for played in self.games.values():
            rows |= played
        return rows

    def mix(self, cfg: DictConfig, policies: dict, env, seed: int) -> dict:
        """The collecting module of each side: its policy, or an :class:`ExpertMix` of it and
        its scripted ``expert_<side>`` where that expert plays or labels."""
        from pebs.players import build_player

        plays = {other_agent(learner_agent): rows for learner_agent, rows in self.games.items()}
        collecting = dict(policies)
        for side in AGENTS:
            if side not in plays and side not in self.labels:
                continue
            if cfg.get(f"expert_{side}") is None:
                asked = f"train.expert_share={cfg.train.expert_share}" if side in plays else "train.expert_labels=true"
                raise ValueError(
                    f"{asked} needs an expert_{side} config; "
                    f"add '{side}@expert_{side}: <player>' to the config's defaults."
                )
            expert = build_player(cfg[f"expert_{side}"], side, env, seed)
            none = np.zeros(self.batch_size, dtype=bool)
            collecting[side] = ExpertMix(side, policies[side], expert, plays.get(side, none), self.labels.get(side))
        return collecting

    def stored_rows(self, data: TensorDictBase, agents: Sequence[str], demonstrations: bool) -> np.ndarray:
        """The rows ``(B,)`` of a collected batch ``[B, T]`` a learner playing ``agents`` keeps:
        those where its own policies acted on every side it plays; with ``demonstrations`` all of
        them, each side's steps flagged ``(agent, "expert")`` ``[B, T, 1]`` where the expert played
        it or labelled it, with the expert's action at ``(agent, "expert_action")`` (where it
        played: the action played; where it only labelled: what it would have played), and
        ``(agent, "acted")`` where its own policy played (an on-policy learner learns only there)."""
        own = {agent: self.own_rows(agent) for agent in agents}
        if not demonstrations:
            return np.logical_and.reduce(list(own.values()))
        for agent, acted in own.items():
            labelled = self.labels.get(agent, np.zeros_like(acted))
            flags = torch.from_numpy(~acted | labelled).reshape(-1, 1, 1).expand(*data.shape, 1)
            data.set((agent, "expert"), flags.clone())
            data.set((agent, "acted"), torch.from_numpy(acted).reshape(-1, 1, 1).expand(*data.shape, 1).clone())
            if (agent, "expert_action") not in data.keys(True):
                data.set((agent, "expert_action"), data.get((agent, "action")))
        return np.ones(self.batch_size, dtype=bool)


class ExpertMix(TensorDictModuleBase):
    """One side of a batch: a scripted expert's action in ``rows``, the policy's elsewhere.

    Both act on the whole batch tensordict (the expert computes only the rows it plays or
    labels, see ``ScriptedPlayer.active_rows``); ``(agent, "action")`` is taken row by row.
    With ``label_rows`` (``train.expert_labels``) the expert also computes its action where
    the policy plays and writes it, unplayed, to ``(agent, "expert_action")`` ``[B, 2]``.
    """

    def __init__(self, agent: str, policy, expert, rows: np.ndarray, label_rows: np.ndarray | None = None):
        super().__init__()
        self.agent = agent
        self.policy = policy
        self.expert = expert
        self.labels = label_rows is not None and bool(label_rows.any())
        expert.active_rows = rows | label_rows if self.labels else rows
        if self.labels and hasattr(expert, "labelling_rows"):  # its stuck detection reads its own moves only
            expert.labelling_rows = label_rows & ~rows
        self.register_buffer("rows", torch.from_numpy(rows).unsqueeze(-1), persistent=False)
        self.in_keys = list(dict.fromkeys([*policy.in_keys, *expert.in_keys]))
        self.out_keys = list(policy.out_keys) + ([(agent, "expert_action")] if self.labels else [])

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        key = (self.agent, "action")
        td = self.policy(td)
        learned = td.get(key)
        td = self.expert(td)
        expert_action = td.get(key).to(learned.device)
        if self.labels:
            td.set((self.agent, "expert_action"), expert_action)
        td.set(key, torch.where(self.rows.to(learned.device), expert_action, learned))
        return td
