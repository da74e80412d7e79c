"""Result files written so that an interrupted run never leaves a half-written one.

``write_json_atomic`` serialises first, writes a temporary file next to the target and renames
it over the target (an atomic replace on POSIX file systems): a reader sees the old file or the
new one, and a failure (an object JSON cannot encode, a full disk, a kill) leaves the old file as
it was.
"""

from __future__ import annotations

import json
import os
import pathlib


def write_json_atomic(path, obj, *, indent: int = 1) -> pathlib.Path:
    """Write ``obj`` as JSON to ``path`` atomically, creating parent folders.

    Args:
      path: target file.
      obj: a JSON-serialisable object.
      indent: JSON indentation.

    Returns:
      The path written.

    Raises:
      TypeError: if ``obj`` is not JSON-serialisable (``path`` is left untouched).
    """
    path = pathlib.Path(path)
    text = json.dumps(obj, indent=indent)  # fails before anything is touched
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path
