"""Shared pieces of the Hydra command-line apps."""
from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

CONFIG_PATH = str(Path(__file__).resolve().parents[2] / "conf")


def user_errors_are_one_line(task):
    """Print a user's mistake (bad file, bad value) as one sentence on stderr and exit 2.

    ``ValueError`` (``InvalidPolygonError`` is one), ``FileNotFoundError`` and ``KeyError``
    raised by the task are taken as the user's input being wrong; set ``PEBS_DEBUG=1`` to
    get the traceback instead.
    """

    @functools.wraps(task)
    def wrapper(*args, **kwargs):
        try:
            return task(*args, **kwargs)
        except (ValueError, FileNotFoundError, KeyError) as error:
            if os.environ.get("PEBS_DEBUG"):
                raise
            message = error.args[0] if error.args else str(error)
            print(f"error: {message}", file=sys.stderr)
            sys.exit(2)

    return wrapper


def run_dir() -> Path:
    """The Hydra run (or multirun job) directory of the current job."""
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)
