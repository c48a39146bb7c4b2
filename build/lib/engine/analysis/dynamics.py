"""Weight dynamics: total plasticity, the fixed-point criterion, PCA embeddings, self-distances.

Every function takes plain arrays: a weight trajectory is (T + 1, num_weights) (one snapshot per
step, flattened layer after layer, each (out, in) row-major, as `engine.deploy.Trajectory.weights`
stores it) together with the layers' shapes ((out, in), ...).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "layer_slices",
    "total_plasticity",
    "convergence_verdict",
    "convergence_ratio",
    "pca_embedding",
    "pca_layers",
    "shared_pca",
    "self_distance",
    "snapshot_indices",
    "pick_weights",
    "distance_to",
]

#: The paper's threshold factor for the Gymnasium table (each task's own is `Task.convergence_rho`).
DEFAULT_RHO = 0.9
EARLY_FRACTION = 0.05


def layer_slices(layer_shapes, num_weights: int | None = None) -> list[slice]:
    """Column ranges of each layer in a flattened weight vector (one range for all if no shapes)."""
    if not layer_shapes:
        if num_weights is None:
            raise ValueError("need layer_shapes or num_weights")
        return [slice(0, num_weights)]
    out, start = [], 0
    for o, i in layer_shapes:
        out.append(slice(start, start + int(o) * int(i)))
        start += int(o) * int(i)
    if num_weights is not None and start != num_weights:
        raise ValueError(f"layer shapes {tuple(layer_shapes)} hold {start} weights, the trajectory {num_weights}")
    return out


def _layer_norms(diff: np.ndarray, slices) -> np.ndarray:
    """Sum over layers of each layer's Frobenius norm, along the last axis."""
    diff = np.asarray(diff, np.float64)
    return sum(np.sqrt(np.sum(np.square(diff[..., s]), axis=-1)) for s in slices)


def total_plasticity(weights, layer_shapes=()) -> np.ndarray:
    """dW_t = sum over layers k of ||W^k_t - W^k_{t-1}||_2 (Frobenius), t = 1..T: shape (T,) (or (..., T))."""
    weights = np.asarray(weights)
    if weights.ndim < 2 or weights.shape[-2] < 2:
        raise ValueError(f"weights must be (..., T + 1, num_weights) with T >= 1; got {weights.shape}")
    slices = layer_slices(layer_shapes, weights.shape[-1])
    return _layer_norms(np.diff(weights.astype(np.float64), axis=-2), slices)


def convergence_verdict(
    dW, rho: float = DEFAULT_RHO, early_fraction: float = EARLY_FRACTION, update_every: int = 1
) -> dict:
    """The paper's fixed-point criterion on one total-plasticity series dW (T,).

    Only the steps that can change the weights count: with tau = update_every the update of step t
    (t = 0, tau, 2 tau, ...) makes dW[t], so the series is taken as dW[::tau] (otherwise the zeros
    between updates would weigh differently in a short early window and in the long late one).
    early = the first ceil(early_fraction * n) of those n values (at least 1), late = the rest;
    fixed point if mean(late) < rho * mean(early). Non-finite values (a stopped rollout) are dropped.
    """
    dW = np.asarray(dW, np.float64).reshape(-1)[:: max(1, int(update_every))]
    dW = dW[np.isfinite(dW)]
    if len(dW) < 2:
        raise ValueError("need at least two weight updates to compare early and late plasticity")
    if not 0 < early_fraction < 1:
        raise ValueError(f"early_fraction must be in (0, 1); got {early_fraction!r}")
    n_early = min(len(dW) - 1, max(1, int(np.ceil(early_fraction * len(dW)))))
    early, late = float(dW[:n_early].mean()), float(dW[n_early:].mean())
    return {
        "fixed_point": bool(late < rho * early),
        "early_mean": early,
        "late_mean": late,
        "ratio": float(late / early) if early > 0 else (float("inf") if late > 0 else float("nan")),
        "rho": float(rho),
        "early_updates": int(n_early),
        "late_updates": int(len(dW) - n_early),
    }


def convergence_ratio(verdicts) -> float:
    """Fraction of fixed-point verdicts (dicts from `convergence_verdict` or bools)."""
    flags = [v["fixed_point"] if isinstance(v, dict) else bool(v) for v in np.asarray(verdicts, object).ravel()]
    if not flags:
        raise ValueError("no verdicts")
    return float(np.mean(flags))


def pca_layers(weights, layer_shapes, layers="0") -> np.ndarray:
    """The columns of flattened weight snapshots (..., num_weights) that a PCA looks at: one layer
    (its index; the authors' notebooks use layer 0, the input layer) or "all" (every layer)."""
    weights = np.asarray(weights)
    if str(layers) == "all":
        return weights
    slices = layer_slices(layer_shapes, weights.shape[-1])
    try:
        index = int(layers)
        columns = slices[index] if index >= 0 else None
    except (TypeError, ValueError, IndexError):
        columns = None
    if columns is None:
        raise ValueError(f"PCA layers must be a layer index in [0, {len(slices)}) or 'all'; got {layers!r}")
    return weights[..., columns]


def pca_embedding(weights, n_components: int = 2) -> dict:
    """StandardScaler then PCA of one weight trajectory (T + 1, nW): {"embedding": (T + 1, k), ...}."""
    return shared_pca([weights], n_components)


def shared_pca(trajectories, n_components: int = 2) -> dict:
    """One StandardScaler + PCA basis fitted on several trajectories concatenated (the paper's
    sensitivity analysis), each projected on it. Returns {"embeddings": [(T_i + 1, k), ...],
    "embedding": the first one, "explained_variance_ratio": (k,), "components": (k, nW)}.
    Non-finite snapshots (after a stopped rollout) are left out of the fit and come back NaN.
    """
    from sklearn.decomposition import PCA
    from sklearn.preprocessing import StandardScaler

    arrays = [np.asarray(w, np.float64) for w in trajectories]
    if not arrays or any(a.ndim != 2 for a in arrays) or len({a.shape[1] for a in arrays}) != 1:
        raise ValueError("trajectories must be (T_i + 1, num_weights) arrays with one num_weights")
    finite = [np.isfinite(a).all(axis=1) for a in arrays]
    data = np.concatenate([a[f] for a, f in zip(arrays, finite)])
    k = int(min(n_components, data.shape[0], data.shape[1]))
    if k < 1:
        raise ValueError("not enough finite snapshots for a PCA")
    scaler = StandardScaler().fit(data)
    pca = PCA(n_components=k, svd_solver="full").fit(scaler.transform(data))
    embeddings = []
    for a, f in zip(arrays, finite):
        e = np.full((len(a), n_components), np.nan)
        if f.any():
            e[f, :k] = pca.transform(scaler.transform(a[f]))
        embeddings.append(e)
    ratio = np.zeros(n_components)
    ratio[:k] = pca.explained_variance_ratio_
    return {
        "embeddings": embeddings,
        "embedding": embeddings[0],
        "explained_variance_ratio": ratio,
        "components": pca.components_,
    }


def snapshot_indices(num_snapshots: int, max_snapshots: int = 250) -> np.ndarray:
    """Evenly spaced snapshot indices (all when there are at most max_snapshots), first and last kept."""
    if num_snapshots <= max_snapshots:
        return np.arange(num_snapshots)
    return np.unique(np.round(np.linspace(0, num_snapshots - 1, max_snapshots)).astype(int))


def self_distance(weights, layer_shapes=(), indices=None, max_snapshots: int = 250) -> tuple[np.ndarray, np.ndarray]:
    """D[a, b] = sum over layers of ||W^k_{i_a} - W^k_{i_b}||_2 over snapshots i (subsampled to at most
    max_snapshots unless `indices` are given). Returns (indices, D)."""
    weights = np.asarray(weights, np.float64)
    if indices is None:
        indices = snapshot_indices(len(weights), max_snapshots)
    indices = np.asarray(indices, int)
    snaps = weights[indices]
    slices = layer_slices(layer_shapes, weights.shape[1])
    D = np.zeros((len(indices), len(indices)))
    for a in range(len(indices)):  # row by row: exact differences (no Gram-matrix cancellation)
        D[a] = _layer_norms(snaps - snaps[a], slices)
    return indices, D


def distance_to(weights, reference, layer_shapes=()) -> np.ndarray:
    """(T + 1,) summed layer distances of every snapshot to one reference snapshot (nW,)."""
    weights = np.asarray(weights, np.float64)
    slices = layer_slices(layer_shapes, weights.shape[-1])
    return _layer_norms(weights - np.asarray(reference, np.float64), slices)


def pick_weights(num_weights: int, count: int, seed: int = 0, weights=None) -> np.ndarray:
    """`count` distinct weight indices chosen at random; with a trajectory given, only weights that
    change over it are candidates (a weight pinned at the layer maximum says little)."""
    rng = np.random.default_rng(seed)
    candidates = np.arange(num_weights)
    if weights is not None:
        w = np.asarray(weights, np.float64)
        moving = np.flatnonzero(np.nanstd(w, axis=0) > 0)
        if len(moving) >= min(count, num_weights):
            candidates = moving
    return np.sort(rng.choice(candidates, size=min(count, len(candidates)), replace=False))
