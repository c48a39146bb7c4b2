"""One way to write files: atomically, and JSON with one convention for the numbers JSON lacks.

Every file the engine writes (run folders, checkpoints, analysis reports, benchmark reports, figures)
goes through `atomic_write_bytes`: a temporary file in the same folder, flushed and fsynced, renamed
over the target, then the folder fsynced, so that a reader (or a run killed at any moment) sees the
old content or the new, never a part.

JSON: standard JSON has no NaN or infinity, so a non-finite float is written as
``{"__float__": "nan" | "inf" | "-inf"}`` (lossless: a best fitness of -inf reads back as -inf);
`read_json` and `decode` turn those back into floats. `jsonable` also turns numpy scalars and arrays,
tuples and paths into plain JSON data.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "decode",
    "dumps",
    "jsonable",
    "read_json",
    "write_json",
]

FLOAT_TAG = "__float__"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Mode of the files written: what open() would give (0o666 less the umask; mkstemp's is 0o600), so
#: that a run folder shared with a group reads as any other file of the user's.
FILE_MODE = 0o666 & ~_umask()


def _fsync_directory(directory: Path) -> None:
    """Make a rename durable: the directory entry must reach the disk, not only the file data."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows cannot open directories; the rename is still atomic there
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old content or the new, never a part.

    Writes a temp file in the same directory (``os.replace`` is atomic only within a file
    system), flushes and fsyncs it, then renames it over ``path``. On any error the temp file is
    removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    _fsync_directory(path.parent)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    """``atomic_write_bytes`` for text."""
    atomic_write_bytes(path, text.encode(encoding))


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON data: numpy scalars and arrays to Python, tuples to lists, paths to
    strings, non-finite floats tagged ``{"__float__": ...}``. Raises ``TypeError`` for anything else
    (an object that JSON cannot hold must not be written as something else silently)."""
    if isinstance(value, dict):
        return {str(key): jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isfinite(value):
            return value
        return {FLOAT_TAG: "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")}
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serializable: {type(value).__name__}")


def decode(value: Any) -> Any:
    """Inverse of `jsonable` for what JSON gives back: tagged floats become floats again."""
    if isinstance(value, dict):
        if set(value) == {FLOAT_TAG}:
            return float(value[FLOAT_TAG])
        return {key: decode(item) for key, item in value.items()}
    if isinstance(value, list):
        return [decode(item) for item in value]
    return value


def dumps(data: Any, indent: int | None = None, sort_keys: bool = False) -> str:
    """Standard JSON text of ``data`` (see `jsonable`)."""
    return json.dumps(jsonable(data), indent=indent, sort_keys=sort_keys, allow_nan=False)


def write_json(path: str | os.PathLike, data: Any, indent: int = 1, sort_keys: bool = True) -> Path:
    """Write ``data`` as JSON (one trailing newline) atomically; returns the path."""
    path = Path(path)
    atomic_write_text(path, dumps(data, indent=indent, sort_keys=sort_keys) + "\n")
    return path


def read_json(path: str | os.PathLike) -> Any:
    """Read JSON written by `write_json` (tagged floats decoded)."""
    return decode(json.loads(Path(path).read_text(encoding="utf-8")))
