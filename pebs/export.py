"""Exported players: a trained run's players as only what they need to act.

``pebs-export RUN [--out DIR]`` writes, from the latest checkpoint of a ``pebs-train`` run:

- ``DIR/<learner>.safetensors``, one per learner of the run (``pursuer``, ``evader``, or
  ``pursuer+evader`` for an algorithm that owns both sides, MADDPG): the acting part of its
  networks only (the policy, and for SAC-PEBS the belief encoder and decoder; no critics, no
  optimiser states), as ``safetensors`` — plain tensors, so loading a player file from
  someone else cannot run code, as a pickled checkpoint could;
- ``DIR/player.json``: what rebuilds them through the algorithm registry — each side's
  algorithm config, the env settings its networks depend on (resolution, decision interval),
  how it plays (``play_action_repeat``, ``play_steering``), the training commit, seed and
  setup (for pooling seeds), the exporting commit, and the sha256 of every weight file.

The directory is written beside ``DIR`` and renamed into place when complete, so a killed
export never leaves a half-written player; a weight file that is missing or does not match
its sha256 is refused when read, and a player file builds only registered algorithm classes
(its ``_target_`` must be the registered one). ``pursuer.checkpoint=DIR`` / ``evader.checkpoint=DIR``
accept it wherever a run dir is accepted (:mod:`pebs.baselines.learned` reads it), and it
plays the same actions as its run dir, bit for bit (a test pins that).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import torch

FORMAT = "pebs-player"  # player.json's "format"
VERSION = 1  # player.json's "version"
PLAYER_FILE = "player.json"

__all__ = ["FORMAT", "VERSION", "PLAYER_FILE", "is_export", "read_player", "read_weights", "export_run"]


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
    :func:`pebs.baselines.learned.checkpoint_metadata` plus ``train_seed``, ``training_setup``,
    ``weights``, ``exported_commit``."""
    from pebs.losses.base import ALGORITHMS

    path = Path(path)
    file = path / PLAYER_FILE
    try:
        meta = json.loads(file.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"exported player '{file}' is not readable JSON ({error}); {_again(path)}.") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"'{file}' is not a pebs player file (its format is not {FORMAT!r}); {_again(path)}.")
    if meta.get("version") != VERSION:
        raise ValueError(f"'{file}' has version {meta.get('version')!r}, this pebs reads version {VERSION}; "
                         f"{_again(path)} with this pebs.")
    try:
        players, weights = meta["players"], meta["weights"]
        for side, player in players.items():
            name = player["algo"]["name"]
            if name not in ALGORITHMS:
                raise ValueError(f"'{file}' names algorithm {name!r} for the {side}, which is not registered "
                                 f"(registered: {', '.join(sorted(ALGORITHMS))}); install the code that defines it "
                                 f"or {_again(path)}.")
            cls = ALGORITHMS[name]
            target = player["algo"].get("_target_")
            if target is not None and target != f"{cls.__module__}.{cls.__qualname__}":
                # only registered classes are built from a player file: it imports nothing it names
                raise ValueError(f"'{file}' gives the {side}'s {name} the class {target!r}, not the registered "
                                 f"{cls.__module__}.{cls.__qualname__}; {_again(path)}.")
            if player["learner"] not in weights:
                raise ValueError(f"'{file}' names no weight file for the {side}'s learner {player['learner']!r}; "
                                 f"{_again(path)}.")
        for component, entry in weights.items():
            if Path(entry["file"]).name != entry["file"] or not isinstance(entry["sha256"], str):
                raise ValueError(f"'{file}' names the {component} weights {entry['file']!r}, not a file beside it "
                                 f"with its sha256; {_again(path)}.")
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
        raise ValueError(f"exported player '{path}': {entry['file']} does not match the sha256 in {PLAYER_FILE} "
                         f"(altered or partly copied); {_again(path)}.")
    try:
        return load_file(str(file))
    except (SafetensorError, OSError) as error:
        raise ValueError(f"exported player '{path}': {entry['file']} is not a readable safetensors file "
                         f"({error}); {_again(path)}.") from None


def export_run(run: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Export the players of ``run`` (a run dir or one of its checkpoints) into ``out``."""
    from safetensors.torch import save_file

    from pebs.baselines.learned import (checkpoint_metadata, learner_from_checkpoint, resolve_checkpoint, run_of,
                                        training_setup)
    from pebs.io import atomic_write_json, code_commit, replace_dir

    checkpoint = resolve_checkpoint(run)
    if is_export(checkpoint):
        raise ValueError(f"'{run}' is already an exported player; copy the directory instead.")
    meta = checkpoint_metadata(checkpoint)
    run_root = run_of(checkpoint)
    train_seed, setup = training_setup(run_root)
    out = Path(out)
    if out.exists() and not is_export(out):
        raise ValueError(f"--out {out} exists and is not an exported player; give a new folder (an export there "
                         f"would replace what it holds).")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        weights = {}
        for side, player in sorted(meta["players"].items()):
            component = player.get("learner", side)
            if component in weights:
                continue  # one learner for both sides (MADDPG): one file
            learner, _ = learner_from_checkpoint(checkpoint, side, acting_only=True)
            file = f"{component}.safetensors"
            tensors = {k: v.cpu().clone().contiguous() for k, v in learner.acting_state_dict().items()}
            save_file(tensors, str(staging / file), metadata={"format": FORMAT, "component": component})
            os.chmod(staging / file, 0o644)
            weights[component] = {"file": file, "sha256": _sha256(staging / file)}
        player_meta = {"format": FORMAT, "version": VERSION, **meta, "weights": weights,
                       "train_seed": train_seed, "training_setup": setup,
                       "source_run": run_root.name, "exported_commit": code_commit()}
        atomic_write_json(staging / PLAYER_FILE, player_meta)
        os.chmod(staging, 0o755)
        replace_dir(staging, out)  # the complete player appears at once
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out
