"""`python run.py grid-report GRID_DIR`: convergence over the M x f_hebb grid beside the fitness."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from engine import deploy as dep
from engine.files import decode, jsonable, read_json, write_json

from .. import figures as figs
from ..dynamics import (
    convergence_ratio,
)
from ..inputs import (
    AnalysisError,
    default_rho,
    load,
    require_plastic,
    rollout_verdicts,
    run_tau,
    select,
)
from ..report import Report

FITNESS = ("final", "best-so-far")


def _suite_cells(grid_dir: Path) -> list[dict]:
    """The started cells of a suite over M x f_hebb: its axes policy.window and policy.hebb_hz, or its
    controllers when they differ only there (conditions B, C, D, E are M 1/10 x tau 1/4)."""
    cells = []
    for cell in read_json(grid_dir / "suite.json")["cells"]:
        run_dir = grid_dir / cell["path"]
        if (run_dir / "config.json").exists():
            cells.append({"axes": cell["axes"], "seed": cell["seed"], "run_dir": run_dir})
    if not cells:
        raise AnalysisError(f"no cell of the suite {str(grid_dir)!r} has started")
    if all("policy.window" in c["axes"] and "policy.hebb_hz" in c["axes"] for c in cells):
        return [
            {
                "window": int(c["axes"]["policy.window"]),
                "hebb_hz": float(c["axes"]["policy.hebb_hz"]),
                "seed": c["seed"],
                "run_dir": c["run_dir"],
            }
            for c in cells
        ]
    return _cells_from_configs(grid_dir, cells)


def _cells_from_configs(grid_dir: Path, cells: list[dict]) -> list[dict]:
    """Window and f_hebb read from each cell's run config; every other setting must agree across cells."""
    from engine import config as cfg
    from engine import runs

    out, reference = [], None
    for cell in cells:
        config = runs.read_config(cell["run_dir"])
        tau = cfg.update_every(config.policy, dep.task_dt(config.task.id, dict(config.task.kwargs)))
        f_nn = 1.0 / dep.task_dt(config.task.id, dict(config.task.kwargs))
        rest = cfg.to_dict(config)
        rest.pop("seed"), rest.pop("condition", None), rest.pop("provenance", None), rest.pop("generations", None)
        for key in ("window", "update_every", "hebb_hz"):
            rest["policy"].pop(key)
        if reference is None:
            reference = rest
        elif differing := cfg.differing_keys(reference, rest):
            raise AnalysisError(
                f"{str(grid_dir)!r} is a suite whose cells differ in {', '.join(differing)}, not only in "
                "policy.window and the Hebbian frequency; grid-report needs a suite over M x f_hebb"
            )
        out.append(
            {
                "window": int(config.policy.window),
                "hebb_hz": float(f"{f_nn / tau:.6g}"),
                "seed": cell["seed"],
                "run_dir": cell["run_dir"],
            }
        )
    return out


def _grid_cells(grid_dir: Path) -> list[dict]:
    """A `run.py evolve --grid` folder's cells (grid.json), or a suite's over window x hebb_hz."""
    if (grid_dir / "suite.json").exists():
        return _suite_cells(grid_dir)
    path = grid_dir / "grid.json"
    if not path.exists():
        raise AnalysisError(f"{str(grid_dir)!r} is neither a grid folder (grid.json) nor a suite (suite.json)")
    try:
        data = read_json(path)
    except json.JSONDecodeError as error:
        raise AnalysisError(f"{path} is not valid JSON: {error}") from None
    cells = data.get("cells", data.get("runs")) if isinstance(data, dict) else data
    if not isinstance(cells, list) or not cells:
        raise AnalysisError(f"{path} lists no cells")
    out = []
    for cell in cells:
        try:
            run_dir = Path(cell["run_dir"])
            if not run_dir.is_absolute() and ((grid_dir / run_dir).exists() or not run_dir.exists()):
                run_dir = grid_dir / run_dir  # relative to the grid folder (or to the working folder)
            out.append(
                {
                    "window": int(cell["window"]),
                    "hebb_hz": float(cell["hebb_hz"]),
                    "seed": int(cell["seed"]),
                    "run_dir": run_dir,
                }
            )
        except (KeyError, TypeError, ValueError):
            raise AnalysisError(f"{path}: each cell needs window, hebb_hz, seed and run_dir; got {cell!r}") from None
    return out


CELL_CACHE = "convergence.json"


def _cell_convergence(run_dir: Path, members, rollouts, seconds, rho, seed, threads) -> dict:
    """One cell's verdicts over its top members x rollouts. Kept in RUN_DIR/convergence.json with the
    settings that made them, so that a cell whose checkpoints are gone (the committed reproduction keeps
    config, log and summary only) still reports; recomputed when the settings or the run's length differ."""
    from engine import config as cfg
    from engine import runs

    run_dir = Path(run_dir)
    config = runs.read_config(run_dir)
    settings = {
        "members": members,
        "rollouts": rollouts,
        "seconds": seconds,
        "rho": default_rho(config.task.id) if rho is None else float(rho),
        "seed": seed,
        "generations": len(runs.read_log(run_dir)),
        "config": cfg.to_dict(config),
    }
    cache = run_dir / CELL_CACHE
    if cache.exists():
        stored = read_json(cache)
        if stored.get("settings") == decode(jsonable(settings)):
            return stored["result"]
    run = load(run_dir)
    require_plastic(run, "grid-report")
    top = select(run, f"top:{members}")
    kw = {"steps": None} if seconds is None else {"seconds": seconds}
    traj = dep.deploy_run(
        run,
        np.repeat(top, rollouts, axis=0),
        seeds=np.tile(np.arange(rollouts) + seed, len(top)),
        record=("weights", "rewards"),
        threads=threads,
        **kw,
    )
    verdicts = rollout_verdicts(traj, settings["rho"], run_tau(run))
    last = np.asarray(run.fitness, float)
    finite = last[np.isfinite(last)]
    best = getattr(run, "best_fitness", None)
    result = {
        "evaluations": len(verdicts),
        "fixed_points": int(sum(v["fixed_point"] for v in verdicts)),
        "fraction_fixed_point": convergence_ratio(verdicts),
        "rho": settings["rho"],
        "best_fitness": float(best) if best is not None and np.isfinite(best) else None,
        "last_generation_best": float(finite.max()) if len(finite) else None,
        "deployment_return_mean": float(traj.returns().mean()),
        "steps": traj.steps,
    }
    write_json(cache, {"settings": settings, "result": result})
    return result


def _paper_convergence() -> dict:
    """window -> hebb_hz -> the paper's fraction of fixed points (its Table 3)."""
    from engine._toml import tomllib
    from engine.config import CONFIG_DIR

    with open(CONFIG_DIR / "paper" / "convergence.toml", "rb") as handle:
        data = tomllib.load(handle)
    return {int(w): dict(zip(map(float, data["hebb_hz"]), row)) for w, row in data["window"].items()}


def grid_report(
    grid_dir,
    members: int = 3,
    rollouts: int = 30,
    seconds: float | None = None,
    rho: float | None = None,
    seed: int = 0,
    out=None,
    *,
    fitness: str = "final",
    threads: int | None = None,
) -> dict:
    """`python run.py grid-report GRID_DIR`: convergence ratio over the M x f_hebb grid beside the fitness
    (`fitness`: the best individual's at the final generation, the paper's figure, or the best so far);
    the paper's convergence table stands beside ours (configs/paper/convergence.toml)."""
    if fitness not in FITNESS:
        raise AnalysisError(f"--fitness must be one of {', '.join(FITNESS)}; got {fitness!r}")
    grid_dir = Path(grid_dir)
    cells = _grid_cells(grid_dir)
    folder = Path(out) if out is not None else grid_dir / "report"
    results = []
    for cell in cells:
        entry = {k: (str(v) if isinstance(v, Path) else v) for k, v in cell.items()}
        try:
            entry.update(_cell_convergence(cell["run_dir"], members, rollouts, seconds, rho, seed, threads))
        except AnalysisError as error:
            entry["error"] = str(error)
        results.append(entry)
    paper = _paper_convergence()
    windows = sorted({c["window"] for c in cells})
    hzs = sorted({c["hebb_hz"] for c in cells})
    ratio = np.full((len(windows), len(hzs)), np.nan)
    fit = np.full_like(ratio, np.nan)
    table = []
    for i, w in enumerate(windows):
        for j, h in enumerate(hzs):
            sel = [r for r in results if r["window"] == w and r["hebb_hz"] == h and "evaluations" in r]
            if not sel:
                continue
            n = sum(r["evaluations"] for r in sel)
            ratio[i, j] = sum(r["fixed_points"] for r in sel) / n
            key = "last_generation_best" if fitness == "final" else "best_fitness"
            fits = [r[key] for r in sel if r[key] is not None]
            fit[i, j] = float(np.mean(fits)) if fits else np.nan
            table.append(
                {
                    "window": w,
                    "hebb_hz": h,
                    "seeds": len(sel),
                    "evaluations": n,
                    "fraction_fixed_point": float(ratio[i, j]),
                    "fitness_mean": fit[i, j],
                    "fitness_std": float(np.std(fits)) if fits else None,
                    "paper_fraction_fixed_point": paper.get(w, {}).get(h),
                }
            )
    report = Report(folder)
    report.figure(
        figs.grid_heatmaps(windows, hzs, ratio, fit),
        "grid.png",
        "Left: fraction of rollouts meeting the fixed-point criterion. Right: the runs' "
        + ("best individual's fitness at the final generation" if fitness == "final" else "best fitness so far")
        + ", mean over seeds.",
    )
    summary = {
        "command": "grid-report",
        "grid": str(grid_dir),
        "members": members,
        "rollouts": rollouts,
        "seconds": seconds,
        "windows": windows,
        "hebb_hz": hzs,
        "fraction_fixed_point": ratio,
        "fitness_statistic": fitness,
        "fitness": fit,
        "table": table,
        "cells": results,
    }
    rows = [
        (
            t["window"],
            t["hebb_hz"],
            t["seeds"],
            t["evaluations"],
            t["fraction_fixed_point"],
            t["paper_fraction_fixed_point"],
            t["fitness_mean"],
        )
        for t in table
    ]
    report.table(
        "Convergence ratio and fitness",
        (
            "M",
            "f_hebb (Hz)",
            "seeds",
            "evaluations",
            "fraction fixed point",
            "paper (HalfCheetah E, rho 0.9)",
            f"fitness ({fitness}, mean of seeds)",
        ),
        rows,
    )
    report.write(summary, f"grid-report: {grid_dir}")
    return summary
