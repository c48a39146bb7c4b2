"""Figures of the analyses, drawn on matplotlib `Figure` objects with the Agg canvas (no pyplot, no display)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = [
    "weights_over_time",
    "plasticity",
    "pca_trajectory",
    "spectra",
    "freeze",
    "self_distance",
    "sensitivity",
    "convergence",
    "perturbation",
    "switching",
    "grid_heatmaps",
    "fitness_heatmap",
    "learning_curves",
    "morph_bars",
    "gait_scatter",
]

DPI = 110


def _figure(w: float, h: float, ncols: int = 1, nrows: int = 1, **kw):
    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _vlines(ax, times: Sequence[float], color="k", label=None, style="--"):
    for i, t in enumerate(times):
        ax.axvline(t, color=color, ls=style, lw=1, label=label if i == 0 else None)


def weights_over_time(times, weights, indices, marks=(), title="Plastic weights") -> Figure:
    fig, ax = _figure(8, 3.2)
    ax = ax[0, 0]
    for j in indices:
        ax.plot(times, weights[:, j], lw=1, label=f"w[{j}]")
    _vlines(ax, marks)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("weight")
    ax.set_title(title)
    ax.legend(fontsize=6, ncol=5, loc="upper right")
    return fig


def _at_updates(times, dW, every: int):
    """dW at the Hebbian updates only (steps 0, tau, 2 tau, ...): in between it is 0 by construction,
    and plotting those zeros draws a comb instead of the plasticity's course."""
    every = max(1, int(every))
    return np.asarray(times)[::every], np.asarray(dW)[..., ::every]


def _dw_label(every: int) -> str:
    return r"$\Delta W_t$" + (f" (updates, every {int(every)} steps)" if every > 1 else "")


def plasticity(times, dW, marks=(), title="Total plasticity", log=False, mark_label=None, every: int = 1) -> Figure:
    fig, ax = _figure(8, 3)
    ax = ax[0, 0]
    ax.plot(*_at_updates(times, dW, every), lw=1)
    _vlines(ax, marks, color="r", label=mark_label)
    if mark_label and len(marks):
        ax.legend(fontsize=8)
    if log:
        ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_xlabel("time (s)" + (f"; at the Hebbian updates, every {int(every)} steps" if every > 1 else ""))
    ax.set_ylabel(r"$\Delta W_t=\sum_k\|W^k_t-W^k_{t-1}\|_2$")
    ax.set_title(title)
    return fig


def pca_trajectory(
    embedding, times, title="PCA of the weights", colors=None, color_label="time (s)", labels=None, explained=None
) -> Figure:
    """2-D trajectory; coloured by time, or by integer phase `colors` with `labels`."""
    fig, ax = _figure(5.5, 4.5)
    ax = ax[0, 0]
    e = np.asarray(embedding)
    ax.plot(e[:, 0], e[:, 1], color="0.8", lw=0.6, zorder=1)
    if colors is None:
        sc = ax.scatter(e[:, 0], e[:, 1], c=times, s=6, cmap="viridis", zorder=2)
        fig.colorbar(sc, ax=ax, label=color_label)
    else:
        colors = np.asarray(colors)
        for k in np.unique(colors):
            sel = colors == k
            name = labels[int(k)] if labels is not None else f"phase {k}"
            ax.scatter(e[sel, 0], e[sel, 1], s=6, label=name, zorder=2)
        ax.legend(fontsize=8)
    ax.plot(*e[0, :2], "k^", ms=8, label="start", zorder=3)
    ax.plot(*e[-1, :2], "ks", ms=7, label="end", zorder=3)
    if explained is not None:
        ax.set_xlabel(f"PC1 ({100 * explained[0]:.1f} %)")
        ax.set_ylabel(f"PC2 ({100 * explained[1]:.1f} %)")
    else:
        ax.set_xlabel("PC1")
        ax.set_ylabel("PC2")
    ax.set_title(title)
    return fig


def spectra(freqs_a, amp_a, dom_a, freqs_w, amp_w, dom_w) -> Figure:
    fig, axes = _figure(10, 3.4, ncols=2)
    ax = axes[0, 0]
    for j in range(amp_a.shape[1]):
        ax.plot(freqs_a[1:], amp_a[1:, j], lw=1, label=f"a{j}")
    _vlines(ax, [dom_a], color="r")
    ax.set_title(f"Actions: dominant {dom_a:.3g} Hz")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("amplitude")
    ax.legend(fontsize=6, ncol=3)
    ax = axes[0, 1]
    for j in range(amp_w.shape[1]):
        ax.plot(freqs_w[1:], amp_w[1:, j], lw=0.6, alpha=0.7)
    _vlines(ax, [dom_w], color="r")
    ax.set_title(f"{amp_w.shape[1]} random weights: dominant {dom_w:.3g} Hz")
    ax.set_xlabel("frequency (Hz)")
    return fig


def freeze(times, frozen, control, freeze_time, dW_frozen=None, dW_control=None, every: int = 1) -> Figure:
    rows = 2 if dW_frozen is not None else 1
    fig, axes = _figure(8, 2.8 * rows, nrows=rows, sharex=True)
    ax = axes[0, 0]
    ax.plot(times, control, lw=1, label="plastic (control)")
    ax.plot(times, frozen, lw=1, label="frozen")
    _vlines(ax, [freeze_time], color="r", label="freeze")
    ax.set_ylabel("step reward")
    ax.legend(fontsize=8)
    ax.set_title("Freeze experiment: Hebbian updates stopped, forward passes go on")
    if dW_frozen is not None:
        ax = axes[1, 0]
        ax.plot(*_at_updates(times, dW_control, every), lw=1, label="plastic (control)")
        ax.plot(*_at_updates(times, dW_frozen, every), lw=1, label="frozen")
        _vlines(ax, [freeze_time], color="r")
        ax.set_ylabel(_dw_label(every))
    axes[-1, 0].set_xlabel("time (s)")
    return fig


def self_distance(times, D, marks=(), title="Self-distance of weight snapshots") -> Figure:
    fig, ax = _figure(5.5, 4.6)
    ax = ax[0, 0]
    t = np.asarray(times)
    im = ax.imshow(D, origin="lower", cmap="magma", extent=(t[0], t[-1], t[0], t[-1]), aspect="auto")
    fig.colorbar(im, ax=ax, label=r"$\sum_k\|W^k_i-W^k_j\|_2$")
    for m in marks:
        ax.axvline(m, color="c", ls="--", lw=1)
        ax.axhline(m, color="c", ls="--", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("time (s)")
    ax.set_title(title)
    return fig


def sensitivity(times, trajectories, weight_indices, embeddings, seeds, explained=None) -> Figure:
    fig, axes = _figure(11, 4, ncols=2)
    ax = axes[0, 0]
    styles = ["-", "--", ":"]
    for s, (w, seed) in enumerate(zip(trajectories, seeds)):
        color = f"C{s % 10}"
        for j, idx in enumerate(weight_indices):
            ax.plot(times, w[:, idx], color=color, ls=styles[j % 3], lw=1, label=f"W0 seed {seed}" if j == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("weight (" + ", ".join(f"w[{i}]" for i in weight_indices) + ")")
    ax.legend(fontsize=7)
    ax.set_title("Three weights under different initial weights")
    ax = axes[0, 1]
    for s, (e, seed) in enumerate(zip(embeddings, seeds)):
        ax.plot(e[:, 0], e[:, 1], lw=0.8, color=f"C{s % 10}", label=f"W0 seed {seed}")
        ax.plot(*e[0, :2], "^", color=f"C{s % 10}")
        ax.plot(*e[-1, :2], "s", color=f"C{s % 10}")
    if explained is not None:
        ax.set_xlabel(f"PC1 ({100 * explained[0]:.1f} %)")
        ax.set_ylabel(f"PC2 ({100 * explained[1]:.1f} %)")
    ax.set_title("Shared PCA basis (^ start, s end)")
    return fig


def convergence(ratios, rho, member_fractions, member_labels) -> Figure:
    fig, axes = _figure(10, 3.4, ncols=2)
    ax = axes[0, 0]
    r = np.asarray(ratios, float)
    r = r[np.isfinite(r)]
    if len(r):
        ax.hist(r, bins=min(30, max(5, len(r) // 2)), color="C0")
    ax.axvline(rho, color="r", ls="--", label=f"rho = {rho:g}")
    ax.set_xlabel("mean dW late / mean dW early")
    ax.set_ylabel("rollouts")
    ax.legend(fontsize=8)
    ax.set_title("Convergence criterion over rollouts x members")
    ax = axes[0, 1]
    ax.bar(range(len(member_fractions)), member_fractions, color="C2")
    ax.set_xticks(range(len(member_fractions)), member_labels, fontsize=8)
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction fixed point")
    ax.set_title("Per member")
    return fig


def perturbation(
    times,
    rewards,
    smoothed,
    dW,
    collision_time,
    contact_times=(),
    recovery_time=None,
    distance=None,
    weight_times=None,
    every: int = 1,
) -> Figure:
    rows = 3 if distance is not None else 2
    fig, axes = _figure(9, 2.6 * rows, nrows=rows, sharex=True)
    ax = axes[0, 0]
    ax.plot(times, rewards, lw=0.6, color="0.6", label="step reward")
    ax.plot(times, smoothed, lw=1.2, color="C0", label="smoothed")
    ax.set_ylabel("reward")
    for ax_ in axes[:, 0]:
        if collision_time is not None:
            ax_.axvline(collision_time, color="r", ls="--", lw=1)
        for t in contact_times:
            ax_.axvspan(t - 0.5 * (times[1] - times[0]), t + 0.5 * (times[1] - times[0]), color="r", alpha=0.15, lw=0)
        if recovery_time is not None:
            ax_.axvline(recovery_time, color="g", ls=":", lw=1.2)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Perturbation: collision (red dashed, contact shaded), recovery (green dotted)")
    ax = axes[1, 0]
    ax.plot(*_at_updates(times, dW, every), lw=1)
    ax.set_ylabel(_dw_label(every))
    if distance is not None:
        ax = axes[2, 0]
        ax.plot(weight_times, distance, lw=1, color="C3")
        ax.set_ylabel("distance to W before")
    axes[-1, 0].set_xlabel("time (s)")
    return fig


def switching(times, velocity, targets, switch_times, dW=None, every: int = 1) -> Figure:
    rows = 2 if dW is not None else 1
    fig, axes = _figure(9, 3 * rows, nrows=rows, sharex=True)
    ax = axes[0, 0]
    ax.plot(times, velocity, lw=1, label="forward velocity")
    edges = [0.0] + list(switch_times) + [float(times[-1])]
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        if targets[k] is not None:
            ax.hlines(targets[k], a, b, colors="k", linestyles="--", lw=1, label="target" if k == 0 else None)
    _vlines(ax, switch_times, color="r", label="switch")
    ax.set_ylabel("v_x (m/s)")
    ax.legend(fontsize=8)
    ax.set_title("Attractor switching")
    if dW is not None:
        ax = axes[1, 0]
        ax.plot(*_at_updates(times, dW, every), lw=1)
        _vlines(ax, switch_times, color="r")
        ax.set_ylabel(_dw_label(every))
    axes[-1, 0].set_xlabel("time (s)")
    return fig


def label_cells(ax, image, data) -> None:
    """Each finite cell's value written on it, dark on light colours and light on dark ones."""
    for i in range(data.shape[0]):
        for j in range(data.shape[1]):
            value = data[i, j]
            if not np.isfinite(value):
                continue
            r, g, b, _ = image.cmap(image.norm(value))
            color = "k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w"
            ax.text(
                j,
                i,
                f"{value:.2f}" if abs(value) < 100 else f"{value:.0f}",
                ha="center",
                va="center",
                color=color,
                fontsize=8,
            )


def grid_heatmaps(windows, hzs, ratio, fitness) -> Figure:
    fig, axes = _figure(11, 4.2, ncols=2)
    for ax, data, title, cmap in (
        (axes[0, 0], ratio, "Fraction converging (fixed point)", "viridis"),
        (axes[0, 1], fitness, "Fitness (mean over seeds)", "magma"),
    ):
        im = ax.imshow(data, origin="lower", cmap=cmap, aspect="auto")
        fig.colorbar(im, ax=ax)
        ax.set_xticks(range(len(hzs)), [f"{h:g}" for h in hzs])
        ax.set_yticks(range(len(windows)), [str(w) for w in windows])
        ax.set_xlabel("f_hebb (Hz)")
        ax.set_ylabel("M (window)")
        ax.set_title(title)
        label_cells(ax, im, data)
    return fig


def fitness_heatmap(windows, hzs, table) -> Figure:
    """The grid's final best fitness (mean over seeds) per (M, f_hebb), M increasing upwards."""
    fig, ax = _figure(1.2 * len(hzs) + 2, 0.8 * len(windows) + 1.5)
    ax = ax[0, 0]
    image = ax.imshow(table, origin="lower", cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(hzs)), [f"{hz:g}" for hz in hzs])
    ax.set_yticks(range(len(windows)), [str(w) for w in windows])
    ax.set_xlabel("f_hebb (Hz)")
    ax.set_ylabel("window M")
    label_cells(ax, image, table)
    fig.colorbar(image, ax=ax, label="final best fitness")
    return fig


def learning_curves(tasks, curves) -> Figure:
    """One panel per task: per controller the mean best fitness per generation and its 95 % band;
    curves[task][controller] = (generations, mean, low, high)."""
    ncols = min(len(tasks), 2)
    nrows = math.ceil(len(tasks) / ncols)
    fig, axes = _figure(6.0 * ncols, 3.8 * nrows, ncols=ncols, nrows=nrows)
    for index, task in enumerate(tasks):
        ax = axes[index // ncols, index % ncols]
        for controller, (generations, mean, low, high) in curves[task].items():
            (line,) = ax.plot(generations, mean, lw=1.4, label=controller)
            ax.fill_between(generations, low, high, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(task)
        ax.set_xlabel("generation")
        ax.set_ylabel("best fitness")
        ax.legend(fontsize=7, ncol=2)
    for index in range(len(tasks), nrows * ncols):
        axes[index // ncols, index % ncols].set_visible(False)
    return fig


def morph_bars(variants, means, lows, highs, seen) -> Figure:
    fig, ax = _figure(7, 3.8)
    ax = ax[0, 0]
    means, lows, highs = (np.asarray(x, float) for x in (means, lows, highs))
    err = np.vstack([means - lows, highs - means])
    err = np.where(np.isfinite(err), err, 0.0)
    colors = ["C0" if s else "C1" for s in seen]
    ax.bar(range(len(variants)), means, yerr=err, color=colors, capsize=4)
    ax.set_xticks(range(len(variants)), variants)
    ax.set_ylabel("return (mean, 95 % CI)")
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color="C0", label="seen in training"), Patch(color="C1", label="unseen")], fontsize=8)
    ax.set_title("AntMutilated: return per variant")
    return fig


def gait_scatter(velocity, air_time, fixed, labels) -> Figure:
    fig, ax = _figure(6, 4.2)
    ax = ax[0, 0]
    velocity, air_time, fixed = np.asarray(velocity, float), np.asarray(air_time, float), np.asarray(fixed, bool)
    if fixed.any():
        ax.scatter(velocity[fixed], air_time[fixed], marker="o", s=50, label="fixed point")
    if (~fixed).any():
        ax.scatter(velocity[~fixed], air_time[~fixed], marker="x", s=50, label="limit cycle")
    for v, a, name in zip(velocity, air_time, labels):
        ax.annotate(name, (v, a), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("mean forward velocity (m/s)")
    ax.set_ylabel("mean foot air time (s)")
    ax.legend(fontsize=8)
    ax.set_title("Go1 gaits")
    return fig
