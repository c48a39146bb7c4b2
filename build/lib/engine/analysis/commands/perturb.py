"""`python run.py perturb RUN_DIR`: a HalfCheetah genome meets a heavy pendulum or a push."""

from __future__ import annotations

import dataclasses

import numpy as np

from engine import deploy as dep

from .. import figures as figs
from ..dynamics import (
    distance_to,
    self_distance,
    shared_pca,
    total_plasticity,
)
from ..dynamics import pca_layers as weight_columns
from ..experiments import collision_analysis, moving_average
from ..inputs import (
    AnalysisError,
    check_pca_layers,
    genome_choice,
    load,
    out_dir,
    parse_mass,
    require_plastic,
    run_name,
    run_tau,
    select,
    task_of,
    tasks_with,
)
from ..report import Report


def perturb(
    run,
    mass="50kg",
    seconds: float = 50.0,
    force: float | None = None,
    push_at: float | None = None,
    pendulum_x: float | None = None,
    genome="best",
    seed: int = 0,
    out=None,
    *,
    pca_layers: str = "0",
    max_snapshots: int = 250,
    threads: int | None = None,
) -> dict:
    """`python run.py perturb --pendulum 50kg RUN_DIR`: a HalfCheetah genome meets a heavy pendulum
    (PendulumCheetah) and/or a one-step push of `force` N along x on the torso at `push_at` s."""
    run = load(run)
    require_plastic(run, "perturb")
    task = task_of(run)
    if task.pendulum_variant is None:
        raise AnalysisError(
            f"perturb needs a run of a robot with a pendulum variant ({', '.join(tasks_with('pendulum_variant'))}); "
            f"this run's task is {run.config.task.id!r}"
        )
    mass_kg = None if mass is None else parse_mass(mass)
    if mass_kg is None and force is None:
        raise AnalysisError("give a pendulum mass (--pendulum 50kg) or a push (--force N)")
    which = genome_choice(genome)
    genome_vec = select(run, which)
    import envs

    # the pendulums hang in the pendulum variant; a push alone hits the robot's stock task
    task_id = task.pendulum_variant if mass_kg is not None else task.robot_task
    task_class = envs.task_class(task_id)
    fields = {f.name for f in dataclasses.fields(task_class.Config)}
    kwargs = {k: v for k, v in dict(run.config.task.kwargs).items() if k in fields}
    if mass_kg is not None:
        kwargs["pendulum_mass"] = mass_kg
        if pendulum_x is not None:
            kwargs["pendulum_x"] = float(pendulum_x)
    dt = dep.task_dt(task_id, kwargs)
    steps = dep.seconds_to_steps(seconds, dt)
    push = None
    if force is not None:
        at = 0.38 * steps * dt if push_at is None else float(push_at)
        step = int(round(at / dt))
        if not 0 <= step < steps:
            raise AnalysisError(f"--push-at must lie inside the deployment [0, {steps * dt:g}) s; got {at}")
        push = (step, float(force))
    tau = run_tau(run)
    folder = out_dir(out, run, "perturb")
    traj = dep.deploy_run(
        run, genome_vec, seeds=[seed], task_id=task_id, task_kwargs=kwargs, steps=steps, push=push, threads=threads
    )
    W = traj.rollout_weights(0)

    check_pca_layers(pca_layers, traj.layer_shapes)

    def pca_layers_of(weights):
        return weight_columns(weights, traj.layer_shapes, pca_layers)

    L = len(W) - 1
    rewards = traj.rewards[0, :L]
    dW = total_plasticity(W, traj.layer_shapes)
    contact = np.zeros(L, bool)
    if mass_kg is not None:
        contact |= traj.info["pendulum_contact"][0, :L].astype(bool)
    pendulum_hit = bool(contact.any())
    if push is not None and push[0] < L:
        if not pendulum_hit or push[0] < int(np.argmax(contact)):
            contact = np.zeros(L, bool)
            contact[push[0]] = True  # the analysis follows the first perturbation
    result = collision_analysis(contact, rewards, dt, W, traj.layer_shapes, update_every=tau)
    x_final = float(traj.info["x_position"][0, L - 1]) if "x_position" in traj.info else None
    c_time = result.get("collision_time_s")
    contact_times = traj.step_times[:L][contact]
    smooth = moving_average(rewards, max(1, int(round(1.0 / dt))))
    recovery = None if result.get("recovery_time_s") is None else c_time + result["recovery_time_s"]
    d_pre = distance_to(W, W[result["collision_step"]], traj.layer_shapes) if result["hit"] else None
    report = Report(folder)
    report.figure(
        figs.perturbation(
            traj.step_times[:L],
            rewards,
            smooth,
            dW,
            c_time,
            contact_times,
            recovery,
            d_pre,
            traj.weight_times[: L + 1],
            every=tau,
        ),
        "perturbation.png",
        "Step reward (1 s trailing mean in blue), total plasticity and distance to the pre-collision weights.",
    )
    idx, D = self_distance(W, traj.layer_shapes, max_snapshots=max_snapshots)
    report.figure(
        figs.self_distance(traj.weight_times[idx], D, [c_time] if c_time else []),
        "self_distance.png",
        "Self-distance of weight snapshots; the collision in cyan.",
    )
    pca = shared_pca([pca_layers_of(W)])
    report.figure(
        figs.pca_trajectory(
            pca["embedding"],
            traj.weight_times[: L + 1],
            explained=pca["explained_variance_ratio"],
            title="PCA of the weights during the perturbation run",
        ),
        "pca.png",
        "Weight trajectory on its first two principal components.",
    )
    summary = {
        "command": "perturb",
        "run": run_name(run),
        "task": task_id,
        "task_kwargs": kwargs,
        "pendulum_mass_kg": mass_kg,
        "pendulum_x": kwargs.get("pendulum_x", envs.task_class(task_id).default_config().pendulum_x)
        if mass_kg
        else None,
        "push": None if push is None else {"step": push[0], "time_s": push[0] * dt, "force_n": push[1]},
        "genome": which,
        "seed": seed,
        "seconds": steps * dt,
        "steps": steps,
        "dt": dt,
        "update_every": tau,
        "return": float(rewards.sum()),
        "final_x_position": x_final,
        "pendulum_hit": pendulum_hit,
        **result,
    }
    if mass_kg is not None and not pendulum_hit:
        summary["note"] = (
            f"the cheetah never touched the pendulum at x = {summary['pendulum_x']} m "
            f"(final x = {x_final:.1f} m); place it closer with --pendulum-x"
        )
    rows = [
        (k, summary.get(k))
        for k in (
            "collision_time_s",
            "reward_drop",
            "recovery_time_s",
            "typical_step_distance",
            "return_distance",
            "weights_return",
            "distance_before_after",
            "distance_within_before",
        )
    ]
    report.table("Collision", ("quantity", "value"), rows)
    report.write(summary, f"perturb: {run_name(run)}", "perturb.json")
    return summary
