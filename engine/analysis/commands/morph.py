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
    task_of,
    tasks_with,
)
from ..report import Report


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
    """`python run.py morph RUN_DIR`: the robot's morphology variant (AntMutilated none/FR/FL/RL/RR) x
    seeds, mean return with 95 % CI."""
    run = load(run)
    import envs

    variant = task_of(run).morphology_variant
    if variant is None:
        raise AnalysisError(
            "morph needs a run of a robot with damaged-morphology variants "
            f"({', '.join(tasks_with('morphology_variant'))}); this run's task is {run.config.task.id!r}"
        )
    variant_class, legs = envs.task_class(variant), envs.task_class(variant).morphologies
    if seeds < 1:
        raise AnalysisError("--seeds must be >= 1")
    which = genome_choice(genome)
    genome_vec = select(run, which)
    # the run's task settings in full (its own defaults included), as the variant's keywords, less the
    # ones that pick the morphology, which the deployment sets
    one, several = variant_class.morphology_keywords
    base = dataclasses.asdict(task_of(run).Config())
    base.update(dict(run.config.task.kwargs))
    fields = {f.name for f in dataclasses.fields(variant_class.Config)}
    kwargs = {k: v for k, v in base.items() if k in fields and k not in (one, several)}
    if run.config.task.id == variant:
        trained = run.config.task.kwargs.get(several) or [run.config.task.kwargs.get(one, legs[0])]
    else:
        trained = [legs[0]]  # the intact body
    kwargs[several] = list(legs)
    folder = out_dir(out, run, "morph")
    kw = {"steps": None} if seconds is None else {"seconds": seconds}
    n = len(legs) * seeds
    env_seeds = seed + np.arange(n) // len(legs)  # sim i: leg i % 5, seed i // 5
    traj = dep.deploy_run(
        run,
        np.repeat(genome_vec, n, axis=0),
        seeds=env_seeds,
        task_id=variant,
        task_kwargs=kwargs,
        record=("rewards", "velocity"),
        threads=threads,
        **kw,
    )
    returns = traj.returns()
    variants = []
    for v, leg in enumerate(legs):
        r = returns[v :: len(legs)]
        ci = mean_ci(r)
        variants.append(
            {
                "leg": leg,
                "seen": leg in trained,
                **ci,
                "returns": r,
                "mean_steps": float(traj.lengths[v :: len(legs)].mean()),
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
        "task": variant,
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
