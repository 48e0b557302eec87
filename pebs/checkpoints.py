"""The files a trained player lives in, read and written in one place.

**Checkpoints** (``pebs-train``): ``RUN/checkpoints/epoch_<N>/``, a TorchRL
:class:`~torchrl.checkpoint.Checkpoint` kept by a :class:`~torchrl.checkpoint.CheckpointRotation`
(:func:`checkpoint_rotation`). Its components (:func:`training_checkpoint`) are each learner's
training state (networks, optimisers; named by :func:`pebs.losses.base.learner_key`), the
trainer's counters and the global RNG states; its ``manifest.json`` metadata
(:func:`training_metadata`, read back by :func:`checkpoint_metadata`) describes the players, so
a player is rebuilt through the algorithm registry without being told ``algo=``
(:func:`learner_from_checkpoint`; a learner warm-started from one: :func:`load_learner_state`).

**Exported players** (``pebs-export``, :func:`write_player`): a directory with

- ``<learner>.safetensors``, one per learner of the run (``pursuer``, ``evader``, or
  ``pursuer+evader`` for an algorithm that owns both sides, MADDPG): the acting part of its
  networks only (the policy, and for SAC-PEBS the belief encoder and decoder; no critics, no
  optimiser states), as ``safetensors`` — plain tensors, so loading a player file from
  someone else cannot run code, as a pickled checkpoint could;
- ``player.json``: what rebuilds them through the algorithm registry — each side's
  algorithm config, the env settings its networks depend on (resolution, decision interval),
  how it plays (``play_action_repeat``, ``play_steering``), the training commit, seed and
  setup (for pooling seeds), the exporting commit, and the sha256 of every weight file.

The directory is written beside its place and renamed into place when complete, so a killed
export never leaves a half-written player; a weight file that is missing or does not match
its sha256 is refused when read (:func:`read_weights`), and a player file builds only
registered algorithm classes (its ``_target_`` must be the registered one). A path to a
player is accepted wherever a run dir is (:func:`resolve_checkpoint`). :func:`copy_player`
copies one keeping only some of its sides (a results folder keeps the sides its tables play).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import torch
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState

from pebs.io import atomic_write_json, code_commit, replace_dir
from pebs.losses.base import EnvInfo, Learner, learner_key, make_learner

CHECKPOINT_PREFIX = "epoch"  # RUN/checkpoints/epoch_<N>
FORMAT = "pebs-player"  # player.json's "format"
VERSION = 1  # player.json's "version"
PLAYER_FILE = "player.json"

__all__ = [
    "CHECKPOINT_PREFIX",
    "FORMAT",
    "VERSION",
    "PLAYER_FILE",
    "checkpoint_rotation",
    "training_checkpoint",
    "training_metadata",
    "shape_mismatch",
    "load_learner_state",
    "learner_from_checkpoint",
    "resolve_checkpoint",
    "run_of",
    "checkpoint_metadata",
    "read_modules",
    "is_export",
    "read_player",
    "read_weights",
    "write_player",
    "copy_player",
]


# --------------------------------------------------------------------------------------
# Checkpoints of a run
# --------------------------------------------------------------------------------------


def checkpoint_rotation(run_dir: str | os.PathLike, keep_last: int) -> CheckpointRotation:
    """The rotation a training saves its checkpoints with, in ``run_dir/checkpoints``."""
    return CheckpointRotation(Path(run_dir) / "checkpoints", keep_last=keep_last, prefix=CHECKPOINT_PREFIX)


class _StateDict:
    """Adapts a getter/setter pair to the ``state_dict`` protocol of TorchRL's Checkpoint."""

    def __init__(self, get, set_):
        self._get, self._set = get, set_

    def state_dict(self):
        return self._get()

    def load_state_dict(self, state):
        self._set(state)


def training_checkpoint(learners: Iterable[Learner], counters: Callable[[], dict], load_counters) -> Checkpoint:
    """A training run's checkpoint: each learner's :meth:`~pebs.losses.base.Learner.training_state`
    under its :func:`~pebs.losses.base.learner_key`, the trainer's ``counters`` (getter and
    setter of a dict of plain values) and the global RNG states. Saving and loading it are
    :func:`checkpoint_rotation`'s ``save`` / ``load_latest``."""
    components = {
        learner_key(learner): _StateDict(learner.training_state, learner.load_training_state) for learner in learners
    }
    components["counters"] = _StateDict(counters, load_counters)
    components["rng"] = GlobalRNGState()
    return Checkpoint(**components)


def training_metadata(
    sides: dict[str, Learner],
    learning: Iterable[str],
    env_info: EnvInfo,
    play_action_repeat: int,
    play_steering: str,
    epoch: int,
    env_steps: int,
) -> dict:
    """A checkpoint's ``manifest.json`` metadata, what a loader needs to rebuild the players
    without the run's config (read back by :func:`checkpoint_metadata`): per side in
    ``sides`` its learner's algorithm config, component and sides, and whether it was frozen
    (not in ``learning``); the env settings, how the players play, the progress, the commit."""
    learning = sorted(learning)
    players = {
        agent: {
            "algo": learner.describe(),
            "learner": learner_key(learner),
            "learner_agents": list(learner.agents),
            "frozen": agent not in learning,
        }
        for agent, learner in sides.items()
    }
    return {
        "players": players,
        "env": vars(env_info),
        "play_action_repeat": play_action_repeat,
        "play_steering": play_steering,
        "agents": learning,
        "epoch": epoch,
        "env_steps": env_steps,
        "commit": code_commit(),
    }


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint directory from a checkpoint path or a run dir; clear errors otherwise."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"checkpoint '{path}' does not exist; give a checkpoint dir, a pebs-train run dir "
            f"or an exported player (pebs-export)."
        )
    if (path / "manifest.json").exists() or is_export(path):
        return path
    for candidate in (path / "checkpoints", path):
        if candidate.is_dir():
            latest = CheckpointRotation(candidate, keep_last=1_000_000, prefix=CHECKPOINT_PREFIX).latest()
            if latest is not None:
                return latest
    raise FileNotFoundError(
        f"'{path}' holds no pebs-train checkpoint (no checkpoints/epoch_* with a manifest.json) "
        f"and is no exported player (no {PLAYER_FILE})."
    )


def run_of(checkpoint: Path) -> Path:
    """The run dir of a checkpoint dir (``RUN/checkpoints/epoch-*``); the path itself otherwise."""
    checkpoint = Path(checkpoint)
    return checkpoint.parent.parent if checkpoint.parent.name == "checkpoints" else checkpoint


def checkpoint_metadata(path: Path) -> dict:
    """The checkpoint's description: ``players`` (per side: ``algo`` config, ``learner`` (the
    checkpoint component holding it), ``frozen``), ``env`` (:class:`EnvInfo` fields),
    ``agents`` (the sides it trained), ``epoch``, ``env_steps``, ``commit``.

    Checkpoints written before the learner seam (one ``algo`` for every side, ``resolution``
    and ``action_repeat`` at the top) are read into the same form; an exported player's
    ``player.json`` is this form already (:func:`read_player`).
    """
    if is_export(path):
        return read_player(path)
    try:
        manifest = json.loads((path / "manifest.json").read_text())
        meta = manifest["metadata"]
    except (OSError, ValueError, KeyError) as error:
        raise ValueError(f"checkpoint '{path}' has no readable manifest.json metadata ({error}).") from None
    if "players" not in meta:  # the first format: SAC-PEBS for every trained side
        meta = {
            "players": {a: {"algo": meta["algo"], "learner": a, "frozen": False} for a in meta["agents"]},
            "env": {"resolution": int(meta["resolution"]), "action_repeat": int(meta.get("action_repeat", 1))},
            "agents": meta["agents"],
            "epoch": meta.get("epoch"),
            "env_steps": meta.get("env_steps"),
            "commit": None,
        }
    for player in meta["players"].values():
        # algo.compile became train.compile (a setting of the machine, not of the algorithm)
        player["algo"].pop("compile", None)
    return meta


def play_settings(meta: dict, action_repeat: int | None = None, steering: str | None = None) -> tuple[int, str]:
    """How the player described by ``meta`` (:func:`checkpoint_metadata`) plays, unless told:
    its decision interval in moves (the run's ``train.play_action_repeat``; older checkpoints:
    the ``env.action_repeat`` it was trained at) and its steering (the run's
    ``train.play_steering``; older checkpoints: straight, as trained). ``pebs-eval`` plays it so,
    and ``pebs-exploit`` trains its best response in that game."""
    trained = int(meta["env"].get("action_repeat", 1))
    repeat = int(action_repeat if action_repeat is not None else (meta.get("play_action_repeat") or trained))
    return repeat, str(steering or meta.get("play_steering") or "straight")


def read_modules(path: Path, component: str) -> dict[str, torch.Tensor]:
    """The networks' state dict saved as ``component`` of the checkpoint dir ``path``."""
    holder = {}

    class _Capture:
        def state_dict(self):
            return {}

        def load_state_dict(self, state):
            holder["state"] = state

    try:
        Checkpoint(**{component: _Capture()}).load(path, components=[component], map_location="cpu", strict="error")
    except (KeyError, ValueError, RuntimeError, OSError) as error:
        raise ValueError(f"checkpoint '{path}' holds no readable {component} networks ({error}).") from None
    return holder["state"]["modules"]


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


# --------------------------------------------------------------------------------------
# Exported players
# --------------------------------------------------------------------------------------


def is_export(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an exported player's directory."""
    return (Path(path) / PLAYER_FILE).is_file()


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _again(path: Path) -> str:
    return f"export it again (pebs-export RUN --out {path})"


def read_player(path: str | os.PathLike) -> dict:
    """``player.json`` of an exported player, checked: its format and version, every
    algorithm registered, every weight file named; the metadata in the form of
    :func:`checkpoint_metadata` plus ``train_seed``, ``training_setup``,
    ``weights``, ``exported_commit``."""
    from pebs.losses.base import ALGORITHMS  # the registry, filled by importing pebs.losses

    path = Path(path)
    file = path / PLAYER_FILE
    try:
        meta = json.loads(file.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"exported player '{file}' is not readable JSON ({error}); {_again(path)}.") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"'{file}' is not a pebs player file (its format is not {FORMAT!r}); {_again(path)}.")
    if meta.get("version") != VERSION:
        raise ValueError(
            f"'{file}' has version {meta.get('version')!r}, this pebs reads version {VERSION}; "
            f"{_again(path)} with this pebs."
        )
    try:
        players, weights = meta["players"], meta["weights"]
        for side, player in players.items():
            name = player["algo"]["name"]
            if name not in ALGORITHMS:
                raise ValueError(
                    f"'{file}' names algorithm {name!r} for the {side}, which is not registered "
                    f"(registered: {', '.join(sorted(ALGORITHMS))}); install the code that defines it "
                    f"or {_again(path)}."
                )
            cls = ALGORITHMS[name]
            target = player["algo"].get("_target_")
            if target is not None and target != f"{cls.__module__}.{cls.__qualname__}":
                # only registered classes are built from a player file: it imports nothing it names
                raise ValueError(
                    f"'{file}' gives the {side}'s {name} the class {target!r}, not the registered "
                    f"{cls.__module__}.{cls.__qualname__}; {_again(path)}."
                )
            if player["learner"] not in weights:
                raise ValueError(
                    f"'{file}' names no weight file for the {side}'s learner {player['learner']!r}; {_again(path)}."
                )
        for component, entry in weights.items():
            if Path(entry["file"]).name != entry["file"] or not isinstance(entry["sha256"], str):
                raise ValueError(
                    f"'{file}' names the {component} weights {entry['file']!r}, not a file beside it "
                    f"with its sha256; {_again(path)}."
                )
        int(meta["env"]["resolution"])
    except (KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"'{file}' lacks {error} of a pebs player file; {_again(path)}.") from None
    return meta


def read_weights(path: str | os.PathLike, component: str) -> dict[str, torch.Tensor]:
    """The tensors of learner ``component`` of an exported player, after checking the file
    against the sha256 its ``player.json`` records."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(path)
    entry = read_player(path)["weights"].get(component)
    if entry is None:
        raise ValueError(f"exported player '{path}' holds no {component} networks; pick a player that has them.")
    file = path / entry["file"]
    if not file.is_file():
        raise ValueError(f"exported player '{path}': its weight file {entry['file']} is missing; {_again(path)}.")
    if _sha256(file) != entry["sha256"]:
        raise ValueError(
            f"exported player '{path}': {entry['file']} does not match the sha256 in {PLAYER_FILE} "
            f"(altered or partly copied); {_again(path)}."
        )
    try:
        return load_file(str(file))
    except (SafetensorError, OSError) as error:
        raise ValueError(
            f"exported player '{path}': {entry['file']} is not a readable safetensors file ({error}); {_again(path)}."
        ) from None


def write_player(out: str | os.PathLike, weights: dict[str, dict[str, torch.Tensor]], meta: dict) -> Path:
    """Write an exported player to ``out``: ``weights`` maps each learner's component name to
    the tensors it acts with; ``meta`` is the rest of ``player.json`` (without ``format``,
    ``version`` and ``weights``, which this adds). An existing player at ``out`` is replaced
    whole; anything else there is refused."""
    from safetensors.torch import save_file

    out = Path(out)
    if out.exists() and not is_export(out):
        raise ValueError(
            f"--out {out} exists and is not an exported player; give a new folder (an export there "
            f"would replace what it holds)."
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        files = {}
        for component, tensors in weights.items():
            file = f"{component}.safetensors"
            tensors = {k: v.cpu().clone().contiguous() for k, v in tensors.items()}
            save_file(tensors, str(staging / file), metadata={"format": FORMAT, "component": component})
            os.chmod(staging / file, 0o644)
            files[component] = {"file": file, "sha256": _sha256(staging / file)}
        atomic_write_json(staging / PLAYER_FILE, {"format": FORMAT, "version": VERSION, **meta, "weights": files})
        os.chmod(staging, 0o755)
        replace_dir(staging, out)  # the complete player appears at once
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out


def copy_player(source: str | os.PathLike, out: str | os.PathLike, sides: Iterable[str]) -> Path:
    """Copy the exported player ``source`` to ``out`` with only the networks of ``sides``
    (``pursuer`` and/or ``evader``): their ``players`` entries and their learners' weight files,
    the tensors unchanged (they play as the source does); the rest of ``player.json`` is kept."""
    meta = read_player(source)
    sides = sorted(set(sides))
    missing = [side for side in sides if side not in meta["players"]]
    if missing or not sides:
        raise ValueError(
            f"exported player '{source}' has the sides {sorted(meta['players'])}, not {sides}; "
            f"keep some of the sides it has."
        )
    players = {side: meta["players"][side] for side in sides}
    weights = {p["learner"]: read_weights(source, p["learner"]) for p in players.values()}
    rest = {k: v for k, v in meta.items() if k not in ("format", "version", "weights")}
    rest["players"] = players
    rest["agents"] = [agent for agent in meta.get("agents", sides) if agent in players]
    return write_player(out, weights, rest)
