"""`python run.py gait RUN_DIR...`: Go1 runs, foot air time against forward velocity."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from engine import deploy as dep

from .. import figures as figs
from ..dynamics import (
    convergence_ratio,
)
from ..inputs import (
    AnalysisError,
    default_rho,
    is_plastic,
    load,
    rollout_verdicts,
    run_name,
    run_path,
    run_tau,
    select,
    task_of,
    tasks_with,
)
from ..report import Report


def gait(
    runs: Sequence,
    rollouts: int = 5,
    seconds: float | None = None,
    rho: float | None = None,
    seed: int = 0,
    out=None,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py gait RUN_DIR...`: Go1 runs, mean foot air time vs forward velocity, attractor kind
    (rho: the fixed-point criterion's factor; default the task's, 0.4 for Go1)."""
    loaded = [load(r) for r in runs]
    if not loaded:
        raise AnalysisError("gait needs at least one run")
    for r in loaded:
        if not task_of(r).feet:
            raise AnalysisError(
                f"gait needs runs of a legged task that reports foot air time ({', '.join(tasks_with('feet'))}); "
                f"{run_name(r)} is {r.config.task.id!r}"
            )
    rho = default_rho(loaded[0].config.task.id) if rho is None else float(rho)
    if out is None:
        base = run_path(loaded[0])
        if base is None:
            raise AnalysisError("no output folder: give out=...")
        out = base.parent / "gait"
    entries = []
    for r in loaded:
        kw = {"steps": None} if seconds is None else {"seconds": seconds}
        plastic = is_plastic(r)
        record = ("weights", "rewards", "velocity") if plastic else ("rewards", "velocity")
        traj = dep.deploy_run(
            r, select(r, "best"), seeds=np.arange(rollouts) + seed, record=record, threads=threads, **kw
        )
        vel = traj.final_info.get("episode_mean_velocity")
        air = traj.final_info.get("episode_mean_air_time")
        entry = {
            "run": run_name(r),
            "rollouts": rollouts,
            "steps": traj.steps,
            "mean_velocity": float(np.mean(vel)) if vel is not None else float(np.nanmean(traj.info["x_velocity"])),
            "mean_air_time": float(np.mean(air)) if air is not None else None,
            "return_mean": float(traj.returns().mean()),
            "target_velocity": r.config.task.kwargs.get("target_velocity"),
        }
        if plastic:
            verdicts = rollout_verdicts(traj, rho, run_tau(r))
            entry["fraction_fixed_point"] = convergence_ratio(verdicts)
            entry["attractor"] = "fixed point" if entry["fraction_fixed_point"] >= 0.5 else "limit cycle"
            entry["ratios"] = [v["ratio"] for v in verdicts]
        else:
            entry["attractor"] = f"not plastic ({r.config.policy.kind})"
        entries.append(entry)
    fixed = [e["attractor"] == "fixed point" for e in entries]
    report = Report(out)
    report.figure(
        figs.gait_scatter(
            [e["mean_velocity"] for e in entries],
            [e["mean_air_time"] if e["mean_air_time"] is not None else np.nan for e in entries],
            fixed,
            [Path(e["run"]).name for e in entries],
        ),
        "gait.png",
        "Mean foot air time against mean forward velocity; o fixed point, x limit cycle "
        f"(criterion with rho = {rho:g}, majority of rollouts).",
    )
    summary = {"command": "gait", "rho": rho, "rollouts": rollouts, "seed": seed, "runs": entries}
    rows = [
        (Path(e["run"]).name, e["mean_velocity"], e["mean_air_time"], e["attractor"], e.get("fraction_fixed_point"))
        for e in entries
    ]
    report.table("Runs", ("run", "v_x (m/s)", "air time (s)", "attractor", "fraction fixed point"), rows)
    report.write(summary, "gait")
    return summary
