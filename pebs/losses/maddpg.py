"""MADDPG (Lowe et al. 2017), the paper's multi-agent baseline (SPEC §7): one learner owns
both players.

- **Decentralised actors**, one per player, each reading only its own player's inputs:
  PEBS's 4-layer CNN on ``(agent, "pixels")`` and the observation vector
  (``encoder=cnn``, the default), or the observation alone (``encoder=mlp``), -> a 3-layer
  MLP -> tanh: a deterministic target point ``(agent, "action")`` in ``[-1, 1]^2``.
- **Centralised critics**, one per player: Q_i(state, o_pursuer, o_evader, a_pursuer,
  a_evader) -> ``(agent, "state_action_value")``, where ``"state"`` is the env's true state
  (both positions, t / T). Training only: players never read it.
- **Losses**: TorchRL's ``DDPGLoss`` per player (its ``value_exclusive_keys`` hand the critic
  the inputs the actor does not read), target actor and critic with soft updates. The
  critic's target at the next state takes *both* players' next actions from their target
  actors (the opponent's is filled in before each loss); the actor loss moves only its own
  action, the opponent's comes from the replay batch.
- **Exploration**: TorchRL's ``AdditiveGaussianModule`` after each actor while collecting
  (:meth:`exploration_policy`), sigma annealed linearly from ``sigma_init`` to ``sigma_end``
  over ``noise_annealing_steps`` env-steps (its sigma is saved with the learner, so a resumed
  run continues the schedule); :meth:`policy` is the actor alone, as ``pebs-eval`` plays it.
  (TorchRL's Ornstein-Uhlenbeck module keeps its noise state under one root key, which two
  players' modules would share, so it is not offered.)
- Optional imitation (``imitation_weight`` > 0): on transitions a scripted expert played on a
  player's side, that actor also regresses the expert's action (squared error), as in
  TD3+BC; the critics learn from the same transitions.

``acting_only=True`` (a player in ``pebs-eval``) builds the actors alone: no critic, no
target network, no optimiser, no noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, AdditiveGaussianModule, ValueOperator
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from pebs.envs.pursuit_evasion import AGENTS
from pebs.envs.transforms import BeliefImages
from pebs.losses.base import Learner, adam, expert_action, register_algorithm
from pebs.losses.sac import OBSERVATION_DIM
from pebs.modules.actor_critic import ACTION_DIM
from pebs.modules.belief import BeliefEncoder

STATE_DIM = 5  # "state": [pursuer x, y, evader x, y, t / T]
ENCODERS = ("cnn", "mlp")


class _TanhMLP(nn.Module):
    """MLP on the concatenated inputs, squashed by tanh into [-1, 1]."""

    def __init__(self, in_features: int, out_features: int, hidden: int):
        super().__init__()
        self.mlp = MLP(
            in_features=in_features, out_features=out_features, num_cells=[hidden, hidden], activation_class=nn.ReLU
        )

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.mlp(*inputs))


@register_algorithm("maddpg")
class MADDPGLearner(Learner):
    """MADDPG for both players (see the module docstring)."""

    owns_both_sides = True

    @dataclass
    class Params:
        hidden: int = 256  # actor / critic MLP width (units)
        gamma: float = 0.99  # discount per decision
        tau: float = 0.005  # target-network soft-update rate
        actor_lr: float = 3e-4  # Adam learning rate, actors (and their encoders)
        critic_lr: float = 3e-4  # Adam learning rate, critics
        max_grad_norm: float = 10.0  # gradient clipping (global norm)
        encoder: str = "cnn"  # the actors' inputs: cnn (image + observation) | mlp (observation alone)
        feature_dim: int = 128  # CNN feature vector size
        encoder_channels: int = 32  # conv channels of the 4-layer encoder
        sigma_init: float = 0.3  # exploration noise std at the start (action units, [-1, 1])
        sigma_end: float = 0.05  # exploration noise std after the annealing
        noise_annealing_steps: int = 100_000  # env-steps over which sigma goes from sigma_init to sigma_end
        imitation_weight: float = 0.0  # weight of |mu(o) - expert action|^2 on expert-played transitions

        def __post_init__(self):
            if self.encoder not in ENCODERS:
                raise ValueError(f"maddpg: encoder={self.encoder!r} is unknown; use one of {', '.join(ENCODERS)}.")
            if self.noise_annealing_steps < 1:
                raise ValueError(f"maddpg: noise_annealing_steps={self.noise_annealing_steps} must be at least 1.")

    def __init__(self, agents, env_info, seed: int = 0, acting_only: bool = False, **params):
        super().__init__(agents, env_info, seed=seed, acting_only=acting_only, **params)
        if sorted(self.agents) != sorted(AGENTS):
            raise ValueError(f"maddpg trains both players, got {self.agents}.")
        self.actors = nn.ModuleDict({agent: self._make_actor(agent) for agent in AGENTS})
        if acting_only:
            return
        p = self.params
        spec = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))
        self.noise = nn.ModuleDict(
            {
                agent: AdditiveGaussianModule(
                    spec,
                    sigma_init=p.sigma_init,
                    sigma_end=p.sigma_end,
                    annealing_num_steps=p.noise_annealing_steps,
                    action_key=(agent, "action"),
                )
                for agent in AGENTS
            }
        )
        self.losses = nn.ModuleDict()
        self.target_updaters = {}
        self.optimizers = {}
        for agent in AGENTS:
            loss = DDPGLoss(
                self.actors[agent], self._make_critic(agent), delay_actor=True, delay_value=True, loss_function="l2"
            )
            loss.set_keys(
                state_action_value=(agent, "state_action_value"),
                reward=(agent, "reward"),
                done=(agent, "done"),
                terminated=(agent, "terminated"),
                priority=(agent, "td_error"),
            )
            loss.make_value_estimator(ValueEstimators.TD0, gamma=p.gamma)
            self.losses[agent] = loss
            self.target_updaters[agent] = SoftUpdate(loss, tau=p.tau)
            self.optimizers[f"actor_{agent}"] = adam(loss.actor_network_params.flatten_keys().values(), lr=p.actor_lr)
            self.optimizers[f"critic_{agent}"] = adam(loss.value_network_params.flatten_keys().values(), lr=p.critic_lr)

    def acting_networks(self) -> list:
        return [self.actors]

    def _make_actor(self, agent: str) -> TensorDictSequential:
        p = self.params
        modules, keys, features = [], [(agent, "observation")], OBSERVATION_DIM
        if p.encoder == "cnn":
            modules.append(
                TensorDictModule(
                    BeliefEncoder(self.env_info.resolution, belief_dim=p.feature_dim, channels=p.encoder_channels),
                    in_keys=[(agent, "pixels")],
                    out_keys=[(agent, "features")],
                )
            )
            keys, features = [(agent, "features"), (agent, "observation")], features + p.feature_dim
        modules.append(
            TensorDictModule(_TanhMLP(features, ACTION_DIM, p.hidden), in_keys=keys, out_keys=[(agent, "action")])
        )
        return TensorDictSequential(*modules)

    def _make_critic(self, agent: str) -> ValueOperator:
        keys = ["state", *[(a, "observation") for a in AGENTS], *[(a, "action") for a in AGENTS]]
        features = STATE_DIM + 2 * OBSERVATION_DIM + 2 * ACTION_DIM
        mlp = MLP(in_features=features, out_features=1, num_cells=[self.params.hidden] * 2, activation_class=nn.ReLU)
        return ValueOperator(mlp, in_keys=keys, out_keys=[(agent, "state_action_value")])

    # ------------------------------------------------------------------ the seam
    @property
    def uses_demonstrations(self) -> bool:
        return bool(self.params.imitation_weight)

    def stored_keys(self):
        return [*super().stored_keys(), "state", ("next", "state")]

    def input_transform(self, bank):
        if self.params.encoder != "cnn":
            return None
        return BeliefImages(bank, self_radius_px=self.env_info.self_radius_px, agents=AGENTS)

    def policy(self, agent: str, bank=None) -> TensorDictSequential:
        """The actor alone: the env's tensordict -> ``(agent, "action")`` (deterministic)."""
        return self.actors[agent]

    def exploration_policy(self, agent: str, bank=None) -> TensorDictSequential:
        return TensorDictSequential(self.actors[agent], self.noise[agent])

    def observe_collection(self, env_steps: int) -> None:
        for noise in self.noise.values():
            noise.step(env_steps)

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step of both players' actors and critics."""
        if self.acting_only:
            raise RuntimeError("this maddpg learner was built to act only (acting_only=True); it cannot update.")
        p = self.params
        with torch.no_grad():  # both players' next actions from their target actors
            for loss in self.losses.values():
                with loss.target_actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
                    loss.actor_network(batch["next"])
        out, total = {}, 0.0
        for agent, loss in self.losses.items():
            losses = loss(batch)
            imitation = self.imitation_loss(batch, agent)
            total = total + losses["loss_actor"] + losses["loss_value"] + self.imitation_weight * imitation
            out[f"{agent}/loss_actor"] = float(losses["loss_actor"].detach())
            out[f"{agent}/loss_qvalue"] = float(losses["loss_value"].detach())
            out[f"{agent}/pred_value"] = float(losses["pred_value"].detach().mean())
            out[f"{agent}/noise_sigma"] = float(self.noise[agent].sigma)
            if p.imitation_weight:
                out[f"{agent}/loss_imitation"] = float(imitation.detach())
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        total.backward()
        for loss in self.losses.values():
            nn.utils.clip_grad_norm_(loss.actor_network_params.flatten_keys().values(), p.max_grad_norm, foreach=True)
            nn.utils.clip_grad_norm_(loss.value_network_params.flatten_keys().values(), p.max_grad_norm, foreach=True)
        for optimizer in self.optimizers.values():
            optimizer.step()
        for updater in self.target_updaters.values():
            updater.step()
        return out

    def imitation_loss(self, batch: TensorDictBase, agent: str) -> torch.Tensor:
        """Squared error between ``agent``'s actor and the expert's action on the batch's
        demonstration rows (``(agent, "expert")``; 0 if none)."""
        flags = batch.get((agent, "expert"), None)
        if not self.params.imitation_weight or flags is None or not bool(flags.any()):
            return torch.zeros((), device=batch.device)
        demos = batch[flags.reshape(-1)]
        expert = expert_action(demos, agent)
        loss = self.losses[agent]
        with loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
            action = loss.actor_network(demos.select(*loss.actor_network.in_keys).clone(False)).get((agent, "action"))
        return (action - expert).pow(2).sum(-1).mean()


__all__ = ["MADDPGLearner"]
