"""Self-play training (SPEC §7): two learners, a TorchRL Collector, a polygon curriculum.

One epoch = ``train.frames_per_epoch`` env-steps collected by the ``Collector`` (both
players acting), stored in each learner's replay buffer as compact transitions (bit-packed
regions, positions, polygon index: a few KB each; images are rendered at sampling time),
then ``train.updates_per_epoch`` gradient updates per learner.

A side is *learned* (``pursuer=learned``, its algorithm ``pursuer.algo`` or the ``algo``
group's, optionally initialised from a checkpoint and optionally ``frozen``) or *scripted*
(``pursuer=rls``, ...): scripted and frozen sides act but do not learn, which is how the
two-step expert schedule trains one player against a fixed opponent. The trainer speaks
only the learner seam (:class:`pebs.losses.base.Learner`): the keys a learner's transitions
store, the transform computing its inputs at sampling, its sampler and batch size, the
transforms its policies need in the env, ``update``, its policies (exploring ones to
collect), its training state, figures. A learner trains one side, or both when its algorithm
owns both (``maddpg``: one learner, one buffer, both players' transitions); learners,
buffers, update counters and checkpoint components are keyed ``"pursuer"``, ``"evader"``
or ``"pursuer+evader"`` (:func:`learner_key`). ``train.expert_share`` > 0 mixes experts into self-play instead: in that share of
the sub-envs the pursuer learner meets the scripted ``expert_evader`` (rash by default) and,
in another block of the same size, the evader learner meets ``expert_pursuer`` (RLS); each
learner stores only the transitions its own policy played, and those games are logged as
``<player>/average_return_vs_expert`` and ``<player>/capture_rate_vs_expert`` (share ending
in a capture).

Everything lives in the Hydra run dir: ``checkpoints/`` (TorchRL ``Checkpoint`` +
``CheckpointRotation``, atomic), ``progress.json``, CSV / W&B (offline) / TensorBoard logs,
``learning_curves.png`` and ``belief.png``. ``resume=true`` in the same run dir continues
from the latest checkpoint: models, optimisers, counters, curriculum stage, RNG states.
The replay buffers are not checkpointed (hundreds of MB); a resumed run refills them
(``train.min_buffer``) before updating again.
"""

from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.checkpoint import Checkpoint, GlobalRNGState
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from pebs.baselines.learned import load_learner_state
from pebs.baselines.steering import GeodesicSteering, check_steering
from pebs.checkpoints import checkpoint_rotation
from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.evaluation import play_episodes, summarize
from pebs.io import atomic_write_json, atomic_write_text, code_commit
from pebs.losses.base import EnvInfo, algorithm_class, make_learner
from pebs.players import build_player, is_learned, side_algorithm_config


def stage_reflex(cfg: DictConfig, epoch: int) -> int:
    """Reflex vertices of the curriculum stage at ``epoch`` (SPEC §4)."""
    t = cfg.train
    stages = epoch // t.curriculum_every if t.curriculum_every > 0 else 0
    return min(t.curriculum_start + stages * t.curriculum_increment, t.curriculum_max)


class _StateDict:
    """Adapts a getter/setter pair to the ``state_dict`` protocol of TorchRL's Checkpoint."""

    def __init__(self, get, set_):
        self._get, self._set = get, set_

    def state_dict(self):
        return self._get()

    def load_state_dict(self, state):
        self._set(state)


class Trainer:
    """Owns the env, the collector, the learners, their buffers, loggers and checkpoints."""

    def __init__(self, cfg: DictConfig, run_dir: Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.device = torch.device(cfg.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device=cuda but no CUDA device is available; use device=cpu")
        play_every = cfg.train.get("play_action_repeat")
        if play_every is not None and int(play_every) < 1:
            raise ValueError(
                f"train.play_action_repeat={play_every} must be at least 1 (moves per decision), "
                "or null for env.action_repeat."
            )
        # the interval the players decide at when they play (pebs-eval and the evaluations here),
        # which may be shorter than the one they train at: docs/algorithms.md, what pebs_quick adds
        self.play_action_repeat = int(play_every or cfg.env.action_repeat)
        self.play_steering = check_steering(cfg.train.get("play_steering", "straight"), "train.play_steering")
        torch.manual_seed(cfg.train.seed)
        np.random.seed(cfg.train.seed)
        with open_dict(cfg):
            cfg.env.n_reflex = stage_reflex(cfg, 0)
            cfg.env.n_reflex_max = None
            cfg.env.seed = cfg.train.seed
        self.env = make_env(cfg.env)
        self.bank = self.env.base_env.bank
        self.env_info = EnvInfo.from_env_config(cfg.env)
        self.sides: dict = {}  # every learned side's learner, frozen ones too (they are saved), by side
        self.learners: dict = {}  # the learners that learn, by learner_key
        self._build_learners()
        policies = {}
        for agent in AGENTS:
            if agent in self.sides:
                learner = self.sides[agent]
                learning = learner_key(learner) in self.learners
                policies[agent] = (
                    learner.exploration_policy(agent, self.bank) if learning else learner.policy(agent, self.bank)
                )
                for transform in learner.env_transforms(agent):
                    self.env.append_transform(transform)
            else:
                policies[agent] = build_player(cfg[agent], agent, self.env, cfg.train.seed + AGENTS.index(agent))
        self.expert_games = self._expert_games()
        self.label_rows = self._label_rows()
        # per side, the rows where its expert plays it (the other side's expert games) and the
        # rows where it only labels the moves of that side's own policy (train.expert_labels)
        plays = {other_agent(learner_agent): rows for learner_agent, rows in self.expert_games.items()}
        collecting = dict(policies)
        for side in AGENTS:
            if side not in plays and side not in self.label_rows:
                continue
            if cfg.get(f"expert_{side}") is None:
                asked = f"train.expert_share={cfg.train.expert_share}" if side in plays else "train.expert_labels=true"
                raise ValueError(
                    f"{asked} needs an expert_{side} config; "
                    f"add '{side}@expert_{side}: <player>' to the config's defaults."
                )
            expert = build_player(cfg[f"expert_{side}"], side, self.env, cfg.train.seed + 10)
            none = np.zeros(cfg.env.batch_size, dtype=bool)
            collecting[side] = ExpertMix(side, policies[side], expert, plays.get(side, none), self.label_rows.get(side))
        self.policy = TensorDictSequential(collecting["pursuer"], collecting["evader"])
        self.buffers = {
            key: TensorDictReplayBuffer(
                storage=LazyTensorStorage(cfg.train.buffer_size, device="cpu"),
                sampler=learner.make_sampler(),
                transform=learner.input_transform(self.bank),
            )
            for key, learner in self.learners.items()
        }
        self.epoch = 0
        self.env_steps = 0
        self.updates = {key: 0 for key in self.learners}
        self.history: list[dict] = []
        self._running_return = np.zeros((cfg.env.batch_size, 2))
        self._episode_scalars: dict[str, list] = defaultdict(list)
        self.rotation = checkpoint_rotation(self.run_dir, keep_last=cfg.train.keep_checkpoints)
        self._eval_env = None
        self._eval_players: dict = {}
        self.loggers = self._make_loggers()

    def _build_learners(self) -> None:
        """One learner per learned side, or one for both sides when its algorithm owns both."""
        cfg = self.cfg
        learned = [agent for agent in AGENTS if is_learned(cfg[agent])]
        configs = {agent: side_algorithm_config(cfg, agent) for agent in learned}
        for k, agent in enumerate(AGENTS):
            if agent not in learned or agent in self.sides:
                continue
            agents = (agent,)
            if algorithm_class(configs[agent]["name"], configs[agent].get("_target_")).owns_both_sides:
                agents = tuple(learned)  # make_learner says so when the other side is not learned
                if len(agents) == 2 and configs["pursuer"] != configs["evader"]:
                    raise ValueError(
                        f"{configs[agent]['name']} trains both players with one algorithm config; "
                        f"give both sides the same algo and params."
                    )
                if len({bool(cfg[a].get("frozen", False)) for a in agents}) > 1:
                    raise ValueError(f"{configs[agent]['name']} trains both players together; freeze both or neither.")
            learner = make_learner(configs[agent], agents, self.env_info, seed=cfg.train.seed + 100 * (k + 1)).to(
                self.device
            )
            checkpoints = [cfg[a].checkpoint for a in agents if cfg[a].get("checkpoint")]
            if checkpoints:
                load_learner_state(
                    learner,
                    checkpoints[0],
                    learner_key(learner),
                    frozen=all(cfg[a].get("frozen", False) for a in agents),
                )
            for a in agents:
                self.sides[a] = learner
            if not cfg[agent].get("frozen", False):
                self.learners[learner_key(learner)] = learner
                if cfg.train.compile:
                    learner.compile_updates()
        if not self.learners:
            raise ValueError("nothing to train: set pursuer=learned and/or evader=learned (not frozen)")

    @property
    def learning_agents(self) -> list[str]:
        """The sides whose learner learns, in AGENTS order."""
        return [agent for agent in AGENTS if agent in self.sides and learner_key(self.sides[agent]) in self.learners]

    # ------------------------------------------------------------------ state
    def _checkpoint(self) -> Checkpoint:
        components = {
            learner_key(learner): _StateDict(learner.training_state, learner.load_training_state)
            for learner in self.sides.values()
        }
        components["counters"] = _StateDict(self._counters, self._load_counters)
        components["rng"] = GlobalRNGState()
        return Checkpoint(**components)

    def _counters(self) -> dict:
        return {
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "updates": dict(self.updates),
            "n_reflex": stage_reflex(self.cfg, self.epoch),
            "env_rng": json.dumps(self.env.base_env.rng_state()),
            "history": json.dumps(self.history),
        }

    def _load_counters(self, state: dict) -> None:
        self.epoch = int(state["epoch"])
        self.env_steps = int(state["env_steps"])
        self.updates = {k: int(v) for k, v in dict(state["updates"]).items()}
        self.env.base_env.set_rng_state(json.loads(state["env_rng"]))
        self.history = json.loads(state["history"])

    def metadata(self) -> dict:
        """What a loader needs to rebuild the players without the run's config."""
        players = {
            agent: {
                "algo": learner.describe(),
                "learner": learner_key(learner),
                "learner_agents": list(learner.agents),
                "frozen": agent not in self.learning_agents,
            }
            for agent, learner in self.sides.items()
        }
        return {
            "players": players,
            "env": vars(self.env_info),
            "play_action_repeat": self.play_action_repeat,
            "play_steering": self.play_steering,
            "agents": sorted(self.learning_agents),
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "commit": code_commit(),
        }

    def save(self) -> Path:
        return self.rotation.save(self._checkpoint(), step=self.epoch, metadata=self.metadata())

    def resume(self) -> bool:
        """Load the latest checkpoint of the run dir; False if there is none."""
        latest = self.rotation.latest()
        if latest is None:
            return False
        self.rotation.load_latest(self._checkpoint(), map_location=self.device)
        reflex = stage_reflex(self.cfg, self.epoch)
        if reflex != self.env.base_env.pool_reflex:
            self.env.base_env.set_n_reflex(reflex)
        return True

    # ------------------------------------------------------------------ logging
    def _make_loggers(self) -> list:
        from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

        t = self.cfg.train
        name = "+".join(dict.fromkeys(learner.name for learner in self.sides.values()))  # e.g. sac_pebs
        loggers = []
        if t.csv:
            loggers.append(CSVLogger(exp_name=name, log_dir=str(self.run_dir / "logs")))
        if t.tensorboard:
            loggers.append(TensorboardLogger(exp_name=name, log_dir=str(self.run_dir / "logs" / "tensorboard")))
        if t.wandb and t.wandb_mode != "disabled":
            loggers.append(
                WandbLogger(
                    exp_name=name,
                    offline=t.wandb_mode == "offline",
                    project=t.wandb_project,
                    save_dir=str(self.run_dir / "logs"),
                    config=OmegaConf.to_container(self.cfg, resolve=True),
                )
            )
        return loggers

    def log(self, scalars: dict, step: int) -> None:
        for logger in self.loggers:
            for key, value in scalars.items():
                if value is not None and math.isfinite(value):
                    logger.log_scalar(key, value, step=step)

    def close(self) -> None:
        for logger in self.loggers:
            experiment = getattr(logger, "experiment", None)
            if hasattr(experiment, "finish"):
                experiment.finish()

    # ------------------------------------------------------------------ loop
    def _track_returns(self, data: TensorDictBase) -> None:
        """Per-episode scalars (returns, captures vs experts) from a collected batch ``[B, T]``."""
        rewards = np.stack([data["next", a, "reward"].squeeze(-1).numpy() for a in AGENTS], axis=-1)
        done = data["next", "done"].squeeze(-1).numpy()
        captured = data["next", "terminated"].squeeze(-1).numpy()
        # returns are logged per learner: self-play rows as "average_return", a learner's rows
        # against its expert as "average_return_vs_expert" (the expert's own are not logged)
        in_expert_game = np.zeros(rewards.shape[0], dtype=bool)
        for rows in self.expert_games.values():
            in_expert_game |= rows
        for t in range(rewards.shape[1]):
            self._running_return += rewards[:, t]
            for b in np.nonzero(done[:, t])[0]:
                for k, agent in enumerate(AGENTS):
                    if not in_expert_game[b]:
                        self._episode_scalars[f"{agent}/average_return"].append(self._running_return[b, k])
                    elif agent in self.expert_games and self.expert_games[agent][b]:
                        self._episode_scalars[f"{agent}/average_return_vs_expert"].append(self._running_return[b, k])
                        self._episode_scalars[f"{agent}/capture_rate_vs_expert"].append(float(captured[b, t]))
                self._running_return[b] = 0.0

    def evaluate(self) -> dict:
        """SR / CT of the current players against each other on unseen test polygons, played as
        ``pebs-eval`` plays a checkpoint: sampling their policies, deciding every
        ``train.play_action_repeat`` moves (an env whose step is that many moves), their
        targets played by ``train.play_steering``."""
        cfg = self.cfg
        if self._eval_env is None:
            # the SPEC §4 test set: unseen 40-vertex polygons with 15-20 reflex vertices
            self._eval_env = make_env(
                cfg.env,
                batch_size=min(cfg.train.eval_episodes, 50),
                split="test",
                n_vertices=40,
                n_reflex=15,
                n_reflex_max=20,
                action_repeat=self.play_action_repeat,
                pool_size=cfg.train.eval_episodes,
                polygon_order="sequential",
                seed=0,
            )
            # players that read the map read the eval env's bank, not the training env's
            for k, agent in enumerate(AGENTS):
                if agent in self.sides:
                    bank = self._eval_env.base_env.bank
                    self._eval_players[agent] = self.sides[agent].policy(agent, bank)
                    if self.play_steering == "geodesic":
                        steering = GeodesicSteering(agent, bank, self._eval_env.base_env.config)
                        self._eval_players[agent] = TensorDictSequential(self._eval_players[agent], steering)
                    for transform in self.sides[agent].env_transforms(agent):
                        self._eval_env.append_transform(transform)
                else:
                    self._eval_players[agent] = build_player(cfg[agent], agent, self._eval_env, cfg.train.seed + k)
        with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
            episodes, _ = play_episodes(
                self._eval_env,
                self._eval_players["pursuer"],
                self._eval_players["evader"],
                cfg.train.eval_episodes,
                seed=1234,
                progress=False,
            )
        summary = summarize(episodes)
        return {"eval/success_rate": summary["success_rate"], "eval/capture_time": summary["capture_time"]}

    def _expert_games(self) -> dict[str, np.ndarray]:
        """Rows ``(B,)`` of the sub-envs where a side meets the scripted expert of the other.

        ``train.expert_share`` of the batch per learner, in fixed blocks (the pursuer's
        first, then the evader's); the rest is self-play (or the configured opponent). With
        ``train.demonstration_games``, a learner that clones its expert and whose opponent
        does not learn (frozen, or scripted) gets a block too where its own expert plays its
        side against that opponent: keyed by the opponent, these are the learner's
        demonstrations (otherwise it has none: its expert only ever plays a learning opponent).
        """
        share = float(self.cfg.train.expert_share)
        b = self.cfg.env.batch_size
        if not share:
            return {}
        n = int(round(share * b))
        learning = self.learning_agents
        sides = list(learning)
        if self.cfg.train.demonstration_games:
            sides += [other_agent(a) for a in learning if other_agent(a) not in learning and self._clones(a)]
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

    def _label_rows(self) -> dict[str, np.ndarray]:
        """Rows ``(B,)`` per side where its expert labels the moves of its learner's own policy
        (``train.expert_labels``, DAgger): every cloning learner, in every game it plays itself."""
        if not self.cfg.train.get("expert_labels", False):
            return {}
        labelled = {agent: self._own_rows(agent) for agent in self.learning_agents if self._clones(agent)}
        if not labelled:
            raise ValueError(
                "train.expert_labels=true labels the states of a cloning learner, and no learner "
                "clones; set algo.imitation_weight above 0 (or train.expert_labels=false)."
            )
        return labelled

    def _clones(self, agent: str) -> bool:
        """Whether the learner of this learning side clones its expert (keeps demonstrations)."""
        return self.learners[learner_key(self.sides[agent])].uses_demonstrations

    def _own_rows(self, agent: str) -> np.ndarray:
        """Rows ``(B,)`` where ``agent``'s own policy acts (not replaced by an expert)."""
        rows = np.ones(self.cfg.env.batch_size, dtype=bool)
        opponent_games = self.expert_games.get(other_agent(agent))
        if opponent_games is not None:
            rows &= ~opponent_games
        return rows

    def make_collector(self) -> Collector:
        t = self.cfg.train
        return Collector(
            self.env,
            self.policy,
            frames_per_batch=t.frames_per_epoch,
            total_frames=-1,
            policy_device=self.device,
            env_device="cpu",
            storing_device="cpu",
        )

    def store(self, data: TensorDictBase) -> None:
        """Count a collected batch ``[B, T]``, track returns, extend the learners' buffers."""
        self.env_steps += data.numel()
        self._track_returns(data)
        for key, buffer in self.buffers.items():
            learner = self.learners[key]
            # transitions where its own policies acted on every side it plays
            own = {agent: self._own_rows(agent) for agent in learner.agents}
            rows = np.logical_and.reduce(list(own.values()))
            if learner.uses_demonstrations:
                # plus the demonstrations: wherever its own policy did not act, the expert played
                # that side; flagged per side, with the expert's action to clone (there: the action
                # played; in rows it only labelled: what it would have played)
                for agent, acted in own.items():
                    labelled = self.label_rows.get(agent, np.zeros_like(acted))
                    flags = torch.from_numpy(~acted | labelled).reshape(-1, 1, 1).expand(*data.shape, 1)
                    data.set((agent, "expert"), flags.clone())
                    if (agent, "expert_action") not in data.keys(True):
                        data.set((agent, "expert_action"), data.get((agent, "action")))
                rows = np.ones_like(rows)
            # rows of [B, T] flattened sub-env by sub-env: each sub-env's steps stay in order
            buffer.extend(data[torch.from_numpy(rows)].reshape(-1).select(*learner.stored_keys()).clone())
            learner.observe_collection(data.numel())

    def update_learners(self) -> list[dict]:
        """``updates_per_epoch`` updates of every learner whose buffer is full enough; the
        scalars of each update."""
        t = self.cfg.train
        done = []
        for key, learner in self.learners.items():
            if len(self.buffers[key]) < t.min_buffer:
                continue
            size = learner.replay_batch_size(t.batch_size)
            for _ in range(t.updates_per_epoch):
                batch = self.buffers[key].sample(size).to(self.device)
                done.append(learner.update(batch))
                self.updates[key] += 1
        return done

    def train(self) -> None:
        cfg = self.cfg
        t = cfg.train
        collector = self.make_collector()
        batches = iter(collector)
        bar = tqdm(total=t.epochs, initial=self.epoch, desc="epochs", disable=not t.progress, dynamic_ncols=True)
        try:
            while self.epoch < t.epochs:
                reflex = stage_reflex(cfg, self.epoch)
                if reflex != self.env.base_env.pool_reflex:
                    self.env.base_env.set_n_reflex(reflex)
                start = time.perf_counter()
                with torch.no_grad():
                    data = next(batches)
                collect_time = time.perf_counter() - start
                self.store(data)
                start = time.perf_counter()
                updates = self.update_learners()
                update_time = time.perf_counter() - start
                self.epoch += 1
                metrics = defaultdict(list)
                for values in updates:
                    for key, value in values.items():
                        metrics[key].append(value)
                scalars = {key: float(np.mean(values)) for key, values in metrics.items()}
                for name, finished in self._episode_scalars.items():
                    if finished:
                        scalars[name] = float(np.mean(finished))
                self._episode_scalars = defaultdict(list)
                scalars["curriculum/n_reflex"] = float(reflex)
                scalars["throughput/env_steps_per_s"] = data.numel() / max(collect_time, 1e-9)
                if updates:
                    scalars["throughput/updates_per_s"] = len(updates) / max(update_time, 1e-9)
                if t.eval_every and self.epoch % t.eval_every == 0:
                    scalars.update(self.evaluate())
                self.log(scalars, step=self.env_steps)
                self.history.append({"epoch": self.epoch, "env_steps": self.env_steps, **scalars})
                if t.checkpoint_every and (self.epoch % t.checkpoint_every == 0 or self.epoch == t.epochs):
                    self.save()
                    if t.plots:
                        self.plot()
                atomic_write_json(
                    self.run_dir / "progress.json",
                    {
                        "epoch": self.epoch,
                        "epochs": t.epochs,
                        "env_steps": self.env_steps,
                        "updates": dict(self.updates),
                        "n_reflex": reflex,
                    },
                )
                bar.update(1)
                bar.set_postfix(
                    {
                        k.replace("average_return", "return").replace("success_rate", "SR"): f"{v:.3g}"
                        for k, v in scalars.items()
                        if k.endswith(("average_return", "belief_iou", "success_rate"))
                    }
                )
        finally:
            bar.close()
            collector.shutdown()

    # ------------------------------------------------------------------ pictures
    def plot(self) -> None:
        from pebs.plots import learning_curves

        learning_curves(self.history, self.run_dir / "learning_curves.png")
        for key, buffer in self.buffers.items():
            if len(buffer) == 0:
                continue
            learner = self.learners[key]
            learner.figures(buffer.sample(learner.replay_batch_size(8)).to(self.device), self.run_dir)


def learner_key(learner) -> str:
    """A learner's name in buffers, counters and checkpoints: the sides it plays, joined by ``+``."""
    return "+".join(learner.agents)


def other_agent(agent: str) -> str:
    return AGENTS[1 - AGENTS.index(agent)]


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


RUN_CONFIG = "config.yaml"  # a run dir's training config, as its first start was given it


def run_training(cfg: DictConfig, run_dir: Path) -> Trainer | None:
    """Build a trainer in ``run_dir``, resume if asked, train, plot; returns the trainer
    (``train.schedule=two_step``: the stages in turn, :mod:`pebs.schedule`; the last one's)."""
    config_file = Path(run_dir) / RUN_CONFIG
    if not config_file.exists():  # the run's own description, however it was launched (a two-step run: the whole)
        atomic_write_text(config_file, OmegaConf.to_yaml(cfg))
    schedule = cfg.train.get("schedule", "self_play")
    if schedule == "two_step":
        from pebs.schedule import run_two_step

        return run_two_step(cfg, run_dir, run_training)
    if schedule != "self_play":
        raise ValueError(f"train.schedule={schedule!r} is unknown; use self_play or two_step.")
    trainer = Trainer(cfg, run_dir)
    try:
        if cfg.resume:
            if not trainer.resume():
                if not cfg.start_fresh_if_missing:
                    raise FileNotFoundError(
                        f"resume=true but {run_dir / 'checkpoints'} holds no checkpoint; pass the run dir of an "
                        f"earlier run (hydra.run.dir=...) or add start_fresh_if_missing=true to start fresh."
                    )
                print(f"note: no checkpoint in {run_dir / 'checkpoints'}; starting fresh as asked")
            elif trainer.epoch >= cfg.train.epochs:
                print(f"finished earlier: epoch {trainer.epoch} of {cfg.train.epochs} ({trainer.rotation.latest()})")
                return trainer
            else:
                print(f"resumed from epoch {trainer.epoch} ({trainer.rotation.latest()})")
        trainer.train()
        if cfg.train.plots:
            trainer.plot()
    finally:
        trainer.close()
    return trainer


__all__ = ["Trainer", "run_training", "stage_reflex", "learner_key"]
