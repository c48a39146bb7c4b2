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

#: A rollout walks when its mean forward velocity reaches this fraction of the target velocity (the
#: paper counts runs with "sustained locomotion" without giving its test; this is ours).
WALKING_FRACTION = 0.5


def _paper_go1() -> dict:
    from engine._toml import tomllib
    from engine.config import CONFIG_DIR

    with open(CONFIG_DIR / "paper" / "go1.toml", "rb") as handle:
        return tomllib.load(handle)


def _paper_counts(paper: dict | None) -> str:
    if paper is None:
        return "-"
    return f"{paper['sustained_locomotion']} / {paper['fixed_point']} / {paper['limit_cycle']}"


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
    """`python run.py gait RUN_DIR...` (run folders or suites): Go1 runs, mean foot air time vs forward
    velocity, each classified as the paper does: sustained locomotion or not (the majority of its
    rollouts reach WALKING_FRACTION of the target velocity), and if so a fixed point or a limit cycle
    (the majority of its rollouts meet the criterion with rho, default the task's: 0.4 for Go1);
    counted per controller beside the paper's counts."""
    from .table import collect

    if not runs:
        raise AnalysisError("gait needs at least one run")
    found = collect(runs)
    loaded = [load(e["path"]) for e in found]
    controllers = [e["controller"] for e in found]
    for r in loaded:
        if not task_of(r).feet:
            raise AnalysisError(
                f"gait needs runs of a legged task that reports foot air time ({', '.join(tasks_with('feet'))}); "
                f"{run_name(r)} is {r.config.task.id!r}"
            )
    rho = default_rho(loaded[0].config.task.id) if rho is None else float(rho)
    if out is None:
        first = Path(runs[0])
        out = first / "gait" if (first / "suite.json").exists() else run_path(loaded[0]).parent / "gait"
    entries = []
    for r, controller in zip(loaded, controllers):
        kw = {"steps": None} if seconds is None else {"seconds": seconds}
        plastic = is_plastic(r)
        record = ("weights", "rewards", "velocity") if plastic else ("rewards", "velocity")
        traj = dep.deploy_run(
            r, select(r, "best"), seeds=np.arange(rollouts) + seed, record=record, threads=threads, **kw
        )
        vel = traj.final_info.get("episode_mean_velocity")
        air = traj.final_info.get("episode_mean_air_time")
        target = r.config.task.kwargs.get("target_velocity", task_of(r).default_config().target_velocity)
        walking = np.asarray(vel) >= WALKING_FRACTION * target if vel is not None else np.zeros(rollouts, bool)
        entry = {
            "run": run_name(r),
            "controller": controller,
            "sustained_locomotion": bool(walking.mean() > 0.5),
            "walking_rollouts": int(walking.sum()),
            "rollouts": rollouts,
            "steps": traj.steps,
            "mean_velocity": float(np.mean(vel)) if vel is not None else float(np.nanmean(traj.info["x_velocity"])),
            "mean_air_time": float(np.mean(air)) if air is not None else None,
            "return_mean": float(traj.returns().mean()),
            "target_velocity": target,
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
    paper = _paper_go1()
    counts = {}
    for controller in dict.fromkeys(controllers):
        group = [e for e in entries if e["controller"] == controller]
        walking = [e for e in group if e["sustained_locomotion"]]
        counts[controller] = {
            "runs": len(group),
            "sustained_locomotion": len(walking),
            "fixed_point": sum(e["attractor"] == "fixed point" for e in walking),
            "limit_cycle": sum(e["attractor"] == "limit cycle" for e in walking),
            "paper": paper.get(controller),
        }
    report.table(
        "Runs per controller (the paper's counts beside: 30 runs each)",
        ("controller", "runs", "sustained locomotion", "fixed point", "limit cycle", "paper (sustained / fp / lc)"),
        [
            (
                c,
                n["runs"],
                n["sustained_locomotion"],
                n["fixed_point"],
                n["limit_cycle"],
                _paper_counts(n["paper"]),
            )
            for c, n in counts.items()
        ],
    )
    summary = {
        "command": "gait",
        "rho": rho,
        "rollouts": rollouts,
        "seed": seed,
        "walking_fraction": WALKING_FRACTION,
        "counts": counts,
        "runs": entries,
    }
    rows = [
        (Path(e["run"]).name, e["mean_velocity"], e["mean_air_time"], e["attractor"], e.get("fraction_fixed_point"))
        for e in entries
    ]
    report.table("Runs", ("run", "v_x (m/s)", "air time (s)", "attractor", "fraction fixed point"), rows)
    report.write(summary, "gait")
    return summary
