"""The analysis commands as functions: deploy, compute, draw, write summary.json / index.html.

Each takes run folders (or already loaded runs) and options, writes its output folder and returns
its summary dict. Bad input raises `AnalysisError` with a one-line message (the command line turns
it into exit code 2).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from engine import deploy as dep

from . import figures as figs
from .dynamics import (
    DEFAULT_RHO,
    GO1_RHO,
    convergence_ratio,
    convergence_verdict,
    distance_to,
    pick_weights,
    self_distance,
    shared_pca,
    total_plasticity,
)
from .experiments import collision_analysis, freeze_effect, mean_ci, moving_average, phase_summary
from .report import write_index, write_json
from .spectra import dominant_frequencies, dominant_frequency, spectrum

__all__ = [
    "AnalysisError",
    "load",
    "parse_mass",
    "parse_times",
    "analyze",
    "perturb",
    "switch",
    "grid_report",
    "morph",
    "gait",
    "render",
]

HALFCHEETAH_TASKS = ("HalfCheetah-v5", "han/PendulumCheetah-v0", "han/VelocityCheetah-v0")
ANT_TASKS = ("Ant-v5", "han/AntMutilated-v0")
GO1_TASK = "han/Go1Walk-v0"
ANT_LEGS = ("none", "FR", "FL", "RL", "RR")


class AnalysisError(ValueError):
    """Bad input to an analysis: a one-line message for the user."""


# --------------------------------------------------------------------------------------------------
# inputs


def load(run):
    """A loaded run (`engine.runs.load_run`) from a run folder; objects with .config pass through."""
    if hasattr(run, "config"):
        return run
    path = Path(run)
    if not path.is_dir():
        raise AnalysisError(f"{str(path)!r} is not a folder")
    if not (path / "config.json").exists():
        raise AnalysisError(f"{str(path)!r} is not a run folder (no config.json)")
    try:
        from engine.runs import load_run
    except ImportError as error:  # the engine's run loader is not there
        raise AnalysisError(f"cannot load runs: {error}") from None
    try:
        loaded = load_run(path)
    except (OSError, ValueError, KeyError) as error:
        raise AnalysisError(f"cannot load run {str(path)!r}: {error}") from None
    if not hasattr(loaded, "path"):
        try:
            loaded.path = path
        except AttributeError:
            pass
    return loaded


def _run_path(run) -> Path | None:
    path = getattr(run, "path", None) or getattr(run, "run_dir", None) or getattr(run, "directory", None)
    return Path(path) if path is not None else None


def _run_name(run) -> str:
    path = _run_path(run)
    return str(path) if path is not None else "run"


def _out_dir(out, run, default: str) -> Path:
    if out is not None:
        folder = Path(out)
    else:
        base = _run_path(run)
        if base is None:
            raise AnalysisError("no output folder: give out=... for a run that was not loaded from a folder")
        folder = base / default
    folder.mkdir(parents=True, exist_ok=True)
    return folder


_MASS = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\s*(kg)?\s*$", re.IGNORECASE)


def parse_mass(text) -> float:
    """'50kg', '50 kg', '50' (or a number) -> 50.0; anything else, or a mass <= 0, raises AnalysisError."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
    else:
        match = _MASS.match(str(text))
        if not match:
            raise AnalysisError(f"pendulum mass must look like 50kg, '50 kg' or 50; got {text!r}")
        value = float(str(text).strip().lower().removesuffix("kg").strip())
    if not (math.isfinite(value) and value > 0):
        raise AnalysisError(f"pendulum mass must be a positive number of kg; got {text!r}")
    return value


def parse_times(text) -> list[float]:
    """'16.6s,33.3s' (or '16.6,33.3') -> [16.6, 33.3] seconds, strictly increasing and > 0."""
    if isinstance(text, (list, tuple)):
        parts = [str(p) for p in text]
    else:
        parts = [p for p in str(text).split(",")]
    out = []
    for part in parts:
        p = part.strip().lower().removesuffix("s").strip()
        try:
            value = float(p)
        except ValueError:
            raise AnalysisError(f"times must look like 16.6s,33.3s; got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise AnalysisError(f"times must be positive seconds; got {text!r}")
        out.append(value)
    if not out or any(b <= a for a, b in zip(out[:-1], out[1:])):
        raise AnalysisError(f"times must be increasing, e.g. 16.6s,33.3s; got {text!r}")
    return out


def parse_seconds(text) -> float:
    """'20', '20s' -> 20.0."""
    return parse_times(text if not isinstance(text, (int, float)) else str(text))[0]


def _require_plastic(run, command: str) -> None:
    kind = run.config.policy.kind
    if kind != "hebbian":
        raise AnalysisError(f"{command} analyses plastic weights; this run's policy is {kind!r}, not 'hebbian'")


def _genome_choice(genome) -> Any:
    if genome is None or genome == "best":
        return "best"
    try:
        return int(genome)
    except (TypeError, ValueError):
        raise AnalysisError(f"--genome must be an index into the last population or 'best'; got {genome!r}") from None


def _select(run, which):
    try:
        return dep.select_genomes(run, which)
    except ValueError as error:
        raise AnalysisError(str(error)) from None


def _policy_summary(run) -> dict:
    p = run.config.policy
    return dataclasses.asdict(p) if dataclasses.is_dataclass(p) else dict(vars(p))


def _tau(run) -> int:
    from engine.config import update_every

    return update_every(run.config.policy, dep.task_dt(run.config.task.id, dict(run.config.task.kwargs)))


def _default_rho(task_id: str) -> float:
    return GO1_RHO if task_id == GO1_TASK else DEFAULT_RHO


def _verdicts(traj, rho: float, tau: int, rows=None) -> list[dict]:
    out = []
    for i in range(traj.num_rollouts) if rows is None else rows:
        dW = total_plasticity(traj.rollout_weights(i), traj.layer_shapes)
        try:
            out.append(convergence_verdict(dW, rho, update_every=tau))
        except ValueError:  # a rollout that stopped before two updates
            out.append(
                {
                    "fixed_point": False,
                    "ratio": float("nan"),
                    "early_mean": float("nan"),
                    "late_mean": float("nan"),
                    "rho": rho,
                    "too_short": True,
                }
            )
    return out


# --------------------------------------------------------------------------------------------------
# analyze


def analyze(
    run,
    genome="best",
    seconds: float = 10.0,
    rho: float | None = None,
    rollouts: int = 30,
    members: int = 3,
    freeze_at: float | None = None,
    seed: int = 0,
    out=None,
    *,
    shown_weights: int = 10,
    spectral_weights: int = 30,
    init_seeds: int = 5,
    max_snapshots: int = 250,
    threads: int | None = None,
) -> dict:
    """`python run.py analyze RUN_DIR`: weight dynamics of one genome; see the issue's list."""
    run = load(run)
    _require_plastic(run, "analyze")
    which = _genome_choice(genome)
    genome_vec = _select(run, which)
    task_id, task_kwargs = run.config.task.id, dict(run.config.task.kwargs)
    dt = dep.task_dt(task_id, task_kwargs)
    steps = dep.seconds_to_steps(seconds, dt)
    if steps < 4:
        raise AnalysisError(f"--seconds {seconds} is only {steps} steps at dt {dt:g} s; need at least 4")
    rho = _default_rho(task_id) if rho is None else float(rho)
    if not rho > 0:
        raise AnalysisError(f"--rho must be > 0; got {rho}")
    if rollouts < 1 or members < 1:
        raise AnalysisError("--rollouts and --members must be >= 1")
    freeze_step = steps // 2 if freeze_at is None else int(round(float(freeze_at) / dt))
    if not 0 < freeze_step < steps:
        raise AnalysisError(f"--freeze-at must lie inside the deployment (0, {steps * dt:g}) s; got {freeze_at}")
    tau = _tau(run)
    folder = _out_dir(out, run, "analysis")
    common = dict(steps=steps, threads=threads)

    # One batched deployment (one pool, one network build) holds every rollout of the analysis:
    # row 0 the genome (the main trajectory), row 1 the same rollout frozen at freeze_step, then
    # init_seeds rows with one environment seed and different initial weights, then the top
    # members x rollouts for the convergence fraction (member-major).
    top = _select(run, f"top:{members}")
    k = len(top)
    wseeds = [seed + 1000 + j for j in range(init_seeds)]
    conv_seeds = np.tile(np.arange(rollouts) + seed + 1, k)
    genomes = np.concatenate([np.repeat(genome_vec, 2 + init_seeds, axis=0), np.repeat(top, rollouts, axis=0)])
    env_seeds = np.concatenate([[seed, seed], [seed] * init_seeds, conv_seeds])
    weight_seeds = np.concatenate([[seed, seed], wseeds, conv_seeds])
    mask = np.zeros(len(genomes), bool)
    mask[1] = True
    traj = dep.deploy_run(
        run, genomes, seeds=env_seeds, weight_seeds=weight_seeds, freeze_at=freeze_step, freeze_mask=mask, **common
    )
    sens_rows = np.arange(2, 2 + init_seeds)
    conv_rows = np.arange(2 + init_seeds, len(genomes))
    W = traj.rollout_weights(0)
    L = len(W) - 1
    wt = traj.weight_times[: L + 1]
    st = traj.step_times[:L]
    dW = total_plasticity(W, traj.layer_shapes)
    verdict = convergence_verdict(dW, rho, update_every=tau)
    figures: list[tuple[str, str]] = []

    shown = pick_weights(W.shape[1], shown_weights, seed, W)
    figures.append(
        (
            figs.save(
                figs.weights_over_time(wt, W, shown, title=f"{len(shown)} random plastic weights"),
                folder,
                "weights.png",
            ),
            "Trajectories of randomly chosen plastic weights.",
        )
    )
    figures.append(
        (
            figs.save(
                figs.plasticity(
                    st,
                    dW,
                    title=f"Total plasticity; verdict: "
                    f"{'fixed point' if verdict['fixed_point'] else 'limit cycle / no convergence'}"
                    f" (late/early = {verdict['ratio']:.3g}, rho = {rho:g})",
                    every=tau,
                ),
                folder,
                "plasticity.png",
            ),
            "Total plasticity dW_t, summed over layers.",
        )
    )
    pca = shared_pca([W])
    figures.append(
        (
            figs.save(
                figs.pca_trajectory(
                    pca["embedding"],
                    wt,
                    explained=pca["explained_variance_ratio"],
                    title="PCA of the weights (StandardScaler, 2 components)",
                ),
                folder,
                "pca.png",
            ),
            "Weights over time projected on their first two principal components.",
        )
    )

    # Fourier: actions and 30 random weights, after the first 10 % (the initial transient), each
    # signal's least-squares line removed (a converging weight's drift would fill the lowest bins)
    f0 = max(1, L // 10)
    actions = traj.actions[0, f0:L].astype(np.float64)
    spec_idx = pick_weights(W.shape[1], spectral_weights, seed + 1, W)
    wsig = W[f0 + 1 : L + 1, spec_idx]
    fa, amp_a = spectrum(actions, dt, "linear")
    fw, amp_w = spectrum(wsig, dt, "linear")
    dom_a_each = dominant_frequencies(actions, dt, detrend="linear")
    dom_w_each = dominant_frequencies(wsig, dt, detrend="linear")
    dom_a, dom_w = dominant_frequency(actions, dt, "linear"), dominant_frequency(wsig, dt, "linear")
    bin_hz = 1.0 / (len(actions) * dt)
    figures.append(
        (
            figs.save(figs.spectra(fa, amp_a, dom_a, fw, amp_w, dom_w), folder, "spectra.png"),
            "Amplitude spectra of the actions and of random weights, dominant non-zero frequency in red.",
        )
    )
    with np.errstate(invalid="ignore"):
        match = np.abs(dom_w_each - dom_a) <= bin_hz + 1e-12
    fourier = {
        "window_s": [f0 * dt, L * dt],
        "detrend": "linear",
        "frequency_resolution_hz": bin_hz,
        "nyquist_hz": 0.5 / dt,
        "action_dominant_hz": dom_a,
        "action_dominant_hz_per_dim": dom_a_each,
        "weights_dominant_hz": dom_w,
        "weights_dominant_hz_each": dom_w_each,
        "weight_indices": spec_idx,
        "weights_matching_action_frequency": float(np.mean(match[np.isfinite(dom_w_each)]))
        if np.isfinite(dom_w_each).any()
        else None,
    }

    # freeze
    frozen_rewards, control_rewards = traj.rewards[1, :L], traj.rewards[0, :L]
    dW_frozen = total_plasticity(traj.rollout_weights(1), traj.layer_shapes)
    freeze = freeze_effect(frozen_rewards, freeze_step, control_rewards)
    freeze.update({"freeze_time_s": freeze_step * dt, "max_dW_after_freeze": float(dW_frozen[freeze_step:].max())})
    figures.append(
        (
            figs.save(
                figs.freeze(st, frozen_rewards, control_rewards, freeze_step * dt, dW_frozen, dW, every=tau),
                folder,
                "freeze.png",
            ),
            "Step reward with Hebbian updates frozen at the red line, against the plastic rollout.",
        )
    )

    # self-distance
    idx, D = self_distance(W, traj.layer_shapes, max_snapshots=max_snapshots)
    figures.append(
        (
            figs.save(figs.self_distance(wt[idx], D), folder, "self_distance.png"),
            "Summed layer distances between all pairs of weight snapshots.",
        )
    )
    n_early = max(1, len(idx) // 20)
    self_dist = {
        "snapshots": len(idx),
        "snapshot_every_s": float(np.median(np.diff(wt[idx]))) if len(idx) > 1 else dt,
        "max": float(D.max()),
        "mean": float(D[np.triu_indices(len(idx), 1)].mean()) if len(idx) > 1 else 0.0,
        "first_to_last": float(D[0, -1]),
        "late_half_mean": float(D[len(idx) // 2 :, len(idx) // 2 :].mean()),
        "early_to_late_mean": float(D[:n_early, len(idx) // 2 :].mean()),
    }

    # sensitivity to W0: one env seed, init_seeds weight seeds, one PCA basis
    sens_w = [traj.rollout_weights(i) for i in sens_rows]
    spca = shared_pca(sens_w)
    three = pick_weights(W.shape[1], 3, seed + 2, W)
    figures.append(
        (
            figs.save(
                figs.sensitivity(
                    traj.weight_times, sens_w, three, spca["embeddings"], wseeds, spca["explained_variance_ratio"]
                ),
                folder,
                "sensitivity.png",
            ),
            "Different random initial weights, same environment seed: three weights and a shared PCA basis.",
        )
    )
    finals = np.stack([w[-1] for w in sens_w])
    pair = [
        float(distance_to(finals[j : j + 1], finals[i], traj.layer_shapes)[0])
        for i in range(init_seeds)
        for j in range(i + 1, init_seeds)
    ]
    sens_verdicts = _verdicts(traj, rho, tau, sens_rows)
    sensitivity = {
        "weight_seeds": wseeds,
        "env_seed": seed,
        "returns": traj.returns()[sens_rows],
        "explained_variance_ratio": spca["explained_variance_ratio"],
        "final_pairwise_distance_mean": float(np.mean(pair)) if pair else 0.0,
        "initial_pairwise_distance_mean": float(
            np.mean(
                [
                    float(distance_to(np.stack([w[0] for w in sens_w])[j : j + 1], sens_w[i][0], traj.layer_shapes)[0])
                    for i in range(init_seeds)
                    for j in range(i + 1, init_seeds)
                ]
            )
        )
        if init_seeds > 1
        else 0.0,
        "fixed_point": [v["fixed_point"] for v in sens_verdicts],
    }

    # convergence over rollouts x top members
    conv_verdicts = _verdicts(traj, rho, tau, conv_rows)
    flags = np.array([v["fixed_point"] for v in conv_verdicts]).reshape(k, rollouts)
    ratios = np.array([v["ratio"] for v in conv_verdicts], float)
    fitness = np.asarray(run.fitness, float)
    order = np.argsort(-np.where(np.isfinite(fitness), fitness, -np.inf), kind="stable")[:k]
    member_fr = flags.mean(axis=1)
    figures.append(
        (
            figs.save(
                figs.convergence(ratios, rho, member_fr, [f"#{int(i)}" for i in order]), folder, "convergence.png"
            ),
            "Late/early plasticity ratio over rollouts x top members; below rho counts as a fixed point.",
        )
    )
    convergence = {
        "rho": rho,
        "rollouts": rollouts,
        "members": k,
        "member_indices": order,
        "member_fitness": fitness[order],
        "fraction_fixed_point": convergence_ratio(flags),
        "per_member_fraction": member_fr,
        "ratio_median": float(np.nanmedian(ratios)) if np.isfinite(ratios).any() else None,
        "returns_mean": float(traj.returns()[conv_rows].mean()),
    }

    xv = traj.info.get("x_velocity")
    summary = {
        "command": "analyze",
        "run": _run_name(run),
        "task": task_id,
        "task_kwargs": task_kwargs,
        "policy": _policy_summary(run),
        "genome": which,
        "seed": seed,
        "seconds": steps * dt,
        "steps": steps,
        "dt": dt,
        "update_every": tau,
        "num_weights": int(W.shape[1]),
        "layer_shapes": traj.layer_shapes,
        "return": float(traj.returns()[0]),
        "mean_forward_velocity": float(np.nanmean(xv[0, :L])) if xv is not None else None,
        "nonfinite": bool(traj.nonfinite[0]),
        "plotted_weights": shown,
        "plasticity": {
            "mean": float(dW.mean()),
            "max": float(dW.max()),
            "first_5pct_mean": verdict["early_mean"],
            "late_95pct_mean": verdict["late_mean"],
            "final_second_mean": float(dW[-max(1, int(round(1 / dt))) :].mean()),
        },
        "verdict": verdict,
        "pca": {"explained_variance_ratio": pca["explained_variance_ratio"], "weights": "all layers, flattened"},
        "fourier": fourier,
        "freeze": freeze,
        "self_distance": self_dist,
        "sensitivity": sensitivity,
        "convergence": convergence,
        "figures": [name for name, _ in figures],
    }
    write_json(folder / "summary.json", summary)
    tables = [
        (
            "Convergence per member",
            ("member", "fitness", "fraction fixed point"),
            [(int(i), float(f), float(m)) for i, f, m in zip(order, fitness[order], member_fr)],
        ),
        (
            "Freeze",
            ("", "before", "after"),
            [
                ("frozen rollout", freeze["reward_before"], freeze["reward_after"]),
                ("plastic control", freeze.get("control_before"), freeze.get("control_after")),
            ],
        ),
    ]
    write_index(
        folder,
        f"analyze: {_run_name(run)}",
        figures,
        summary,
        tables,
        notes=[f"Genome {which} of {task_id}, {steps} steps ({steps * dt:g} s at dt {dt:g} s), tau = {tau}."],
    )
    return summary


# --------------------------------------------------------------------------------------------------
# perturb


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
    max_snapshots: int = 250,
    threads: int | None = None,
) -> dict:
    """`python run.py perturb --pendulum 50kg RUN_DIR`: a HalfCheetah genome meets a heavy pendulum
    (PendulumCheetah) and/or a one-step push of `force` N along x on the torso at `push_at` s."""
    run = load(run)
    _require_plastic(run, "perturb")
    if run.config.task.id not in HALFCHEETAH_TASKS:
        raise AnalysisError(
            f"perturb needs a HalfCheetah run (HalfCheetah-v5); this run's task is {run.config.task.id!r}"
        )
    mass_kg = None if mass is None else parse_mass(mass)
    if mass_kg is None and force is None:
        raise AnalysisError("give a pendulum mass (--pendulum 50kg) or a push (--force N)")
    which = _genome_choice(genome)
    genome_vec = _select(run, which)
    import envs

    cheetah_fields = {f.name for f in dataclasses.fields(envs.TASKS["han/PendulumCheetah-v0"].Config)}
    base_kwargs = {k: v for k, v in dict(run.config.task.kwargs).items() if k in cheetah_fields}
    if mass_kg is not None:
        task_id = "han/PendulumCheetah-v0"
        kwargs = {**base_kwargs, "pendulum_mass": mass_kg}
        if pendulum_x is not None:
            kwargs["pendulum_x"] = float(pendulum_x)
    else:
        task_id, kwargs = (
            "HalfCheetah-v5",
            {
                k: v
                for k, v in base_kwargs.items()
                if k in {f.name for f in dataclasses.fields(envs.TASKS["HalfCheetah-v5"].Config)}
            },
        )
    dt = dep.task_dt(task_id, kwargs)
    steps = dep.seconds_to_steps(seconds, dt)
    push = None
    if force is not None:
        at = 0.38 * steps * dt if push_at is None else float(push_at)
        step = int(round(at / dt))
        if not 0 <= step < steps:
            raise AnalysisError(f"--push-at must lie inside the deployment [0, {steps * dt:g}) s; got {at}")
        push = (step, float(force))
    tau = _tau(run)
    folder = _out_dir(out, run, "perturb")
    traj = dep.deploy_run(
        run, genome_vec, seeds=[seed], task_id=task_id, task_kwargs=kwargs, steps=steps, push=push, threads=threads
    )
    W = traj.rollout_weights(0)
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
    figures: list[tuple[str, str]] = []
    c_time = result.get("collision_time_s")
    contact_times = traj.step_times[:L][contact]
    smooth = moving_average(rewards, max(1, int(round(1.0 / dt))))
    recovery = None if result.get("recovery_time_s") is None else c_time + result["recovery_time_s"]
    d_pre = distance_to(W, W[result["collision_step"]], traj.layer_shapes) if result["hit"] else None
    figures.append(
        (
            figs.save(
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
                folder,
                "perturbation.png",
            ),
            "Step reward (1 s trailing mean in blue), total plasticity and distance to the pre-collision weights.",
        )
    )
    idx, D = self_distance(W, traj.layer_shapes, max_snapshots=max_snapshots)
    figures.append(
        (
            figs.save(
                figs.self_distance(traj.weight_times[idx], D, [c_time] if c_time else []), folder, "self_distance.png"
            ),
            "Self-distance of weight snapshots; the collision in cyan.",
        )
    )
    pca = shared_pca([W])
    figures.append(
        (
            figs.save(
                figs.pca_trajectory(
                    pca["embedding"],
                    traj.weight_times[: L + 1],
                    explained=pca["explained_variance_ratio"],
                    title="PCA of the weights during the perturbation run",
                ),
                folder,
                "pca.png",
            ),
            "Weight trajectory on its first two principal components.",
        )
    )
    summary = {
        "command": "perturb",
        "run": _run_name(run),
        "task": task_id,
        "task_kwargs": kwargs,
        "pendulum_mass_kg": mass_kg,
        "pendulum_x": kwargs.get("pendulum_x", _default_pendulum_x()) if mass_kg else None,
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
        "figures": [name for name, _ in figures],
    }
    if mass_kg is not None and not pendulum_hit:
        summary["note"] = (
            f"the cheetah never touched the pendulum at x = {summary['pendulum_x']} m "
            f"(final x = {x_final:.1f} m); place it closer with --pendulum-x"
        )
    write_json(folder / "perturb.json", summary)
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
    write_index(folder, f"perturb: {_run_name(run)}", figures, summary, [("Collision", ("quantity", "value"), rows)])
    return summary


def _default_pendulum_x() -> float:
    from envs.pendulum_cheetah import DEFAULT_PENDULUM_X

    return DEFAULT_PENDULUM_X


# --------------------------------------------------------------------------------------------------
# switch


def switch(
    runs: Sequence,
    at="16.6s,33.3s",
    seconds: float | None = None,
    seed: int = 0,
    init_range: float | None = None,
    out=None,
    *,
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
        _require_plastic(r, "switch")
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
                f"run {_run_name(r)} has another network (hidden, window, normalization or rule) "
                f"than {_run_name(first)}"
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
    folder = _out_dir(out, first, "switch")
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
    L = len(W) - 1
    vel = traj.info.get("x_velocity", np.full((1, L), np.nan))[0, :L]
    targets = [r.config.task.kwargs.get("target_velocity") for r in loaded]
    if task_id == "han/VelocityCheetah-v0" and targets[0] is None:
        from envs.velocity_cheetah import VelocityCheetahConfig

        targets = [t if t is not None else VelocityCheetahConfig().target_velocity for t in targets]
    dW = total_plasticity(W, traj.layer_shapes)
    phases = phase_summary(vel, switch_steps, dt)
    plast = phase_summary(dW, switch_steps, dt)
    edges = [0] + switch_steps + [L]
    phase_ends = [W[b] for b in edges[1:]]
    phase_of_snapshot = np.searchsorted(np.asarray(switch_steps), np.arange(L + 1), side="right")
    pca = shared_pca([W])
    labels = [
        f"{Path(_run_name(r)).name}" + (f" ({t:g} m/s)" if t is not None else "") for r, t in zip(loaded, targets)
    ]
    figures = [
        (
            figs.save(
                figs.switching(
                    traj.step_times[:L], vel, targets, [s * dt for s in switch_steps], dW, every=_tau(first)
                ),
                folder,
                "velocity.png",
            ),
            "Forward velocity (targets dashed) and total plasticity; coefficients swapped at the red lines.",
        ),
        (
            figs.save(
                figs.pca_trajectory(
                    pca["embedding"],
                    traj.weight_times[: L + 1],
                    colors=phase_of_snapshot,
                    labels=labels,
                    explained=pca["explained_variance_ratio"],
                    title="PCA of the weights, by phase",
                ),
                folder,
                "pca.png",
            ),
            "Weight trajectory on its first two principal components, coloured by phase.",
        ),
    ]
    for k, ph in enumerate(phases):
        ph.update(
            {
                "run": _run_name(loaded[k]),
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
        "runs": [_run_name(r) for r in loaded],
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
        "figures": [n for n, _ in figures],
    }
    write_json(folder / "summary.json", summary)
    rows = [(p["run"], p["target_velocity"], p["mean"], p["settled_mean"], p["plasticity_settled"]) for p in phases]
    write_index(
        folder,
        "switch",
        figures,
        summary,
        [("Phases", ("run", "target (m/s)", "mean v_x", "settled v_x (last half)", "settled dW"), rows)],
    )
    return summary


# --------------------------------------------------------------------------------------------------
# grid-report


def _grid_cells(grid_dir: Path) -> list[dict]:
    path = grid_dir / "grid.json"
    if not path.exists():
        raise AnalysisError(f"{str(grid_dir)!r} is not a grid folder (no grid.json)")
    try:
        data = json.loads(path.read_text())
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


def grid_report(
    grid_dir,
    members: int = 3,
    rollouts: int = 30,
    seconds: float | None = None,
    rho: float | None = None,
    seed: int = 0,
    out=None,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py grid-report GRID_DIR`: convergence ratio over the M x f_hebb grid beside the fitness."""
    grid_dir = Path(grid_dir)
    cells = _grid_cells(grid_dir)
    folder = Path(out) if out is not None else grid_dir / "report"
    folder.mkdir(parents=True, exist_ok=True)
    results = []
    for cell in cells:
        entry = {k: (str(v) if isinstance(v, Path) else v) for k, v in cell.items()}
        try:
            run = load(cell["run_dir"])
        except AnalysisError as error:
            entry["error"] = str(error)
            results.append(entry)
            continue
        _require_plastic(run, "grid-report")
        cell_rho = _default_rho(run.config.task.id) if rho is None else float(rho)
        top = _select(run, f"top:{members}")
        kw = {"steps": None} if seconds is None else {"seconds": seconds}
        traj = dep.deploy_run(
            run,
            np.repeat(top, rollouts, axis=0),
            seeds=np.tile(np.arange(rollouts) + seed, len(top)),
            record=("weights", "rewards"),
            threads=threads,
            **kw,
        )
        verdicts = _verdicts(traj, cell_rho, _tau(run))
        fitness = np.asarray(run.fitness, float)
        finite = fitness[np.isfinite(fitness)]
        best = getattr(run, "best_fitness", None)
        entry.update(
            {
                "evaluations": len(verdicts),
                "fixed_points": int(sum(v["fixed_point"] for v in verdicts)),
                "fraction_fixed_point": convergence_ratio(verdicts),
                "rho": cell_rho,
                "best_fitness": float(best) if best is not None and np.isfinite(best) else None,
                "last_generation_best": float(finite.max()) if len(finite) else None,
                "deployment_return_mean": float(traj.returns().mean()),
                "steps": traj.steps,
            }
        )
        results.append(entry)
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
            fits = [r["best_fitness"] for r in sel if r["best_fitness"] is not None]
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
                }
            )
    figures = [
        (
            figs.save(figs.grid_heatmaps(windows, hzs, ratio, fit), folder, "grid.png"),
            "Left: fraction of rollouts meeting the fixed-point criterion. "
            "Right: the runs' best fitness, mean over seeds.",
        )
    ]
    summary = {
        "command": "grid-report",
        "grid": str(grid_dir),
        "members": members,
        "rollouts": rollouts,
        "seconds": seconds,
        "windows": windows,
        "hebb_hz": hzs,
        "fraction_fixed_point": ratio,
        "fitness": fit,
        "table": table,
        "cells": results,
        "figures": [n for n, _ in figures],
    }
    write_json(folder / "summary.json", summary)
    rows = [
        (t["window"], t["hebb_hz"], t["seeds"], t["evaluations"], t["fraction_fixed_point"], t["fitness_mean"])
        for t in table
    ]
    write_index(
        folder,
        f"grid-report: {grid_dir}",
        figures,
        summary,
        [
            (
                "Convergence ratio and fitness",
                ("M", "f_hebb (Hz)", "seeds", "evaluations", "fraction fixed point", "fitness (mean of seeds)"),
                rows,
            )
        ],
    )
    return summary


# --------------------------------------------------------------------------------------------------
# morph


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
    which = _genome_choice(genome)
    genome_vec = _select(run, which)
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
    folder = _out_dir(out, run, "morph")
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
    figures = [
        (
            figs.save(
                figs.morph_bars(
                    [v["leg"] for v in variants],
                    [v["mean"] for v in variants],
                    [v["ci_low"] for v in variants],
                    [v["ci_high"] for v in variants],
                    [v["seen"] for v in variants],
                ),
                folder,
                "morph.png",
            ),
            "Mean return per leg variant with 95 % confidence intervals (Student t); blue: seen in training.",
        )
    ]
    summary = {
        "command": "morph",
        "run": _run_name(run),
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
        "figures": [n_ for n_, _ in figures],
    }
    write_json(folder / "morph.json", summary)
    rows = [
        (v["leg"], "seen" if v["seen"] else "unseen", v["mean"], v["ci_low"], v["ci_high"], v["n"]) for v in variants
    ]
    write_index(
        folder,
        f"morph: {_run_name(run)}",
        figures,
        summary,
        [("Return per variant", ("leg", "", "mean", "95 % CI low", "95 % CI high", "n"), rows)],
    )
    return summary


# --------------------------------------------------------------------------------------------------
# gait


def gait(
    runs: Sequence,
    rollouts: int = 5,
    seconds: float | None = None,
    rho: float = GO1_RHO,
    seed: int = 0,
    out=None,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py gait RUN_DIR...`: Go1 runs, mean foot air time vs forward velocity, attractor kind."""
    loaded = [load(r) for r in runs]
    if not loaded:
        raise AnalysisError("gait needs at least one run")
    for r in loaded:
        if r.config.task.id != GO1_TASK:
            raise AnalysisError(f"gait needs Go1 runs ({GO1_TASK}); {_run_name(r)} is {r.config.task.id!r}")
    if out is None:
        base = _run_path(loaded[0])
        if base is None:
            raise AnalysisError("no output folder: give out=...")
        out = base.parent / "gait"
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for r in loaded:
        kw = {"steps": None} if seconds is None else {"seconds": seconds}
        plastic = r.config.policy.kind == "hebbian"
        record = ("weights", "rewards", "velocity") if plastic else ("rewards", "velocity")
        traj = dep.deploy_run(
            r, _select(r, "best"), seeds=np.arange(rollouts) + seed, record=record, threads=threads, **kw
        )
        vel = traj.final_info.get("episode_mean_velocity")
        air = traj.final_info.get("episode_mean_air_time")
        entry = {
            "run": _run_name(r),
            "rollouts": rollouts,
            "steps": traj.steps,
            "mean_velocity": float(np.mean(vel)) if vel is not None else float(np.nanmean(traj.info["x_velocity"])),
            "mean_air_time": float(np.mean(air)) if air is not None else None,
            "return_mean": float(traj.returns().mean()),
            "target_velocity": r.config.task.kwargs.get("target_velocity"),
        }
        if plastic:
            verdicts = _verdicts(traj, rho, _tau(r))
            entry["fraction_fixed_point"] = convergence_ratio(verdicts)
            entry["attractor"] = "fixed point" if entry["fraction_fixed_point"] >= 0.5 else "limit cycle"
            entry["ratios"] = [v["ratio"] for v in verdicts]
        else:
            entry["attractor"] = f"not plastic ({r.config.policy.kind})"
        entries.append(entry)
    fixed = [e["attractor"] == "fixed point" for e in entries]
    figures = [
        (
            figs.save(
                figs.gait_scatter(
                    [e["mean_velocity"] for e in entries],
                    [e["mean_air_time"] if e["mean_air_time"] is not None else np.nan for e in entries],
                    fixed,
                    [Path(e["run"]).name for e in entries],
                ),
                folder,
                "gait.png",
            ),
            "Mean foot air time against mean forward velocity; o fixed point, x limit cycle "
            f"(criterion with rho = {rho:g}, majority of rollouts).",
        )
    ]
    summary = {
        "command": "gait",
        "rho": rho,
        "rollouts": rollouts,
        "seed": seed,
        "runs": entries,
        "figures": [n for n, _ in figures],
    }
    write_json(folder / "summary.json", summary)
    rows = [
        (Path(e["run"]).name, e["mean_velocity"], e["mean_air_time"], e["attractor"], e.get("fraction_fixed_point"))
        for e in entries
    ]
    write_index(
        folder,
        "gait",
        figures,
        summary,
        [("Runs", ("run", "v_x (m/s)", "air time (s)", "attractor", "fraction fixed point"), rows)],
    )
    return summary


# --------------------------------------------------------------------------------------------------
# render

RENDER_BACKENDS = ("egl", "osmesa")


class NoGLBackend(AnalysisError):
    pass


def render(
    run,
    out="gait.gif",
    seconds: float = 10.0,
    genome="best",
    seed: int = 0,
    fps: float | None = None,
    width: int = 480,
    height: int = 320,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py render RUN_DIR --out gait.gif`: frames from MuJoCo's offscreen renderer.

    The frames are drawn in a child process with MUJOCO_GL set to the first backend that works
    (MUJOCO_GL if the user set it, else egl, then osmesa), because MuJoCo and PyOpenGL pick their
    GL platform once per process, at import. The child opens its GL context first; the deployment
    runs here only once one did, and its joint positions go to the child through a temporary file.
    """
    run = load(run)
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise AnalysisError(f"--out must end in .gif or .mp4; got {str(out)!r}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise AnalysisError("writing .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); use a .gif") from None
    which = _genome_choice(genome)
    genome_vec = _select(run, which)
    if fps is not None and not float(fps) > 0:
        raise AnalysisError(f"--fps must be > 0; got {fps}")
    spec = {
        "task_id": run.config.task.id,
        "task_kwargs": dict(run.config.task.kwargs),
        "width": int(width),
        "height": int(height),
    }
    backends = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else list(RENDER_BACKENDS)
    errors = []
    for backend in backends:
        env = dict(os.environ, MUJOCO_GL=backend)
        if backend in ("egl", "osmesa"):
            env["PYOPENGL_PLATFORM"] = backend
        else:
            env.pop("PYOPENGL_PLATFORM", None)
        child = subprocess.Popen(
            [sys.executable, "-m", "engine.analysis.render", json.dumps(spec)],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ready = False
        for line in child.stdout:  # MuJoCo may print warnings before the context is up
            if line.strip() == "ready":
                ready = True
                break
        if not ready:
            _, err = child.communicate()
            last = (err.strip().splitlines() or ["failed"])[-1]
            if child.returncode != 3:  # not a GL problem
                raise AnalysisError(f"rendering failed: {last}")
            errors.append(f"{backend}: {last}")
            continue
        try:
            traj = dep.deploy_run(
                run, genome_vec, seeds=[seed], seconds=seconds, record=("qpos", "rewards"), threads=threads
            )
        except BaseException:
            child.kill()
            child.wait()
            raise
        dt = traj.dt
        rate = min(30.0, 1.0 / dt) if fps is None else float(fps)
        stride = max(1, int(round((1.0 / dt) / rate)))
        L = int(traj.lengths[0])
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            job = Path(tmp) / "job.npz"
            np.savez(job, qpos=traj.qpos[0, : L + 1 : stride])
            stdout, err = child.communicate(
                json.dumps({"job": str(job), "out": str(out), "fps": 1.0 / (dt * stride)}) + "\n"
            )
        if child.returncode != 0:
            raise AnalysisError(f"rendering failed: {(err.strip().splitlines() or ['failed'])[-1]}")
        info = json.loads(stdout.strip().splitlines()[-1])
        return {
            "command": "render",
            "run": _run_name(run),
            "out": str(out),
            "backend": backend,
            "frames": info["frames"],
            "fps": 1.0 / (dt * stride),
            "width": width,
            "height": height,
            "seconds": L * dt,
            "return": float(traj.returns()[0]),
            "genome": which,
            "seed": seed,
        }
    raise NoGLBackend(
        "no OpenGL backend for offscreen rendering ("
        + "; ".join(errors)
        + "); install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL"
    )
