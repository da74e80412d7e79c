"""Result files written so that an interrupted run never leaves a half-written one.

``write_json_atomic`` serialises first, writes a temporary file next to the target and renames
it over the target (an atomic replace on POSIX file systems): a reader sees the old file or the
new one, and a failure (an object JSON cannot encode, a full disk, a kill) leaves the old file as
it was.

``json_text`` is the one serialiser: strict JSON, with every non-finite float (NaN, +-inf,
numpy scalars included) written as ``null``, since JSON has no NaN and a reader such as
``jq`` or JavaScript's ``JSON.parse`` rejects Python's ``NaN`` token.

``tree_commit`` is the commit a result names: the tree's short commit, ``-dirty`` where
tracked files differ from it.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess

import numpy as np


def _finite_or_none(obj):
    """``obj`` with non-finite floats replaced by None, recursing into dicts, lists, tuples."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def json_text(obj, *, indent: int | None = None) -> str:
    """Strict JSON text of ``obj``; non-finite floats become ``null``.

    Args:
      obj: dicts, lists, tuples, str, int, float, bool, None and numpy scalars.
      indent: JSON indentation (None: one line).

    Raises:
      TypeError: if ``obj`` holds anything else.
    """
    return json.dumps(_finite_or_none(obj), indent=indent, allow_nan=False)


def write_json_atomic(path, obj, *, indent: int = 1) -> pathlib.Path:
    """Write ``obj`` as JSON to ``path`` atomically, creating parent folders.

    Args:
      path: target file.
      obj: a JSON-serialisable object (see ``json_text``; NaN and inf are written as null).
      indent: JSON indentation.

    Returns:
      The path written.

    Raises:
      TypeError: if ``obj`` is not JSON-serialisable (``path`` is left untouched).
    """
    return write_text_atomic(path, json_text(obj, indent=indent))  # fails before writing


def write_text_atomic(path, text: str) -> pathlib.Path:
    """Write ``text`` to ``path`` atomically (a temporary file, then a rename), creating
    parent folders; returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def tree_commit(repo=None) -> str | None:
    """The short commit of the tree the code runs from, with ``-dirty`` appended where tracked
    files differ from it; ``KANGAROO_COMMIT`` where set (a copy of the tree without git
    history); None where git cannot tell.

    Args:
      repo: the repository folder (default: the one holding the ``kangaroo_mjx`` package).
    """
    env = os.environ.get("KANGAROO_COMMIT")
    if env:
        return env
    repo = repo or pathlib.Path(__file__).resolve().parents[1]

    def git(*args):
        return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True,
                              timeout=10)

    try:
        head = git("rev-parse", "--short", "HEAD")
        if head.returncode != 0 or not head.stdout.strip():
            return None
        dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty else "")
