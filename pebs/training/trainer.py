"""The trainer (SPEC §7): two learners, a TorchRL Collector, a polygon curriculum, wired together.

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
in a capture). Where the experts play is :mod:`pebs.training.experts`; the curriculum
:mod:`pebs.training.curriculum`; the loggers, returns and ``progress.json``
:mod:`pebs.training.logs`; the checkpoint format :mod:`pebs.checkpoints`. :meth:`Trainer.run_epoch`
is one epoch, as training and ``pebs-bench bench.target=train`` run it.

Everything lives in the Hydra run dir: ``checkpoints/`` (TorchRL ``Checkpoint`` +
``CheckpointRotation``, atomic), ``progress.json``, CSV / W&B (offline) / TensorBoard logs,
``learning_curves.png`` and ``belief.png``. ``resume=true`` in the same run dir continues
from the latest checkpoint: models, optimisers, counters, curriculum stage, RNG states.
The replay buffers are not checkpointed (hundreds of MB); a resumed run refills them
(``train.min_buffer``) before updating again.
"""

from __future__ import annotations

import itertools
import json
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from pebs.baselines.learned import LearnedPlayer
from pebs.checkpoints import checkpoint_rotation, load_learner_state, training_checkpoint, training_metadata
from pebs.config import TEST_SET
from pebs.envs.pursuit_evasion import AGENTS, make_env
from pebs.evaluation import play_episodes, summarize
from pebs.io import atomic_write_text
from pebs.losses.base import EnvInfo, algorithm_class, learner_key, make_learner
from pebs.players import add_player_transforms, build_player, is_learned, side_algorithm_config
from pebs.training.curriculum import enter_stage, stage_reflex
from pebs.training.experts import ExpertRows, imitation_scale
from pebs.training.logs import ReturnTracker, close_loggers, log_scalars, make_loggers, write_progress
from pebs.world.navigation import check_steering


@dataclass
class Epoch:
    """What one :meth:`Trainer.run_epoch` did: env-steps collected, the scalars of each update,
    the seconds collecting and updating took, the curriculum stage it trained at and the share
    of the cloning weight its updates used."""

    frames: int
    updates: list[dict] = field(default_factory=list)
    collect_s: float = 0.0
    update_s: float = 0.0
    n_reflex: int = 0
    imitation_scale: float = 1.0

    def scalars(self) -> dict[str, float]:
        """The mean of each scalar over the epoch's updates."""
        metrics = defaultdict(list)
        for values in self.updates:
            for key, value in values.items():
                metrics[key].append(value)
        return {key: float(np.mean(values)) for key, values in metrics.items()}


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
        self.experts = ExpertRows(cfg, self.learning_agents, self._clones)
        self.expert_games = self.experts.games
        self.label_rows = self.experts.labels
        collecting = self.experts.mix(cfg, policies, self.env, cfg.train.seed + 10)
        self.policy = TensorDictSequential(collecting["pursuer"], collecting["evader"])
        # a replay buffer per off-policy learner; an on-policy one keeps its last rollout
        self.buffers = {
            key: TensorDictReplayBuffer(
                storage=LazyTensorStorage(cfg.train.buffer_size, device="cpu"),
                sampler=learner.make_sampler(),
                transform=learner.input_transform(self.bank),
            )
            for key, learner in self.learners.items()
            if not learner.on_policy
        }
        self._rollout_inputs = {
            key: learner.input_transform(self.bank) for key, learner in self.learners.items() if learner.on_policy
        }
        self.rollouts: dict[str, TensorDictBase] = {}  # on-policy learners: the last rollout [B', T]
        self._fresh_rollouts: set[str] = set()  # ... not learnt from yet
        self.epoch = 0
        self.env_steps = 0
        self.updates = {key: 0 for key in self.learners}
        self.history: list[dict] = []
        self.returns = ReturnTracker(cfg.env.batch_size, self.expert_games)
        self.rotation = checkpoint_rotation(self.run_dir, keep_last=cfg.train.keep_checkpoints)
        self._eval_env = None
        self._eval_players: dict = {}
        name = "+".join(dict.fromkeys(learner.name for learner in self.sides.values()))  # e.g. sac_pebs
        self.loggers = make_loggers(cfg, self.run_dir, name)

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

    def _clones(self, agent: str) -> bool:
        """Whether the learner of this learning side clones its expert (keeps demonstrations)."""
        return self.learners[learner_key(self.sides[agent])].uses_demonstrations

    # ------------------------------------------------------------------ state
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

    def _checkpoint(self):
        return training_checkpoint(self.sides.values(), self._counters, self._load_counters)

    def metadata(self) -> dict:
        """What a loader needs to rebuild the players without the run's config."""
        return training_metadata(
            self.sides,
            self.learning_agents,
            self.env_info,
            self.play_action_repeat,
            self.play_steering,
            self.epoch,
            self.env_steps,
        )

    def save(self) -> Path:
        return self.rotation.save(self._checkpoint(), step=self.epoch, metadata=self.metadata())

    def resume(self) -> bool:
        """Load the latest checkpoint of the run dir; False if there is none."""
        latest = self.rotation.latest()
        if latest is None:
            return False
        self.rotation.load_latest(self._checkpoint(), map_location=self.device)
        enter_stage(self.env, self.cfg, self.epoch)
        return True

    def close(self) -> None:
        close_loggers(self.loggers)

    # ------------------------------------------------------------------ one epoch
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
        """Count a collected batch ``[B, T]``, track returns, extend the learners' buffers (an
        on-policy learner: replace its rollout)."""
        self.env_steps += data.numel()
        self.returns.track(data)
        for key, learner in self.learners.items():
            rows = self.experts.stored_rows(data, learner.agents, learner.uses_demonstrations)
            kept = data[torch.from_numpy(rows)]
            if learner.on_policy:
                rollout = kept.select(*learner.stored_keys()).clone()
                transform = self._rollout_inputs[key]
                self.rollouts[key] = rollout if transform is None else transform(rollout)
                self._fresh_rollouts.add(key)
            else:
                # rows of [B, T] flattened sub-env by sub-env: each sub-env's steps stay in order
                self.buffers[key].extend(kept.reshape(-1).select(*learner.stored_keys()).clone())
            learner.observe_collection(data.numel())

    def _batches(self, key: str, learner):
        """The batches of a learner's updates this epoch, as an iterator: samples of its replay
        buffer once it holds ``train.min_buffer`` transitions, or minibatches of its rollout
        while it is fresh; ``None`` when it has nothing to learn from yet."""
        t = self.cfg.train
        if learner.on_policy:
            if key not in self._fresh_rollouts:
                return None
            self._fresh_rollouts.discard(key)
            return learner.rollout_batches(self.rollouts[key].to(self.device), t.batch_size)
        buffer = self.buffers[key]
        if len(buffer) < t.min_buffer:
            return None
        size = learner.replay_batch_size(t.batch_size)
        return (buffer.sample(size) for _ in itertools.repeat(None))

    def update_learners(self) -> list[dict]:
        """``updates_per_epoch`` updates of every learner that has something to learn from
        (:meth:`_batches`); the scalars of each update."""
        t = self.cfg.train
        done = []
        for key, learner in self.learners.items():
            batches = self._batches(key, learner)
            if batches is None:
                continue
            for _ in range(t.updates_per_epoch):
                batch = next(batches).to(self.device)
                done.append(learner.update(batch))
                self.updates[key] += 1
        return done

    def run_epoch(self, batches) -> Epoch:
        """One epoch: the curriculum stage of this epoch, one batch from ``batches`` (an iterator
        over :meth:`make_collector`) stored, the learners updated; ``self.epoch`` counts it."""
        reflex = enter_stage(self.env, self.cfg, self.epoch)
        scale = imitation_scale(self.cfg, self.epoch)
        for learner in self.learners.values():
            learner.imitation_scale = scale
        start = time.perf_counter()
        with torch.no_grad():
            data = next(batches)
        collect_s = time.perf_counter() - start
        self.store(data)
        start = time.perf_counter()
        updates = self.update_learners()
        update_s = time.perf_counter() - start
        self.epoch += 1
        return Epoch(data.numel(), updates, collect_s, update_s, reflex, scale)

    def train(self) -> None:
        t = self.cfg.train
        collector = self.make_collector()
        batches = iter(collector)
        bar = tqdm(total=t.epochs, initial=self.epoch, desc="epochs", disable=not t.progress, dynamic_ncols=True)
        try:
            while self.epoch < t.epochs:
                epoch = self.run_epoch(batches)
                scalars = epoch.scalars()
                scalars.update(self.returns.pop())
                scalars["curriculum/n_reflex"] = float(epoch.n_reflex)
                if self.experts.anneals_imitation:
                    scalars["curriculum/imitation_scale"] = epoch.imitation_scale
                scalars["throughput/env_steps_per_s"] = epoch.frames / max(epoch.collect_s, 1e-9)
                if epoch.updates:
                    scalars["throughput/updates_per_s"] = len(epoch.updates) / max(epoch.update_s, 1e-9)
                if t.eval_every and self.epoch % t.eval_every == 0:
                    scalars.update(self.evaluate())
                log_scalars(self.loggers, scalars, step=self.env_steps)
                self.history.append({"epoch": self.epoch, "env_steps": self.env_steps, **scalars})
                if t.checkpoint_every and (self.epoch % t.checkpoint_every == 0 or self.epoch == t.epochs):
                    self.save()
                    if t.plots:
                        self.plot()
                write_progress(self.run_dir, self.epoch, t.epochs, self.env_steps, self.updates, epoch.n_reflex)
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

    # ------------------------------------------------------------------ evaluation, pictures
    def evaluate(self) -> dict:
        """SR / CT of the current players against each other on the unseen test polygons
        (:data:`pebs.config.TEST_SET`), played as ``pebs-eval`` plays a checkpoint
        (:class:`~pebs.baselines.learned.LearnedPlayer`): sampling their policies, in an env
        whose step is one move, deciding every ``train.play_action_repeat`` moves, their targets
        played by ``train.play_steering`` every move (the env's own ``env.steering`` is training's)."""
        cfg = self.cfg
        if self._eval_env is None:
            self._eval_env = make_env(
                cfg.env,
                batch_size=min(cfg.train.eval_episodes, 50),
                action_repeat=1,  # the players hold their targets themselves, as in pebs-eval
                steering="straight",  # ... and walk to them themselves, by train.play_steering
                pool_size=cfg.train.eval_episodes,
                seed=0,
                **TEST_SET,
            )
            # players that read the map read the eval env's bank, not the training env's
            base = self._eval_env.base_env
            for k, agent in enumerate(AGENTS):
                if agent in self.sides:
                    self._eval_players[agent] = LearnedPlayer.from_learner(
                        agent,
                        self.sides[agent],
                        base.bank,
                        base.config,
                        steering=self.play_steering,
                        action_repeat=self.play_action_repeat,
                    )
                else:
                    self._eval_players[agent] = build_player(cfg[agent], agent, self._eval_env, cfg.train.seed + k)
            add_player_transforms(self._eval_env, *self._eval_players.values())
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

    def plot(self) -> None:
        from pebs.plots import learning_curves

        learning_curves(self.history, self.run_dir / "learning_curves.png")
        for key, buffer in self.buffers.items():
            if len(buffer) == 0:
                continue
            learner = self.learners[key]
            learner.figures(buffer.sample(learner.replay_batch_size(8)).to(self.device), self.run_dir)
        for key, rollout in self.rollouts.items():
            self.learners[key].figures(rollout.reshape(-1)[:8].to(self.device), self.run_dir)


RUN_CONFIG = "config.yaml"  # a run dir's training config, as its first start was given it


def run_training(cfg: DictConfig, run_dir: Path) -> Trainer | None:
    """Build a trainer in ``run_dir``, resume if asked, train, plot; returns the trainer
    (``train.schedule=two_step``: the stages in turn, :mod:`pebs.training.schedule`; the last one's)."""
    config_file = Path(run_dir) / RUN_CONFIG
    if not config_file.exists():  # the run's own description, however it was launched (a two-step run: the whole)
        atomic_write_text(config_file, OmegaConf.to_yaml(cfg))
    schedule = cfg.train.get("schedule", "self_play")
    if schedule == "two_step":
        from pebs.training.schedule import run_two_step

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


__all__ = ["Trainer", "Epoch", "run_training", "RUN_CONFIG"]
