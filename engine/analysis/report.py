"""Output files of the analyses: JSON written atomically, figures saved with the Agg backend, index.html."""

from __future__ import annotations

import html
import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["jsonable", "write_json", "write_index", "flatten"]


def jsonable(value: Any) -> Any:
    """Plain JSON data: numpy scalars and arrays to Python, NaN/inf to None, tuples to lists."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json(path: Path | str, data: Any) -> Path:
    """Write data as JSON atomically: a temporary file in the same folder, then os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            json.dump(jsonable(data), handle, indent=2, sort_keys=False, allow_nan=False)
            handle.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, scalar) pairs of nested dicts; lists of scalars shown as one value."""
    rows: list[tuple[str, Any]] = []
    if isinstance(data, dict):
        for k, v in data.items():
            rows.extend(flatten(v, f"{prefix}{k}."))
    elif isinstance(data, (list, tuple)) and data and all(isinstance(v, dict) for v in data):
        for i, v in enumerate(data):
            rows.extend(flatten(v, f"{prefix}{i}."))
    else:
        rows.append((prefix[:-1], data))
    return rows


def _format(value: Any) -> str:
    value = jsonable(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        if len(value) > 12:
            return "[" + ", ".join(_format(v) for v in value[:12]) + f", ... ({len(value)} values)]"
        return "[" + ", ".join(_format(v) for v in value) + "]"
    if value is None:
        return "n/a"
    return str(value)


def _table(rows: Sequence[Sequence[Any]], header: Sequence[str] | None = None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(_format(v))}</td>" for v in row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def write_index(
    folder: Path | str,
    title: str,
    figures: Sequence[tuple[str, str]],
    summary: dict,
    tables: Sequence[tuple[str, Sequence[str], Sequence[Sequence[Any]]]] = (),
    notes: Sequence[str] = (),
) -> Path:
    """index.html in folder: figures (file name, caption), extra tables (title, header, rows), and
    every number of `summary` as a key/value table."""
    folder = Path(folder)
    parts = [
        "<!DOCTYPE html>",
        "<html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
        "img{max-width:100%;border:1px solid #ddd}table{border-collapse:collapse;margin:0.5em 0 1.5em}"
        "td,th{border:1px solid #ccc;padding:2px 8px;font-size:13px;text-align:left}"
        "figure{margin:1.5em 0}figcaption{color:#444;font-size:14px}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for note in notes:
        parts.append(f"<p>{html.escape(note)}</p>")
    for name, caption in figures:
        parts.append(
            f"<figure><img src='{html.escape(name)}' alt='{html.escape(caption)}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    for table_title, header, rows in tables:
        parts.append(f"<h2>{html.escape(table_title)}</h2>")
        parts.append(_table(rows, header))
    parts.append("<h2>All numbers</h2>")
    parts.append(_table(flatten(jsonable(summary)), ("key", "value")))
    parts.append("</body></html>")
    path = folder / "index.html"
    tmp = folder / ".index.html.tmp"
    tmp.write_text("\n".join(parts))
    os.replace(tmp, path)
    return path
