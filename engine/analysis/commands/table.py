"""`python run.py table DIR... --out OUT`: the paper's tables (mean and Student-t 95 % interval over
seeds) and learning curves from suite folders or run folders.

Runs are grouped into cells by (task, controller): a suite's cells by its controller names and axis
values, a plain run folder by its condition. The statistic of a run is the paper's, the best
individual's fitness at the final generation (`final`), or the best fitness so far (`best-so-far`),
or the final best genome's mean return over K fresh rollouts (`reeval`). Where a cell matches a
table of the paper (`configs/paper/table2.toml`), the paper's value stands beside ours.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from engine import deploy as dep
from engine import runs as run_folders
from engine.config import CONFIG_DIR, differing_keys, to_dict
from engine.files import atomic_write_text, read_json

from .. import figures as figs
from ..experiments import mean_ci
from ..inputs import AnalysisError, load
from ..report import Report

__all__ = ["STATISTICS", "collect", "table"]

#: What a run contributes to its cell.
STATISTICS = ("final", "best-so-far", "reeval")
COLUMNS = ("task", "controller", "n", "mean", "ci95_low", "ci95_high", "statistic")
_PAPER_TABLE = CONFIG_DIR / "paper" / "table2.toml"


def _axes_label(axes: dict) -> str:
    from engine.suite import axes_label

    return axes_label(tuple(axes.items()))


def collect(dirs) -> list[dict]:
    """Every run under the given folders: {task, controller, seed, path, config}. A suite folder
    (suite.json) gives its cells' labels; a run folder (config.json) its condition; any other folder
    is searched for run folders."""
    entries: list[dict] = []
    for folder in map(Path, dirs):
        if not folder.is_dir():
            raise AnalysisError(f"{str(folder)!r} is not a folder")
        if (folder / "suite.json").exists():
            for cell in read_json(folder / "suite.json")["cells"]:
                path = folder / cell["path"]
                if not (path / "log.jsonl").exists():
                    continue  # not started yet
                label = cell["controller"] + (f" {_axes_label(cell['axes'])}" if cell["axes"] else "")
                entries.append(_entry(path, cell["task"], label))
        elif (folder / "config.json").exists():
            config = run_folders.read_config(folder)
            entries.append(_entry(folder, config.task.id, config.condition or "custom"))
        else:
            found = sorted(p.parent for p in folder.rglob("config.json") if not (p.parent / "suite.json").exists())
            if not found:
                raise AnalysisError(f"{str(folder)!r} holds no suite (suite.json) and no run folder (config.json)")
            entries.extend(collect(found))
    if not entries:
        raise AnalysisError("no run with a log under " + ", ".join(map(str, dirs)))
    return entries


def _entry(path: Path, task: str, controller: str) -> dict:
    config = run_folders.read_config(path)
    return {"task": task, "controller": controller, "seed": config.seed, "path": path, "config": config}


def _check_cell(task: str, controller: str, members: list[dict]) -> None:
    """A cell's runs may differ in their seed only."""
    first = to_dict(members[0]["config"])
    first.pop("seed")
    for other in members[1:]:
        data = to_dict(other["config"])
        data.pop("seed")
        differing = differing_keys(first, data)
        if differing:
            raise AnalysisError(
                f"the runs of {task} {controller} differ in {', '.join(differing)} (not only the seed): "
                f"{members[0]['path']} and {other['path']}"
            )


def run_statistic(entry: dict, statistic: str, rollouts: int, threads: int | None) -> float:
    log = run_folders.read_log(entry["path"])
    if not log:
        return float("nan")
    if statistic == "final":
        value = log[-1]["best_fitness"]
    elif statistic == "best-so-far":
        value = log[-1]["best_so_far"]
    else:
        run = load(entry["path"])
        seeds = 1_000_000 + np.arange(rollouts)  # rollouts training never saw
        value = float(dep.deploy_run(run, seeds=seeds, record=("rewards",), threads=threads).returns().mean())
    return float("nan") if value is None else float(value)


def _paper_values() -> dict:
    from engine._toml import tomllib

    with open(_PAPER_TABLE, "rb") as handle:
        return tomllib.load(handle)


def format_number(value: float, digits: int = 1) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def table(dirs, out, statistic: str = "final", rollouts: int = 10, *, threads: int | None = None) -> dict:
    """Write OUT/table.{md,tex,csv}, OUT/curves.png, OUT/summary.json and OUT/index.html."""
    if statistic not in STATISTICS:
        raise AnalysisError(f"--statistic must be one of {', '.join(STATISTICS)}; got {statistic!r}")
    if rollouts < 1:
        raise AnalysisError("--rollouts must be >= 1")
    entries, unfinished = [], []
    for entry in collect(dirs):
        # the paper's statistics are read at a run's end: a run still going would enter as a shorter one
        done = len(run_folders.read_log(entry["path"])) >= entry["config"].generations
        (entries if done else unfinished).append(entry)
    if not entries:
        raise AnalysisError(f"none of the {len(unfinished)} runs under {', '.join(map(str, dirs))} has finished yet")
    cells: dict[tuple[str, str], list[dict]] = {}
    for entry in entries:
        cells.setdefault((entry["task"], entry["controller"]), []).append(entry)
    for (task, controller), members in cells.items():
        _check_cell(task, controller, members)
    paper = _paper_values()
    rows = []
    for (task, controller), members in cells.items():
        values = [run_statistic(m, statistic, rollouts, threads) for m in members]
        ci = mean_ci(values)
        reference = paper.get(task, {}).get(controller)
        rows.append(
            {
                "task": task,
                "controller": controller,
                "n": ci["n"],
                "mean": ci["mean"],
                "ci95_low": ci["ci_low"],
                "ci95_high": ci["ci_high"],
                "statistic": statistic,
                "seeds": [m["seed"] for m in members],
                "values": values,
                "generations": max(len(run_folders.read_log(m["path"])) for m in members),
                "paper_mean": None if reference is None else reference[0],
                "paper_ci95_half": None if reference is None else reference[1],
            }
        )
    folder = Path(out)
    report = Report(folder)
    _write_csv(folder / "table.csv", rows)
    left_out = f"\n{len(unfinished)} unfinished run(s) left out.\n" if unfinished else ""
    atomic_write_text(folder / "table.md", _markdown(rows, statistic) + left_out)
    atomic_write_text(folder / "table.tex", _latex(rows, statistic))
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    report.figure(
        figs.learning_curves(tasks, _curves(cells)),
        "curves.png",
        "Best fitness per generation: mean over seeds and its 95 % Student-t band, one panel per task.",
    )
    report.table(
        f"Statistic: {statistic} (mean and 95 % confidence interval over seeds)",
        ("task", "controller", "n", "mean", "95 % CI", "paper", "generations"),
        [
            (
                r["task"],
                r["controller"],
                r["n"],
                r["mean"],
                f"[{format_number(r['ci95_low'])}, {format_number(r['ci95_high'])}]",
                "-" if r["paper_mean"] is None else f"{r['paper_mean']} ± {r['paper_ci95_half']}",
                r["generations"],
            )
            for r in rows
        ],
    )
    summary = {
        "command": "table",
        "inputs": [str(d) for d in dirs],
        "statistic": statistic,
        "rows": rows,
        "unfinished": [str(e["path"]) for e in unfinished],
    }
    if statistic == "reeval":
        summary["rollouts"] = rollouts
    return report.write(summary, "table")


def _curves(cells) -> dict:
    """task -> controller -> (generations, mean, low, high) of the best fitness per generation."""
    out: dict = {}
    for (task, controller), members in cells.items():
        logs = [[r["best_fitness"] for r in run_folders.read_log(m["path"])] for m in members]
        length = max(len(log) for log in logs)
        stats = [mean_ci([log[g] for log in logs if g < len(log) and log[g] is not None]) for g in range(length)]
        mean = np.array([s["mean"] for s in stats])
        low = np.array([s["ci_low"] if math.isfinite(s["ci_low"]) else s["mean"] for s in stats])
        high = np.array([s["ci_high"] if math.isfinite(s["ci_high"]) else s["mean"] for s in stats])
        out.setdefault(task, {})[controller] = (np.arange(1, length + 1), mean, low, high)
    return out


def _write_csv(path: Path, rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow(
            [r["task"], r["controller"], r["n"], *(_csv_number(r[k]) for k in COLUMNS[3:6]), r["statistic"]]
        )
    atomic_write_text(path, buffer.getvalue())


def _csv_number(value: float) -> str:
    return "" if value is None or not math.isfinite(value) else repr(float(value))


def _markdown(rows: list[dict], statistic: str) -> str:
    lines = [
        f"Statistic: {statistic}; mean and 95 % Student-t confidence interval over seeds (n); the paper's "
        "Table 2 value (mean ± 95 % half-width, n = 16) where it has the cell.",
        "",
        "| task | controller | n | mean | 95 % CI | paper |",
        "|---|---|--:|--:|---|---|",
    ]
    for r in rows:
        paper = "-" if r["paper_mean"] is None else f"{r['paper_mean']} ± {r['paper_ci95_half']}"
        lines.append(
            f"| {r['task']} | {r['controller']} | {r['n']} | {format_number(r['mean'])} | "
            f"[{format_number(r['ci95_low'])}, {format_number(r['ci95_high'])}] | {paper} |"
        )
    return "\n".join(lines) + "\n"


def _latex(rows: list[dict], statistic: str) -> str:
    def escape(text: str) -> str:
        return text.replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")

    lines = [
        r"\begin{tabular}{@{}llrrrr@{}}",
        r"\toprule",
        r"Task & Controller & $n$ & Mean & 95\,\% CI & Paper \\ \midrule",
    ]
    for r in rows:
        paper = "--" if r["paper_mean"] is None else f"${r['paper_mean']} \\pm {r['paper_ci95_half']}$"
        lines.append(
            f"{escape(r['task'])} & {escape(r['controller'])} & {r['n']} & {format_number(r['mean'])} & "
            f"[{format_number(r['ci95_low'])}, {format_number(r['ci95_high'])}] & {paper} \\\\"
        )
    lines += [r"\bottomrule", r"\end{tabular}", f"% statistic: {escape(statistic)}"]
    return "\n".join(lines) + "\n"
