"""Result files written so that an interrupted run never leaves a half-written one.

``write_json_atomic`` serialises first, writes a temporary file next to the target and renames
it over the target (an atomic replace on POSIX file systems): a reader sees the old file or the
new one, and a failure (an object JSON cannot encode, a full disk, a kill) leaves the old file as
it was.

``json_text`` is the one serialiser: strict JSON, with every non-finite float (NaN, +-inf,
numpy scalars included) written as ``null``, since JSON has no NaN and a reader such as
``jq`` or JavaScript's ``JSON.parse`` rejects Python's ``NaN`` token.
"""

from __future__ import annotations

import json
import math
import os
import pathlib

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
    path = pathlib.Path(path)
    text = json_text(obj, indent=indent)  # fails before anything is touched
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
