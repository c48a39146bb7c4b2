"""`python run.py morph RUN_DIR`: an Ant rule on the mutilated-leg variants."""

from __future__ import annotations

import dataclasses
from pathlib import Path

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


def _variants(run, seeds: int, seconds, which, seed: int, threads) -> dict:
    """One run's rule on every morphology variant, `seeds` rollouts each: per variant the mean return
    with its 95 % CI over the rollouts."""
    import envs

    variant = task_of(run).morphology_variant
    if variant is None:
        raise AnalysisError(
            "morph needs a run of a robot with damaged-morphology variants "
            f"({', '.join(tasks_with('morphology_variant'))}); this run's task is {run.config.task.id!r}"
        )
    variant_class, legs = envs.task_class(variant), envs.task_class(variant).morphologies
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
        variants.append(
            {
                "leg": leg,
                "seen": leg in trained,
                **mean_ci(r),
                "returns": r,
                "mean_steps": float(traj.lengths[v :: len(legs)].mean()),
            }
        )
    return {
        "task": variant,
        "task_kwargs": kwargs,
        "trained_legs": trained,
        "steps": traj.steps,
        "dt": traj.dt,
        "variants": variants,
    }


def _seen_unseen(variants) -> dict:
    seen = [v["mean"] for v in variants if v["seen"]]
    unseen = [v["mean"] for v in variants if not v["seen"]]
    return {
        "seen_mean": float(np.mean(seen)) if seen else None,
        "unseen_mean": float(np.mean(unseen)) if unseen else None,
    }


def _bars(report: Report, variants, name: str, caption: str) -> None:
    report.figure(
        figs.morph_bars(
            [v["leg"] for v in variants],
            [v["mean"] for v in variants],
            [v["ci_low"] for v in variants],
            [v["ci_high"] for v in variants],
            [v["seen"] for v in variants],
        ),
        name,
        caption,
    )


def morph(
    runs,
    seeds: int = 30,
    seconds: float | None = None,
    genome="best",
    seed: int = 0,
    out=None,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py morph RUN_DIR...`: the robot's morphology variants (AntMutilated none/FR/FL/RL/RR)
    x `seeds` rollouts, mean return with 95 % CI. One run: its rollouts' CI. Several runs or a suite
    (the paper's 15 seeds per condition): each run's mean per variant, then per controller the mean over
    its runs with the 95 % CI over runs."""
    from .table import collect

    if seeds < 1:
        raise AnalysisError("--seeds must be >= 1")
    which = genome_choice(genome)
    inputs = [runs] if isinstance(runs, (str, Path)) or hasattr(runs, "config") else list(runs)
    if len(inputs) == 1 and (hasattr(inputs[0], "config") or (Path(inputs[0]) / "config.json").exists()):
        return _morph_one(load(inputs[0]), seeds, seconds, which, seed, out, threads)
    entries = collect(inputs)
    results = []
    for entry in entries:
        result = _variants(load(entry["path"]), seeds, seconds, which, seed, threads)
        results.append({"run": str(entry["path"]), "controller": entry["controller"], "seed": entry["seed"], **result})
    first = Path(inputs[0])
    folder = (
        Path(out)
        if out is not None
        else (first / "morph" if (first / "suite.json").exists() else first.parent / "morph")
    )
    report = Report(folder)
    aggregate: dict = {}
    for controller in dict.fromkeys(r["controller"] for r in results):
        members = [r for r in results if r["controller"] == controller]
        variants = []
        for k, v in enumerate(members[0]["variants"]):
            means = [m["variants"][k]["mean"] for m in members]
            variants.append({"leg": v["leg"], "seen": v["seen"], **mean_ci(means), "run_means": means})
        aggregate[controller] = {"runs": len(members), "variants": variants, **_seen_unseen(variants)}
        _bars(
            report,
            variants,
            f"morph-{controller.replace(' ', '_')}.png",
            f"{controller}: mean over {len(members)} runs of each run's mean return per variant, 95 % CI over "
            "runs (Student t); blue: seen in training.",
        )
        report.table(
            f"{controller}: return per variant over {len(members)} runs",
            ("leg", "", "mean", "95 % CI low", "95 % CI high", "runs"),
            [
                (v["leg"], "seen" if v["seen"] else "unseen", v["mean"], v["ci_low"], v["ci_high"], v["n"])
                for v in variants
            ],
        )
    summary = {
        "command": "morph",
        "inputs": [str(i) for i in inputs],
        "genome": which,
        "seeds": seeds,
        "first_seed": seed,
        "aggregate": aggregate,
        "runs": results,
    }
    report.write(summary, "morph", "morph.json")
    return summary


def _morph_one(run, seeds, seconds, which, seed, out, threads) -> dict:
    result = _variants(run, seeds, seconds, which, seed, threads)
    variants = result["variants"]
    report = Report(out_dir(out, run, "morph"))
    _bars(
        report,
        variants,
        "morph.png",
        "Mean return per leg variant with 95 % confidence intervals (Student t); blue: seen in training.",
    )
    summary = {
        "command": "morph",
        "run": run_name(run),
        "task": result["task"],
        "task_kwargs": result["task_kwargs"],
        "trained_legs": result["trained_legs"],
        "genome": which,
        "seeds": seeds,
        "first_seed": seed,
        "steps": result["steps"],
        "dt": result["dt"],
        "episode": run.config.task.episode,
        "variants": variants,
        **_seen_unseen(variants),
    }
    rows = [
        (v["leg"], "seen" if v["seen"] else "unseen", v["mean"], v["ci_low"], v["ci_high"], v["n"]) for v in variants
    ]
    report.table("Return per variant", ("leg", "", "mean", "95 % CI low", "95 % CI high", "n"), rows)
    report.write(summary, f"morph: {run_name(run)}", "morph.json")
    return summary
