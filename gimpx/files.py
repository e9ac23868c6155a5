"""Low-level file writing: atomic, durable writes and the one-entry-per-line JSON dump.

Used by the output (:mod:`gimpx.io`) and the checkpoints (:mod:`gimpx.checkpoint`); this module
imports nothing else from gimpx, so both can use it without importing each other.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, data: bytes, durable: bool = True) -> None:
    """Write ``data`` to ``path`` atomically: temporary file, flush, fsync, rename.

    A reader (or a process killed at any instant) sees either the old file or the new one,
    never a part of it (``os.replace`` is atomic on POSIX).

    Args:
        path: the file to write.
        data: its new content.
        durable: also fsync the temporary file before the rename, so that the content survives
            a crash of the machine (a power cut); call :func:`fsync_directory` on the folder
            afterwards to make the rename itself durable.

    Raises:
        OSError: when the file cannot be written (the old file, if any, is left as it was).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        if durable:
            os.fsync(fh.fileno())
    os.replace(tmp, path)


def fsync_directory(path: str | Path) -> None:
    """Make the renames in the folder ``path`` durable (no-op where folders cannot be opened).

    Args:
        path: the folder whose entries were just renamed.
    """
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def dumps_lines(data: dict[str, Any]) -> str:
    """JSON of a dict with one key per line and one line per entry of a list of dicts.

    Each value is encoded by the C encoder of :mod:`json`, so a long history costs linear time
    (the pure-Python encoder that ``indent`` selects does not).

    Args:
        data: a JSON-serialisable dict.

    Returns:
        The JSON text, ending with a newline.
    """

    def value(v: Any) -> str:
        if isinstance(v, list) and v and all(isinstance(e, dict) for e in v):
            return "[\n  " + ",\n  ".join(json.dumps(e) for e in v) + "\n ]"
        return json.dumps(v)

    return "{\n" + ",\n".join(f" {json.dumps(k)}: {value(v)}" for k, v in data.items()) + "\n}\n"
