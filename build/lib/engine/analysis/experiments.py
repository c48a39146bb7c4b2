"""Numbers of the deployment experiments: freeze, collision and recovery, switching, confidence intervals."""

from __future__ import annotations

import math

import numpy as np

from .dynamics import distance_to, self_distance, total_plasticity

__all__ = ["moving_average", "freeze_effect", "collision_analysis", "mean_ci", "phase_summary"]


def moving_average(x, window: int) -> np.ndarray:
    """Trailing mean over the last `window` samples (fewer at the start): causal, same length as x."""
    x = np.asarray(x, np.float64)
    window = max(1, int(window))
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def freeze_effect(rewards, freeze_at: int, control=None, window: int | None = None) -> dict:
    """Mean step reward just before and just after the freeze step (windows of equal length w,
    default min(freeze_at, T - freeze_at)), and for the plastic control rollout over the same steps."""
    r = np.asarray(rewards, np.float64)
    T, f = len(r), int(freeze_at)
    if not 0 < f < T:
        raise ValueError(f"freeze_at must be inside the rollout (0 < freeze_at < {T}); got {freeze_at}")
    w = max(1, min(f, T - f) if window is None else int(window))
    w = min(w, f, T - f)
    out = {
        "freeze_step": f,
        "window_steps": int(w),
        "reward_before": float(r[f - w : f].mean()),
        "reward_after": float(r[f : f + w].mean()),
    }
    out["change"] = out["reward_after"] - out["reward_before"]
    if control is not None:
        c = np.asarray(control, np.float64)
        out["control_before"] = float(c[f - w : f].mean())
        out["control_after"] = float(c[f : f + w].mean())
        out["after_vs_control"] = out["reward_after"] - out["control_after"]
    return out


def collision_analysis(
    contact,
    rewards,
    dt: float,
    weights=None,
    layer_shapes=(),
    update_every: int = 1,
    baseline_seconds: float = 2.0,
    smooth_seconds: float = 1.0,
    recovery_fraction: float = 0.9,
    return_factor: float = 3.0,
) -> dict:
    """Collision time, reward drop, recovery time and whether the weights come back.

    contact (T,) bool per step (the pendulum touches the cheetah at the end of step t), rewards (T,),
    weights (T + 1, nW) optional. With c the first contact step and B = baseline_seconds / dt:
    - baseline = mean step reward over steps [c - B, c); the reward is smoothed by a trailing mean
      over smooth_seconds; drop = baseline - min(smoothed reward from c on);
    - recovery: the first step after that minimum where the smoothed reward is back within
      (1 - recovery_fraction) |baseline| of the baseline; recovery_time_s from the collision;
    - weights: W_pre = the snapshot before step c; typical_step = mean per-update change dW over the
      baseline window; return_distance = the smallest distance to W_pre over the last B steps;
      weights_return = return_distance <= return_factor * typical_step (with a floor of 1e-6);
      also the mean pairwise distance between the pre-collision and the final windows against the
      mean pairwise distance within the pre-collision window (the self-distance matrix's blocks).
    """
    contact = np.asarray(contact, bool).reshape(-1)
    r = np.asarray(rewards, np.float64).reshape(-1)
    T = len(r)
    out: dict = {"hit": bool(contact.any()), "steps": int(T), "dt": float(dt)}
    if not contact.any():
        return out
    c = int(np.argmax(contact))
    B = max(1, int(round(baseline_seconds / dt)))
    S = max(1, int(round(smooth_seconds / dt)))
    lo = max(0, c - B)
    baseline = float(r[lo:c].mean()) if c > lo else float("nan")
    smooth = moving_average(r, S)
    after = smooth[c:]
    trough = c + int(np.argmin(after))
    out.update(
        {
            "collision_step": c,
            "collision_time_s": float((c + 1) * dt),
            "contact_steps": int(contact.sum()),
            "last_contact_step": int(len(contact) - 1 - np.argmax(contact[::-1])),
            "baseline_window_steps": int(c - lo),
            "baseline_reward": baseline,
            "min_smoothed_reward": float(after.min()),
            "min_step_reward": float(r[c:].min()),
            "reward_drop": float(baseline - after.min()) if math.isfinite(baseline) else float("nan"),
            "trough_time_s": float((trough + 1) * dt),
        }
    )
    recovered = None
    if math.isfinite(baseline):
        threshold = baseline - (1.0 - recovery_fraction) * abs(baseline)
        ok = np.flatnonzero(smooth[trough:] >= threshold)
        if len(ok):
            recovered = trough + int(ok[0])
        out["recovery_threshold"] = float(threshold)
    out["recovered"] = recovered is not None
    out["recovery_time_s"] = None if recovered is None else float((recovered - c) * dt)
    out["reward_after_recovery"] = None if recovered is None else float(r[recovered:].mean())

    if weights is not None:
        W = np.asarray(weights, np.float64)
        dW = total_plasticity(W, layer_shapes)
        tau = max(1, int(update_every))
        pre_updates = [t for t in range(lo, c) if t % tau == 0]
        typical = float(dW[pre_updates].mean()) if pre_updates else float("nan")
        d = distance_to(W, W[c], layer_shapes)
        late_lo = max(c + 1, len(W) - B)
        return_distance = float(d[late_lo:].min()) if late_lo < len(W) else float("nan")
        floor = max(typical, 1e-6) if math.isfinite(typical) else 1e-6
        pre_idx = np.arange(lo, c + 1)
        late_idx = np.arange(late_lo, len(W))
        within_before = between = float("nan")
        if len(pre_idx) > 1 and len(late_idx):
            idx = np.concatenate([pre_idx, late_idx])
            _, D = self_distance(W, layer_shapes, indices=idx)
            k = len(pre_idx)
            within_before = float(D[:k, :k][np.triu_indices(k, 1)].mean())
            between = float(D[:k, k:].mean())
        out.update(
            {
                "typical_step_distance": typical,
                "max_excursion": float(d[c:].max()),
                "max_excursion_time_s": float((c + int(np.argmax(d[c:]))) * dt),
                "end_distance": float(d[-1]),
                "return_distance": return_distance,
                "return_ratio": float(return_distance / floor),
                "return_factor": float(return_factor),
                "weights_return": bool(return_distance <= return_factor * floor),
                "distance_before_after": between,
                "distance_within_before": within_before,
                "plasticity_before": float(dW[lo:c].mean()) if c > lo else float("nan"),
                "plasticity_after_collision_peak": float(dW[c:].max()),
                "plasticity_final": float(dW[late_lo - 1 :].mean()) if late_lo - 1 < len(dW) else float("nan"),
            }
        )
    return out


def mean_ci(values, level: float = 0.95) -> dict:
    """Mean and the Student-t confidence interval of the mean (half-width NaN for one value)."""
    x = np.asarray(values, np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return {
            "n": 0,
            "mean": float("nan"),
            "ci_low": float("nan"),
            "ci_high": float("nan"),
            "half_width": float("nan"),
        }
    mean = float(x.mean())
    if n == 1:
        half = float("nan")
    else:
        from scipy import stats

        half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return {
        "n": int(n),
        "mean": mean,
        "std": float(x.std(ddof=1)) if n > 1 else 0.0,
        "ci_low": mean - half,
        "ci_high": mean + half,
        "half_width": half,
        "level": level,
    }


def phase_summary(values, boundaries, dt: float, settle_fraction: float = 0.5) -> list[dict]:
    """Per phase [b_i, b_{i+1}) of a (T,) series (phases split at the step boundaries): mean over the
    whole phase and over its settled part (the last settle_fraction of it)."""
    x = np.asarray(values, np.float64)
    edges = [0] + [int(b) for b in boundaries] + [len(x)]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = x[a:b]
        settled = seg[int(len(seg) * (1 - settle_fraction)) :] if len(seg) else seg
        out.append(
            {
                "start_s": a * dt,
                "end_s": b * dt,
                "mean": float(np.nanmean(seg)) if len(seg) else float("nan"),
                "settled_mean": float(np.nanmean(settled)) if len(settled) else float("nan"),
            }
        )
    return out
