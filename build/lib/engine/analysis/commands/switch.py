"""`python run.py switch RUN_A RUN_B ...`: swap coefficients mid-deployment, weights kept."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from engine import deploy as dep

from .. import figures as figs
from ..dynamics import (
    distance_to,
    shared_pca,
    total_plasticity,
)
from ..dynamics import pca_layers as weight_columns
from ..experiments import phase_summary
from ..inputs import (
    AnalysisError,
    check_pca_layers,
    load,
    out_dir,
    parse_times,
    require_plastic,
    run_name,
    run_tau,
    task_of,
)
from ..report import Report


def switch(
    runs: Sequence,
    at="16.6s,33.3s",
    seconds: float | None = None,
    seed: int = 0,
    init_range: float | None = None,
    out=None,
    *,
    pca_layers: str = "0",
    threads: int | None = None,
) -> dict:
    """`python run.py switch RUN_A RUN_B RUN_C --at 16.6s,33.3s`: swap coefficients mid-deployment."""
    loaded = [load(r) for r in runs]
    if len(loaded) < 2:
        raise AnalysisError("switch needs at least two runs")
    times = parse_times(at)
    if len(times) != len(loaded) - 1:
        raise AnalysisError(f"--at needs {len(loaded) - 1} switch times for {len(loaded)} runs; got {len(times)}")
    first = loaded[0]
    for r in loaded:
        require_plastic(r, "switch")
    task_id, kwargs = first.config.task.id, dict(first.config.task.kwargs)
    sizes = {np.asarray(r.best_genome).shape for r in loaded}
    if len(sizes) != 1:
        raise AnalysisError(
            f"the runs' genomes differ in size ({sorted(s[0] for s in sizes)}); switching needs one network"
        )
    for r in loaded[1:]:
        p, q = first.config.policy, r.config.policy
        if (p.hidden, p.window, p.normalization, p.rule) != (q.hidden, q.window, q.normalization, q.rule):
            raise AnalysisError(
                f"run {run_name(r)} has another network (hidden, window, normalization or rule) than {run_name(first)}"
            )
    dt = dep.task_dt(task_id, kwargs)
    seconds = (
        float(seconds) if seconds is not None else times[-1] + (times[-1] - (times[-2] if len(times) > 1 else 0.0))
    )
    steps = dep.seconds_to_steps(seconds, dt)
    switch_steps = [int(round(t / dt)) for t in times]
    if switch_steps[-1] >= steps:
        raise AnalysisError(f"the last switch ({times[-1]} s) is not inside the deployment ({steps * dt:g} s)")
    switch_list = [(s, np.asarray(r.best_genome, np.float64)) for s, r in zip(switch_steps, loaded[1:])]
    folder = out_dir(out, first, "switch")
    traj = dep.deploy_run(
        first,
        np.asarray(first.best_genome)[None],
        seeds=[seed],
        steps=steps,
        switch=switch_list,
        initial_weights=init_range,
        threads=threads,
    )
    W = traj.rollout_weights(0)

    check_pca_layers(pca_layers, traj.layer_shapes)

    def pca_layers_of(weights):
        return weight_columns(weights, traj.layer_shapes, pca_layers)

    L = len(W) - 1
    vel = traj.info.get("x_velocity", np.full((1, L), np.nan))[0, :L]
    # each run's target velocity (its task's default where its config leaves it out), if its task has one
    targets = [
        r.config.task.kwargs.get("target_velocity", getattr(task_of(r).default_config(), "target_velocity", None))
        for r in loaded
    ]
    dW = total_plasticity(W, traj.layer_shapes)
    phases = phase_summary(vel, switch_steps, dt)
    plast = phase_summary(dW, switch_steps, dt)
    edges = [0] + switch_steps + [L]
    phase_ends = [W[b] for b in edges[1:]]
    phase_of_snapshot = np.searchsorted(np.asarray(switch_steps), np.arange(L + 1), side="right")
    pca = shared_pca([pca_layers_of(W)])
    labels = [f"{Path(run_name(r)).name}" + (f" ({t:g} m/s)" if t is not None else "") for r, t in zip(loaded, targets)]
    report = Report(folder)
    report.figure(
        figs.switching(traj.step_times[:L], vel, targets, [s * dt for s in switch_steps], dW, every=run_tau(first)),
        "velocity.png",
        "Forward velocity (targets dashed) and total plasticity; coefficients swapped at the red lines.",
    )
    report.figure(
        figs.pca_trajectory(
            pca["embedding"],
            traj.weight_times[: L + 1],
            colors=phase_of_snapshot,
            labels=labels,
            explained=pca["explained_variance_ratio"],
            title="PCA of the weights, by phase",
        ),
        "pca.png",
        "Weight trajectory on its first two principal components, coloured by phase.",
    )
    for k, ph in enumerate(phases):
        ph.update(
            {
                "run": run_name(loaded[k]),
                "target_velocity": targets[k],
                "settled_tracking_error": None if targets[k] is None else abs(ph["settled_mean"] - targets[k]),
                "plasticity_mean": plast[k]["mean"],
                "plasticity_settled": plast[k]["settled_mean"],
            }
        )
    between = [
        float(distance_to(phase_ends[k + 1][None], phase_ends[k], traj.layer_shapes)[0])
        for k in range(len(phase_ends) - 1)
    ]
    summary = {
        "command": "switch",
        "runs": [run_name(r) for r in loaded],
        "task": task_id,
        "task_kwargs": kwargs,
        "switch_times_s": [s * dt for s in switch_steps],
        "switch_steps": switch_steps,
        "seconds": steps * dt,
        "steps": steps,
        "dt": dt,
        "seed": seed,
        "init_range": init_range or loaded[0].config.policy.init_weight_range,
        "return": float(traj.returns()[0]),
        "phases": phases,
        "distance_between_phase_end_weights": between,
        "explained_variance_ratio": pca["explained_variance_ratio"],
    }
    rows = [(p["run"], p["target_velocity"], p["mean"], p["settled_mean"], p["plasticity_settled"]) for p in phases]
    report.table("Phases", ("run", "target (m/s)", "mean v_x", "settled v_x (last half)", "settled dW"), rows)
    report.write(summary, "switch")
    return summary
