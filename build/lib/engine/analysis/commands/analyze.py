"""`python run.py analyze RUN_DIR`: the weight dynamics of one deployed genome."""

from __future__ import annotations

import numpy as np

from engine import deploy as dep

from .. import figures as figs
from ..dynamics import (
    convergence_ratio,
    convergence_verdict,
    distance_to,
    pick_weights,
    self_distance,
    shared_pca,
    total_plasticity,
)
from ..dynamics import pca_layers as weight_columns
from ..experiments import freeze_effect
from ..inputs import (
    AnalysisError,
    check_pca_layers,
    default_rho,
    genome_choice,
    load,
    out_dir,
    pca_description,
    policy_summary,
    require_plastic,
    rollout_verdicts,
    run_name,
    run_tau,
    select,
)
from ..report import Report
from ..spectra import dominant_frequencies, dominant_frequency, spectrum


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
    pca_layers: str = "0",
    shown_weights: int = 10,
    spectral_weights: int = 30,
    init_seeds: int = 5,
    max_snapshots: int = 250,
    threads: int | None = None,
) -> dict:
    """`python run.py analyze RUN_DIR`: weight dynamics of one genome; see the issue's list."""
    run = load(run)
    require_plastic(run, "analyze")
    which = genome_choice(genome)
    genome_vec = select(run, which)
    task_id, task_kwargs = run.config.task.id, dict(run.config.task.kwargs)
    dt = dep.task_dt(task_id, task_kwargs)
    steps = dep.seconds_to_steps(seconds, dt)
    if steps < 4:
        raise AnalysisError(f"--seconds {seconds} is only {steps} steps at dt {dt:g} s; need at least 4")
    rho = default_rho(task_id) if rho is None else float(rho)
    if not rho > 0:
        raise AnalysisError(f"--rho must be > 0; got {rho}")
    if rollouts < 1 or members < 1:
        raise AnalysisError("--rollouts and --members must be >= 1")
    freeze_step = steps // 2 if freeze_at is None else int(round(float(freeze_at) / dt))
    if not 0 < freeze_step < steps:
        raise AnalysisError(f"--freeze-at must lie inside the deployment (0, {steps * dt:g}) s; got {freeze_at}")
    tau = run_tau(run)
    folder = out_dir(out, run, "analysis")
    common = dict(steps=steps, threads=threads)

    # One batched deployment (one pool, one network build) holds every rollout of the analysis:
    # row 0 the genome (the main trajectory), row 1 the same rollout frozen at freeze_step, then
    # init_seeds rows with one environment seed and different initial weights, then the top
    # members x rollouts for the convergence fraction (member-major).
    top = select(run, f"top:{members}")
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

    check_pca_layers(pca_layers, traj.layer_shapes)

    def pca_layers_of(weights):
        return weight_columns(weights, traj.layer_shapes, pca_layers)

    L = len(W) - 1
    wt = traj.weight_times[: L + 1]
    st = traj.step_times[:L]
    dW = total_plasticity(W, traj.layer_shapes)
    verdict = convergence_verdict(dW, rho, update_every=tau)
    report = Report(folder)

    shown = pick_weights(W.shape[1], shown_weights, seed, W)
    report.figure(
        figs.weights_over_time(wt, W, shown, title=f"{len(shown)} random plastic weights"),
        "weights.png",
        "Trajectories of randomly chosen plastic weights.",
    )
    report.figure(
        figs.plasticity(
            st,
            dW,
            title=f"Total plasticity; verdict: "
            f"{'fixed point' if verdict['fixed_point'] else 'limit cycle / no convergence'}"
            f" (late/early = {verdict['ratio']:.3g}, rho = {rho:g})",
            every=tau,
        ),
        "plasticity.png",
        "Total plasticity dW_t, summed over layers.",
    )
    pca = shared_pca([pca_layers_of(W)])
    report.figure(
        figs.pca_trajectory(
            pca["embedding"],
            wt,
            explained=pca["explained_variance_ratio"],
            title=f"PCA of the weights ({pca_description(pca_layers)}; StandardScaler, 2 components)",
        ),
        "pca.png",
        "Weights over time projected on their first two principal components.",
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
    report.figure(
        figs.spectra(fa, amp_a, dom_a, fw, amp_w, dom_w),
        "spectra.png",
        "Amplitude spectra of the actions and of random weights, dominant non-zero frequency in red.",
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
    report.figure(
        figs.freeze(st, frozen_rewards, control_rewards, freeze_step * dt, dW_frozen, dW, every=tau),
        "freeze.png",
        "Step reward with Hebbian updates frozen at the red line, against the plastic rollout.",
    )

    # self-distance
    idx, D = self_distance(W, traj.layer_shapes, max_snapshots=max_snapshots)
    report.figure(
        figs.self_distance(wt[idx], D),
        "self_distance.png",
        "Summed layer distances between all pairs of weight snapshots.",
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
    spca = shared_pca([pca_layers_of(w) for w in sens_w])
    three = pick_weights(W.shape[1], 3, seed + 2, W)
    report.figure(
        figs.sensitivity(
            traj.weight_times, sens_w, three, spca["embeddings"], wseeds, spca["explained_variance_ratio"]
        ),
        "sensitivity.png",
        "Different random initial weights, same environment seed: three weights and a shared PCA basis.",
    )
    finals = np.stack([w[-1] for w in sens_w])
    pair = [
        float(distance_to(finals[j : j + 1], finals[i], traj.layer_shapes)[0])
        for i in range(init_seeds)
        for j in range(i + 1, init_seeds)
    ]
    sens_verdicts = rollout_verdicts(traj, rho, tau, sens_rows)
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
    conv_verdicts = rollout_verdicts(traj, rho, tau, conv_rows)
    flags = np.array([v["fixed_point"] for v in conv_verdicts]).reshape(k, rollouts)
    ratios = np.array([v["ratio"] for v in conv_verdicts], float)
    fitness = np.asarray(run.fitness, float)
    order = np.argsort(-np.where(np.isfinite(fitness), fitness, -np.inf), kind="stable")[:k]
    member_fr = flags.mean(axis=1)
    report.figure(
        figs.convergence(ratios, rho, member_fr, [f"#{int(i)}" for i in order]),
        "convergence.png",
        "Late/early plasticity ratio over rollouts x top members; below rho counts as a fixed point.",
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
        "run": run_name(run),
        "task": task_id,
        "task_kwargs": task_kwargs,
        "policy": policy_summary(run),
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
        "pca": {"explained_variance_ratio": pca["explained_variance_ratio"], "weights": pca_description(pca_layers)},
        "fourier": fourier,
        "freeze": freeze,
        "self_distance": self_dist,
        "sensitivity": sensitivity,
        "convergence": convergence,
    }
    report.table(
        "Convergence per member",
        ("member", "fitness", "fraction fixed point"),
        [(int(i), float(f), float(m)) for i, f, m in zip(order, fitness[order], member_fr)],
    )
    report.table(
        "Freeze",
        ("", "before", "after"),
        [
            ("frozen rollout", freeze["reward_before"], freeze["reward_after"]),
            ("plastic control", freeze.get("control_before"), freeze.get("control_after")),
        ],
    )
    report.write(
        summary,
        f"analyze: {run_name(run)}",
        notes=[f"Genome {which} of {task_id}, {steps} steps ({steps * dt:g} s at dt {dt:g} s), tau = {tau}."],
    )
    return summary
