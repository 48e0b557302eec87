"""Atomic file writes: a write interrupted at any point never leaves a broken file."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | os.PathLike, write: Callable[[str], Any]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
    try:
        write(tmp)
        os.replace(tmp, path)  # atomic on POSIX within one file system
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def replace_dir(staging: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Move a complete directory ``staging`` to ``target`` (same file system), replacing what
    was there: the old one is renamed aside first and removed after, so ``target`` is always
    either the old directory or the new one, never a half-written mix."""
    staging, target = Path(staging), Path(target)
    old = target.parent / f".{target.name}.old"
    if target.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(target, old)
    os.replace(staging, target)
    shutil.rmtree(old, ignore_errors=True)
    return target


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    def write(tmp: str) -> None:
        with open(tmp, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())

    return atomic_write(path, write)


def json_text(data: Any, indent: int = 2, _level: int = 0) -> str:
    """``data`` as JSON, nested objects and lists indented, and each object or list that holds
    no other on one line: an evaluation's 200 episode records are 200 lines, not 1400 (a
    fifth of the committed results' JSON was indentation). ``json.loads`` reads it back equal."""
    children = data.values() if isinstance(data, dict) else data if isinstance(data, (list, tuple)) else ()
    if not any(isinstance(child, (dict, list, tuple)) for child in children):
        return json.dumps(data)
    inner = " " * indent * (_level + 1)
    if isinstance(data, dict):
        # a key that is not a string gets json's own text of it (1, 2.5, true, null)
        keys = [json.dumps(k if isinstance(k, str) else json.dumps(k)) for k in data]
        items = [f"{inner}{key}: {json_text(v, indent, _level + 1)}" for key, v in zip(keys, data.values())]
        opening, closing = "{", "}"
    else:
        items = [f"{inner}{json_text(v, indent, _level + 1)}" for v in data]
        opening, closing = "[", "]"
    return opening + "\n" + ",\n".join(items) + "\n" + " " * indent * _level + closing


def atomic_write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as :func:`json_text` (and a final newline), atomically."""
    return atomic_write_text(path, json_text(data) + "\n")


def repository_root(path: Path) -> Path | None:
    """The nearest folder at or above ``path`` holding a ``.git`` (a checkout or a worktree),
    or None; published files name their paths relative to it, not this machine's."""
    path = Path(path).resolve()
    return next((p for p in [path, *path.parents] if (p / ".git").exists()), None)


def display_path(path: Path) -> str:
    """``path`` as a reader of the repository names it (``results/quick``), absolute outside one."""
    path, root = Path(path).resolve(), repository_root(path)
    return str(path.relative_to(root)) if root is not None and root != path else str(path)


def code_commit() -> str | None:
    """The git commit of the code being run (``+dirty`` with uncommitted changes), or None
    outside a git checkout; recorded in checkpoints and results."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "") if commit else None
