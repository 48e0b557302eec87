"""``pebs-export``'s work: a trained run's players as only what they need to act.

Reads the latest checkpoint of a ``pebs-train`` run, rebuilds each learner acting-only and
writes it as an exported player (:func:`pebs.checkpoints.write_player`, where the format is
described); it plays the same actions as its run dir, bit for bit (a test pins that).
"""

from __future__ import annotations

import os
from pathlib import Path

from pebs.checkpoints import (
    checkpoint_metadata,
    is_export,
    learner_from_checkpoint,
    resolve_checkpoint,
    run_of,
    write_player,
)
from pebs.io import code_commit
from pebs.runs import training_setup

__all__ = ["export_run"]


def export_run(run: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Export the players of ``run`` (a run dir or one of its checkpoints) into ``out``."""
    checkpoint = resolve_checkpoint(run)
    if is_export(checkpoint):
        raise ValueError(f"'{run}' is already an exported player; copy the directory instead.")
    meta = checkpoint_metadata(checkpoint)
    run_root = run_of(checkpoint)
    train_seed, setup = training_setup(run_root)
    out = Path(out)
    if out.exists() and not is_export(out):
        raise ValueError(
            f"--out {out} exists and is not an exported player; give a new folder (an export there "
            f"would replace what it holds)."
        )
    weights = {}
    for side, player in sorted(meta["players"].items()):
        component = player.get("learner", side)
        if component in weights:
            continue  # one learner for both sides (MADDPG): one file
        learner, _ = learner_from_checkpoint(checkpoint, side, acting_only=True)
        weights[component] = learner.acting_state_dict()
    return write_player(
        out,
        weights,
        {
            **meta,
            "train_seed": train_seed,
            "training_setup": setup,
            "source_run": run_root.name,
            "exported_commit": code_commit(),
        },
    )
