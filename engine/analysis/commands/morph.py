"""`python run.py morph RUN_DIR`: an Ant rule on the mutilated-leg variants."""

from __future__ import annotations

import dataclasses

import numpy as np

from engine import deploy as dep

from .. import figures as figs
from ..experiments import mean_ci
from ..inputs import (
    AnalysisError,
    genome_choice,
    load,
    out_dir,
    run_name,
    select,
)
from ..report import Report

ANT_TASKS = ("Ant-v5", "han/AntMutilated-v0")
ANT_LEGS = ("none", "FR", "FL", "RL", "RR")


def morph(
    run,
    seeds: int = 30,
    seconds: float | None = None,
    genome="best",
    seed: int = 0,
    out=None,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py morph RUN_DIR`: AntMutilated none/FR/FL/RL/RR x seeds, mean return with 95 % CI."""
    run = load(run)
    import envs

    if run.config.task.id not in ANT_TASKS:
        raise AnalysisError(
            f"morph needs an Ant run (Ant-v5 or han/AntMutilated-v0); this run's task is {run.config.task.id!r}"
        )
    if seeds < 1:
        raise AnalysisError("--seeds must be >= 1")
    which = genome_choice(genome)
    genome_vec = select(run, which)
    # the run's task settings in full (its own defaults included), as AntMutilated keywords
    base = dataclasses.asdict(envs.TASKS[run.config.task.id].Config())
    base.update(dict(run.config.task.kwargs))
    fields = {f.name for f in dataclasses.fields(envs.TASKS["han/AntMutilated-v0"].Config)}
    kwargs = {k: v for k, v in base.items() if k in fields and k not in ("leg", "legs")}
    if run.config.task.id == "han/AntMutilated-v0":
        trained = run.config.task.kwargs.get("legs") or [run.config.task.kwargs.get("leg", "none")]
    else:
        trained = ["none"]
    kwargs["legs"] = list(ANT_LEGS)
    folder = out_dir(out, run, "morph")
    kw = {"steps": None} if seconds is None else {"seconds": seconds}
    n = len(ANT_LEGS) * seeds
    env_seeds = seed + np.arange(n) // len(ANT_LEGS)  # sim i: leg i % 5, seed i // 5
    traj = dep.deploy_run(
        run,
        np.repeat(genome_vec, n, axis=0),
        seeds=env_seeds,
        task_id="han/AntMutilated-v0",
        task_kwargs=kwargs,
        record=("rewards", "velocity"),
        threads=threads,
        **kw,
    )
    returns = traj.returns()
    variants = []
    for v, leg in enumerate(ANT_LEGS):
        r = returns[v :: len(ANT_LEGS)]
        ci = mean_ci(r)
        variants.append(
            {
                "leg": leg,
                "seen": leg in trained,
                **ci,
                "returns": r,
                "mean_steps": float(traj.lengths[v :: len(ANT_LEGS)].mean()),
            }
        )
    seen = [v for v in variants if v["seen"]]
    unseen = [v for v in variants if not v["seen"]]
    report = Report(folder)
    report.figure(
        figs.morph_bars(
            [v["leg"] for v in variants],
            [v["mean"] for v in variants],
            [v["ci_low"] for v in variants],
            [v["ci_high"] for v in variants],
            [v["seen"] for v in variants],
        ),
        "morph.png",
        "Mean return per leg variant with 95 % confidence intervals (Student t); blue: seen in training.",
    )
    summary = {
        "command": "morph",
        "run": run_name(run),
        "task": "han/AntMutilated-v0",
        "task_kwargs": kwargs,
        "trained_legs": trained,
        "genome": which,
        "seeds": seeds,
        "first_seed": seed,
        "steps": traj.steps,
        "dt": traj.dt,
        "episode": run.config.task.episode,
        "variants": variants,
        "seen_mean": float(np.mean([v["mean"] for v in seen])) if seen else None,
        "unseen_mean": float(np.mean([v["mean"] for v in unseen])) if unseen else None,
    }
    rows = [
        (v["leg"], "seen" if v["seen"] else "unseen", v["mean"], v["ci_low"], v["ci_high"], v["n"]) for v in variants
    ]
    report.table("Return per variant", ("leg", "", "mean", "95 % CI low", "95 % CI high", "n"), rows)
    report.write(summary, f"morph: {run_name(run)}", "morph.json")
    return summary
