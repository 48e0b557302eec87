"""Every player from its config group entry: scripted (``pursuer=rls``) or learned.

A side's entry is a ``pursuer`` / ``evader`` group file (``_target_``, ``name``, parameters).
A learned side (``name: learned``) names its algorithm with ``algo`` (null: the ``algo``
group's choice, so ``algo=X`` sets both sides) and may override its hyper-parameters with
``params`` (``+pursuer.params.hidden=128``): :func:`side_algorithm_config`.

Outside Hydra (the PettingZoo and Gymnasium views, :mod:`pebs.envs.pettingzoo`), a player
is named by a string: :func:`player_from_name`.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

import pebs.baselines  # noqa: F401  (registers the scripted players)
import pebs.losses  # noqa: F401  (registers the algorithms)
from pebs.losses.base import algorithm_config

__all__ = [
    "build_player",
    "player_from_name",
    "needs_full_visibility",
    "side_algorithm_config",
    "is_learned",
    "add_player_transforms",
]


def is_learned(player_cfg) -> bool:
    return player_cfg is not None and player_cfg.get("name") == "learned"


def build_player(player_cfg: DictConfig, agent: str, env, seed: int):
    """Instantiate a player from its config group entry (``_target_``, ``name``, params)."""
    params = OmegaConf.to_container(player_cfg, resolve=True)
    params.pop("name", None)
    player_class = hydra.utils.get_class(params.pop("_target_"))
    return player_class(agent=agent, bank=env.base_env.bank, env_config=env.base_env.config, seed=seed, **params)


def player_from_name(agent: str, player: str, env, seed: int = 0, **params):
    """The ``agent`` side's player named ``player``: a registered scripted player
    (:data:`~pebs.baselines.scripted.PURSUERS` / :data:`~pebs.baselines.scripted.EVADERS`, its
    ``Params`` fields as ``params``) or, for a directory, the learned player it holds (an
    exported player or a pebs-train run dir; ``params`` are
    :class:`~pebs.baselines.learned.LearnedPlayer` keywords such as ``deterministic``).

    ``env`` is the transformed env it will play in (its bank and config); the caller appends
    the player's :meth:`env_transforms` (:func:`add_player_transforms`).
    """
    from pebs.baselines.learned import LearnedPlayer
    from pebs.baselines.scripted import EVADERS, PURSUERS, make_player

    scripted = {"pursuer": PURSUERS, "evader": EVADERS}.get(agent)
    if scripted is None:
        raise ValueError(f"agent={agent!r} is not a player; use 'pursuer' or 'evader'.")
    base = env.base_env
    if player in scripted:
        return make_player(agent, player, base.bank, base.config, seed=seed, **params)
    if Path(player).is_dir():
        return LearnedPlayer(agent, base.bank, base.config, seed=seed, checkpoint=str(player), **params)
    raise ValueError(
        f"{agent} {player!r} is neither a scripted {agent} ({', '.join(sorted(scripted))}) nor a "
        f"directory; name one of those or give a learned player's directory (pebs-export's output or a "
        f"pebs-train run dir)."
    )


def add_player_transforms(env, *players):
    """Append to ``env`` the transforms the players declare (``env_transforms()``: a recurrent
    policy's hidden-state primer); returns the env (the same object)."""
    for player in players:
        for transform in player.env_transforms():
            env.append_transform(transform)
    return env


def needs_full_visibility(player_cfg: DictConfig) -> bool:
    target = player_cfg.get("_target_")
    return bool(target and getattr(hydra.utils.get_class(target), "needs_full_visibility", False))


def side_algorithm_config(cfg: DictConfig, agent: str) -> dict:
    """The algorithm config of a learned side: the side's ``algo`` (default: the ``algo``
    group's), its registered defaults updated by the ``algo`` group's values for the keys it
    shares with it (a preset's ``algo.hidden`` or ``algo.imitation_weight`` reaches a side
    that plays another algorithm too), then the side's ``params``."""
    side = cfg[agent]
    if not is_learned(side):
        raise ValueError(
            f"{agent}={side.name} is scripted; an algorithm belongs to a learned side "
            f"({agent}=learned {agent}.algo=...)."
        )
    group = OmegaConf.to_container(cfg.algo, resolve=True) if cfg.get("algo") is not None else None
    name = side.get("algo") or (group or {}).get("name")
    if not name:
        raise ValueError(f"{agent}=learned names no algorithm; set algo=<name> or {agent}.algo=<name>.")
    overrides = OmegaConf.to_container(side.params, resolve=True) if side.get("params") else {}
    if group is not None and group.get("name") == name:
        return algorithm_config(name, group, overrides)
    shared = algorithm_config(name)
    shared.update({k: v for k, v in (group or {}).items() if k in shared and k not in ("_target_", "name")})
    return algorithm_config(name, shared, overrides)
