"""Checkpoints without pickle, written atomically.

A checkpoint at ``PATH`` is two files:

- ``PATH.npz``: the checkpoint itself. It holds the arrays and, under the reserved member
  ``__meta_json__``, the JSON metadata as UTF-8 bytes. It is ONE file replaced with ONE
  ``os.replace``, so a reader sees either the previous checkpoint or the new one, never a mix,
  even if the writer is killed half way through.
- ``PATH.json``: a human-readable copy of the metadata (plus the npz's sha256), written after the
  npz. It is for people and tools (``jq``); loading never reads it. A kill between the two
  replaces can leave it one save behind, which its ``npz_sha256`` field lets a reader detect.

Loading uses ``np.load(allow_pickle=False)``, so opening a checkpoint someone shared can never run
code: a file containing an object array is rejected with a ``ValueError``.

State of several components (a strategy, an observation normalizer, an RNG) is stored together
by flattening each nested state dict under a prefix (``flatten_state``): arrays go to the npz,
scalars (int, float, str, bool, None) go to the JSON metadata, keys are joined with ``/``.
Non-finite floats (a best fitness of -inf) are encoded as ``{"__float__": "-inf"}`` (the one JSON
convention of `engine.files`); Python ints of any size (PCG64 state is 128-bit) are exact in JSON.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from engine.files import atomic_write_bytes, atomic_write_text, decode, dumps

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "save_checkpoint",
    "load_checkpoint",
    "load_checkpoint_meta",
    "checkpoint_exists",
    "flatten_state",
    "unflatten_state",
    "rng_state",
    "rng_from_state",
]

META_MEMBER = "__meta_json__"
# What numpy and zipfile raise for a damaged archive; a checkpoint error is one ValueError line.
_DAMAGED = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError)
SEPARATOR = "/"
FORMAT_VERSION = 1

# Bit generators rng_from_state may construct; a whitelist so a checkpoint cannot name an
# arbitrary attribute of numpy.random.
_BIT_GENERATORS = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
    "Philox": np.random.Philox,
    "SFC64": np.random.SFC64,
    "MT19937": np.random.MT19937,
}


# --------------------------------------------------------------------------- checkpoints
def _base_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.suffix in (".npz", ".json"):
        path = path.with_suffix("")
    return path


def _npz_path(path: str | os.PathLike) -> Path:
    base = _base_path(path)
    return base.with_name(base.name + ".npz")


def _json_path(path: str | os.PathLike) -> Path:
    base = _base_path(path)
    return base.with_name(base.name + ".json")


def checkpoint_exists(path: str | os.PathLike) -> bool:
    """True if a checkpoint's npz exists at ``path`` (with or without the ``.npz`` suffix)."""
    return _npz_path(path).is_file()


def save_checkpoint(
    path: str | os.PathLike,
    arrays: Mapping[str, np.ndarray],
    meta: Mapping[str, Any],
) -> Path:
    """Atomically write ``PATH.npz`` (arrays + metadata) and then ``PATH.json`` (a readable copy).

    ``path`` may carry a ``.npz`` suffix or none. Array keys must be non-empty strings other than
    ``__meta_json__``; object arrays are refused (they would need pickle to load). ``meta`` must
    be JSON-like (dicts, lists, str, int, float incl. non-finite, bool, None). Returns the npz path.
    """
    buffer = io.BytesIO()
    members: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        if not isinstance(key, str) or not key or key == META_MEMBER:
            raise ValueError(f"invalid checkpoint array key {key!r}")
        array = np.asarray(value)
        if array.dtype.hasobject:
            raise ValueError(f"checkpoint array {key!r} has dtype object; it would need pickle")
        members[key] = array
    meta_text = dumps(dict(meta), sort_keys=True)
    members[META_MEMBER] = np.frombuffer(meta_text.encode("utf-8"), dtype=np.uint8)
    # No allow_pickle argument: numpy < 2.1 would store it as an array named "allow_pickle".
    # The hasobject check above already guarantees nothing needs pickle.
    np.savez(buffer, **members)
    npz_bytes = buffer.getvalue()

    npz_path = _npz_path(path)
    atomic_write_bytes(npz_path, npz_bytes)
    sidecar = {
        "format_version": FORMAT_VERSION,
        "npz": npz_path.name,
        "npz_sha256": hashlib.sha256(npz_bytes).hexdigest(),
        "arrays": {key: [str(a.dtype), list(a.shape)] for key, a in members.items() if key != META_MEMBER},
        "meta": json.loads(meta_text),
    }
    atomic_write_text(_json_path(path), json.dumps(sidecar, indent=1, sort_keys=True) + "\n")
    return npz_path


def _open_npz(path: str | os.PathLike):
    npz_path = _npz_path(path)
    if not npz_path.is_file():
        raise FileNotFoundError(f"no checkpoint at {npz_path}")
    try:
        archive = np.load(npz_path, allow_pickle=False)
    except PermissionError:
        raise
    except _DAMAGED as exc:  # empty, cut short, or a pickle file renamed to .npz
        raise ValueError(f"{npz_path}: not a loadable checkpoint ({_why(exc)})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ValueError(f"{npz_path}: not a loadable checkpoint (not an npz archive)")
    return npz_path, archive


def _why(exc: BaseException) -> str:
    """A short reason: numpy's own message for a pickle file suggests allow_pickle=True, which
    must never be the advice for a file someone shared."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if "pickle" in text:
        return "not an npz archive; pickled data is never loaded"
    return text[:200]


def _read_meta(npz_path: Path, archive) -> dict[str, Any]:
    if META_MEMBER not in archive.files:
        raise ValueError(f"{npz_path} is not a han checkpoint (no {META_MEMBER} member)")
    try:
        raw = archive[META_MEMBER]
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError(f"corrupt {META_MEMBER} member")
        meta = decode(json.loads(raw.tobytes().decode("utf-8")))
    except _DAMAGED as exc:
        raise ValueError(f"{npz_path}: not a loadable checkpoint ({_why(exc)})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{npz_path}: not a loadable checkpoint ({META_MEMBER} is not a JSON object)")
    return meta


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a checkpoint written by ``save_checkpoint``: ``(arrays, meta)``.

    Never unpickles: an object array raises ``ValueError`` naming the member.
    """
    npz_path, archive = _open_npz(path)
    with archive:
        meta = _read_meta(npz_path, archive)
        arrays: dict[str, np.ndarray] = {}
        for key in archive.files:
            if key == META_MEMBER:
                continue
            try:
                arrays[key] = archive[key]
            except _DAMAGED as exc:  # numpy: "Object arrays cannot be loaded when allow_pickle=False"
                raise ValueError(f"{npz_path}: refusing to load member {key!r} ({_why(exc)})") from None
    return arrays, meta


def load_checkpoint_meta(path: str | os.PathLike) -> dict[str, Any]:
    """Only the metadata of a checkpoint (reads one small member of the npz)."""
    npz_path, archive = _open_npz(path)
    with archive:
        return _read_meta(npz_path, archive)


# --------------------------------------------------------------------------- nested state
def flatten_state(prefix: str, state: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Split a nested state dict into ``(arrays, scalars)`` with keys ``prefix/a/b``.

    Arrays (numpy arrays, including 0-d) go to ``arrays``; int, float, str, bool and None go to
    ``scalars`` (store them in the checkpoint's meta). Nested dicts recurse. Keys must not contain
    ``/``. Anything else (lists, objects) raises ``TypeError`` so nothing is silently dropped.
    Several components can share one checkpoint by flattening each under its own prefix and
    merging the dicts.
    """
    arrays: dict[str, np.ndarray] = {}
    scalars: dict[str, Any] = {}

    def visit(key_prefix: str, node: Mapping[str, Any]) -> None:
        for key, value in node.items():
            if not isinstance(key, str) or not key or SEPARATOR in key:
                raise ValueError(f"state key {key!r} under {key_prefix!r} must be a non-empty str without '/'")
            full_key = f"{key_prefix}{SEPARATOR}{key}" if key_prefix else key
            if isinstance(value, Mapping):
                if not value:
                    raise ValueError(f"empty dict at {full_key!r} cannot be flattened")
                visit(full_key, value)
            elif isinstance(value, np.ndarray):
                if value.dtype.hasobject:
                    raise TypeError(f"state array {full_key!r} has dtype object")
                arrays[full_key] = value
            elif value is None or isinstance(value, (str, bool, int, float, np.bool_, np.integer, np.floating)):
                scalars[full_key] = value.item() if isinstance(value, np.generic) else value
            else:
                raise TypeError(f"state value {full_key!r} has unsupported type {type(value).__name__}")

    visit(prefix.strip(SEPARATOR), state)  # a nested prefix such as "workers/0" is allowed
    return arrays, scalars


def unflatten_state(prefix: str, arrays: Mapping[str, np.ndarray], scalars: Mapping[str, Any]) -> dict[str, Any]:
    """Rebuild the nested dict that ``flatten_state(prefix, ...)`` split; other keys are ignored."""
    prefix = prefix.strip(SEPARATOR)
    head = f"{prefix}{SEPARATOR}" if prefix else ""
    result: dict[str, Any] = {}
    found = False
    for source in (arrays, scalars):
        for full_key, value in source.items():
            if not full_key.startswith(head):
                continue
            found = True
            parts = full_key[len(head) :].split(SEPARATOR)
            node = result
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise ValueError(f"state key {full_key!r} collides with a value")
            node[parts[-1]] = value
    if not found:
        raise KeyError(f"no state under prefix {prefix!r} in checkpoint")
    return result


# --------------------------------------------------------------------------- RNG state
def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """A numpy Generator's state as plain data (str and Python ints; MT19937 adds one array).

    PCG64's 128-bit state and increment are Python ints, exact in JSON and in ``flatten_state``.
    """
    return _copy_plain(rng.bit_generator.state)


def rng_from_state(state: Mapping[str, Any]) -> np.random.Generator:
    """A Generator continuing exactly where the one passed to ``rng_state`` was."""
    name = state.get("bit_generator")
    if name not in _BIT_GENERATORS:
        raise ValueError(f"unsupported bit generator {name!r}; known: {', '.join(sorted(_BIT_GENERATORS))}")
    bit_generator = _BIT_GENERATORS[name]()
    bit_generator.state = _copy_plain(state)
    return np.random.Generator(bit_generator)


def _copy_plain(node: Any) -> Any:
    if isinstance(node, Mapping):
        return {key: _copy_plain(value) for key, value in node.items()}
    if isinstance(node, np.ndarray):
        return node.copy()
    if isinstance(node, np.integer):
        return int(node)
    return node
