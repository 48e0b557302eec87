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


# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's maximum: blocks below it come from the heap
_TRIM_THRESHOLD_BYTES = 1 << 30  # freed heap memory kept for reuse before returning it to the OS


def reuse_freed_image_buffers() -> bool:
    """Let glibc reuse freed image stacks instead of mapping fresh pages for each one.

    Every env-step allocates new ``[B, 3, R, R]`` uint8 image tensors (12.6 MB a player at
    B = 256, R = 128). By default glibc serves blocks that large with ``mmap`` and unmaps
    them when freed, so a step can pay ~700 page faults and the kernel zeroing the pages;
    with these settings the freed blocks stay in the heap and the next step reuses them.
    Process-wide, so only the command-line apps call it. Returns False where it does not
    apply (not glibc).
    """
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)
    )
