"""The paper's grid: moving-average window M x Hebbian frequency f_hebb x seeds, one run per cell.

GRID/M{window}_hz{hebb_hz}_seed{seed}/   a run folder each (resumable cell by cell)
GRID/grid.json                           the cells: window, hebb_hz, seed, run_dir, best and final fitness
GRID/grid.csv, GRID/grid.md              the final generation's best fitness, mean over seeds per (M, f_hebb)
GRID/heatmap.png                         that table as a heatmap
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

import numpy as np

from engine import config as cfg
from engine import runs
from engine.files import atomic_write_text, write_json


def parse_list(name: str, text: str, kind) -> list:
    try:
        values = [kind(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--{name} must be a comma-separated list of numbers; got {text!r}") from None
    if not values:
        raise ValueError(f"--{name} must name at least one value")
    return values


def cell_name(window: int, hebb_hz: float, seed: int) -> str:
    return f"M{window}_hz{hebb_hz:g}_seed{seed}"


def run_grid(base: cfg.EvolveConfig, out: Path, windows, hebb_hz, seeds, progress=None) -> list[dict]:
    from engine.evolve import evolve

    out = Path(out)
    configs = {}  # every cell's config is checked before the first one runs
    for window in windows:
        for hz in hebb_hz:
            for seed in seeds:
                policy = dataclasses.replace(base.policy, kind="hebbian", window=window, hebb_hz=hz)
                configs[window, hz, seed] = cfg.validate(
                    dataclasses.replace(base, policy=policy, seed=seed, condition=base.condition)
                )
    out.mkdir(parents=True, exist_ok=True)
    cells = []
    for window in windows:
        for hz in hebb_hz:
            for seed in seeds:
                config = configs[window, hz, seed]
                run_dir = out / cell_name(window, hz, seed)
                summary_path = run_dir / "summary.json"
                resume = (run_dir / "config.json").exists()
                if (
                    resume
                    and summary_path.exists()
                    and runs.read_log(run_dir)
                    and len(runs.read_log(run_dir)) >= config.generations
                ):
                    summary = __import__("json").loads(summary_path.read_text())
                else:
                    printer = progress(f"[{cell_name(window, hz, seed)}] ") if progress else None
                    summary = evolve(config, run_dir, resume=resume, on_generation=printer)
                cells.append(
                    {
                        "window": window,
                        "hebb_hz": hz,
                        "seed": seed,
                        "run_dir": run_dir.name,
                        "best_fitness": summary["best_fitness"],
                        "final_fitness": runs.read_log(run_dir)[-1]["best_fitness"],
                    }
                )
                write_json(out / "grid.json", {"cells": cells})
    write_tables(out, cells, windows, hebb_hz)
    return cells


def fitness_table(cells, windows, hebb_hz) -> np.ndarray:
    table = np.full((len(windows), len(hebb_hz)), np.nan)
    for i, window in enumerate(windows):
        for j, hz in enumerate(hebb_hz):
            values = [
                c["final_fitness"]
                for c in cells
                if c["window"] == window and c["hebb_hz"] == hz and c["final_fitness"] is not None
            ]
            if values:
                table[i, j] = float(np.mean(values))
    return table


def write_tables(out: Path, cells, windows, hebb_hz) -> None:
    table = fitness_table(cells, windows, hebb_hz)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["window"] + [f"{hz:g}Hz" for hz in hebb_hz])
    for window, row in zip(windows, table):
        writer.writerow([window] + ["" if np.isnan(v) else f"{v:.2f}" for v in row])
    atomic_write_text(out / "grid.csv", buffer.getvalue())
    lines = ["| M \\ f_hebb | " + " | ".join(f"{hz:g} Hz" for hz in hebb_hz) + " |", "|---|" + "---|" * len(hebb_hz)]
    for window, row in zip(windows, table):
        lines.append(f"| {window} | " + " | ".join("-" if np.isnan(v) else f"{v:.1f}" for v in row) + " |")
    atomic_write_text(
        out / "grid.md",
        "Best individual's fitness at the final generation (mean over seeds; the paper's grid figure)\n\n"
        + "\n".join(lines)
        + "\n",
    )

    from engine.analysis import figures
    from engine.analysis.report import save_figure

    save_figure(figures.fitness_heatmap(windows, hebb_hz, table), out, "heatmap.png")
