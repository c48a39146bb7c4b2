"""What an analysis command writes: figures, summary JSON and index.html, through one `Report`.

    report = Report(folder)
    report.figure(figs.plasticity(...), "plasticity.png", "Total plasticity dW_t, summed over layers.")
    report.table("Freeze", ("", "before", "after"), rows)
    report.write(summary, title="analyze: runs/x")     # summary.json (+ "figures") and index.html

Every file goes through `engine.files` (atomic; non-finite numbers as {"__float__": "nan"}).
"""

from __future__ import annotations

import html
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from engine.files import atomic_write_bytes, atomic_write_text, decode, jsonable, write_json

__all__ = ["Report", "flatten", "save_figure", "write_index", "write_json"]


def save_figure(fig: Figure, folder: Path | str, name: str) -> str:
    """Save as folder/name (PNG), atomically, and return the name."""
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png")
    atomic_write_bytes(Path(folder) / name, png.getvalue())
    return name


class Report:
    """The output folder of one analysis command: figures and tables as they are made, then
    `write(summary)` writes the summary JSON (with the figures' names under "figures") and the index."""

    def __init__(self, folder: Path | str):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.figures: list[tuple[str, str]] = []
        self.tables: list[tuple[str, Sequence[str], Sequence[Sequence[Any]]]] = []

    def figure(self, fig: Figure, name: str, caption: str) -> str:
        self.figures.append((save_figure(fig, self.folder, name), caption))
        return name

    def table(self, title: str, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        self.tables.append((title, header, rows))

    @property
    def figure_names(self) -> list[str]:
        return [name for name, _ in self.figures]

    def write(self, summary: dict, title: str, json_name: str = "summary.json", notes: Sequence[str] = ()) -> dict:
        summary["figures"] = self.figure_names
        write_json(self.folder / json_name, summary, indent=2, sort_keys=False)
        write_index(self.folder, title, self.figures, summary, self.tables, notes)
        return summary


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
    value = decode(jsonable(value))
    if isinstance(value, float):
        return f"{value:.6g}" if value == value else "n/a"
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
    parts.append(_table(flatten(decode(jsonable(summary))), ("key", "value")))
    parts.append("</body></html>")
    path = folder / "index.html"
    atomic_write_text(path, "\n".join(parts))
    return path
