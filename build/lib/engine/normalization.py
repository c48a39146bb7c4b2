"""Running observation statistics with Chan et al.'s parallel merge.

The engine keeps one ``RunningNorm`` for the whole population: frozen while a generation's
rollouts run, then updated from their observations. A distributed worker computes
``delta_from(batch)`` on its shard and sends the three arrays (count, mean, m2); the driver
``merge``s them. Merging is exact up to floating-point rounding and independent of how the data
was split, so the result matches ``np.mean``/``np.var`` of all observations concatenated.

Chan, Golub & LeVeque (1979): for two sets A and B with counts n_a, n_b, means m_a, m_b and sums
of squared deviations M2_a, M2_b, with n = n_a + n_b and delta = m_b - m_a,

    mean = m_a + delta * n_b / n
    M2   = M2_a + M2_b + delta^2 * n_a * n_b / n

Normalization is ``(x - mean) / sqrt(max(var, var_floor) + eps)``. The floor matters: a dimension
that has not moved yet (a contact sensor before the first contact) has variance ~0, and dividing
by sqrt(1e-8) would turn its first real signal into values of 1e4 that saturate the network. The
default floor 1e-2 (std >= 0.1) is the OpenAI evolution-strategies reference's choice.
With no data (count 0) mean is 0 and var 1, so normalize only applies ``clip``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["RunningNorm", "batch_statistics"]


def batch_statistics(batch: np.ndarray, dim: int, mask: np.ndarray | None = None) -> tuple[int, np.ndarray, np.ndarray]:
    """``(count, mean, m2)`` of the finite rows of ``batch`` (shape ``(..., dim)``).

    ``mask`` (shape ``batch.shape[:-1]``, bool) selects rows, e.g. steps before an episode ended.
    Rows with any non-finite entry are dropped: one diverged rollout must not poison the
    statistics of the whole run. An empty selection gives ``(0, zeros, zeros)``.
    """
    batch = np.asarray(batch, dtype=np.float64)
    if batch.ndim == 0 or batch.shape[-1] != dim:
        raise ValueError(f"batch must have shape (..., {dim}), got {batch.shape}")
    rows = batch.reshape(-1, dim)
    keep = np.all(np.isfinite(rows), axis=1)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != batch.shape[:-1]:
            raise ValueError(f"mask must have shape {batch.shape[:-1]}, got {mask.shape}")
        keep &= mask.reshape(-1)
    if not keep.all():
        rows = rows[keep]
    count = rows.shape[0]
    if count == 0:
        return 0, np.zeros(dim), np.zeros(dim)
    mean = rows.mean(axis=0)
    # Two-pass: sum of squared deviations from the batch mean, not E[x^2] - E[x]^2, which cancels.
    m2 = np.sum((rows - mean) ** 2, axis=0)
    return count, mean, m2


class RunningNorm:
    """Running mean and variance per dimension (float64), mergeable across workers."""

    def __init__(self, dim: int, var_floor: float = 1e-2, eps: float = 1e-8) -> None:
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
            raise ValueError(f"dim must be an integer >= 1, got {dim!r}")
        if not (var_floor >= 0.0 and np.isfinite(var_floor)):
            raise ValueError(f"var_floor must be >= 0, got {var_floor!r}")
        if not (eps >= 0.0 and np.isfinite(eps)):
            raise ValueError(f"eps must be >= 0, got {eps!r}")
        self.dim = int(dim)
        self.var_floor = float(var_floor)
        self.eps = float(eps)
        self.count = 0
        self._mean = np.zeros(self.dim)
        self.m2 = np.zeros(self.dim)

    # ------------------------------------------------------------------ statistics
    @property
    def mean(self) -> np.ndarray:
        """Running mean (zeros before any data)."""
        return self._mean.copy()

    @property
    def var(self) -> np.ndarray:
        """Population variance (ddof 0, as ``np.var``), ones before any data; no floor applied."""
        if self.count == 0:
            return np.ones(self.dim)
        return self.m2 / self.count

    @property
    def std(self) -> np.ndarray:
        """The divisor ``normalize`` uses: sqrt(max(var, var_floor) + eps)."""
        return np.sqrt(np.maximum(self.var, self.var_floor) + self.eps)

    def delta_from(self, batch: np.ndarray, mask: np.ndarray | None = None) -> tuple[int, np.ndarray, np.ndarray]:
        """Statistics ``(count, mean, m2)`` of a batch, to ``merge`` here or on another process.

        Does not change this normalizer. See ``batch_statistics`` for ``mask`` and non-finite rows.
        """
        return batch_statistics(batch, self.dim, mask)

    def merge(self, count: int, mean: np.ndarray, m2: np.ndarray) -> None:
        """Fold in statistics of other data (Chan et al.'s parallel update)."""
        count = int(count)
        mean = np.asarray(mean, dtype=np.float64).reshape(-1)
        m2 = np.asarray(m2, dtype=np.float64).reshape(-1)
        if count < 0 or mean.shape != (self.dim,) or m2.shape != (self.dim,):
            raise ValueError(f"merge needs count >= 0 and mean, m2 of shape ({self.dim},)")
        if count == 0:
            return
        if self.count == 0:
            self.count, self._mean, self.m2 = count, mean.copy(), m2.copy()
            return
        total = self.count + count
        delta = mean - self._mean
        self._mean = self._mean + delta * (count / total)
        self.m2 = self.m2 + m2 + delta**2 * (self.count * count / total)
        self.count = total

    def merge_from(self, other: RunningNorm) -> None:
        """Fold in another normalizer's statistics."""
        if other.dim != self.dim:
            raise ValueError(f"cannot merge dim {other.dim} into dim {self.dim}")
        self.merge(other.count, other._mean, other.m2)

    def update(self, batch: np.ndarray, mask: np.ndarray | None = None) -> int:
        """Fold in a batch of shape ``(..., dim)``; returns how many rows were used."""
        count, mean, m2 = self.delta_from(batch, mask)
        self.merge(count, mean, m2)
        return count

    # ------------------------------------------------------------------ use
    def normalize(self, x: np.ndarray, clip: float | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """``(x - mean) / sqrt(max(var, var_floor) + eps)``, optionally clipped to [-clip, clip].

        ``x`` has shape ``(..., dim)``. ``out`` (may be ``x`` itself) receives the result, e.g. a
        float32 buffer handed to the kernels; otherwise a new float64 array is returned.
        """
        x = np.asarray(x)
        if x.ndim == 0 or x.shape[-1] != self.dim:
            raise ValueError(f"x must have shape (..., {self.dim}), got {x.shape}")
        if out is None:
            out = np.empty(x.shape, dtype=np.float64)
        np.subtract(x, self._mean, out=out, casting="same_kind")
        np.divide(out, self.std, out=out, casting="same_kind")
        if clip is not None:
            np.clip(out, -clip, clip, out=out)
        return out

    def copy(self) -> RunningNorm:
        """Independent copy, e.g. the frozen snapshot used during a generation's rollouts."""
        clone = RunningNorm(self.dim, self.var_floor, self.eps)
        clone.count, clone._mean, clone.m2 = self.count, self._mean.copy(), self.m2.copy()
        return clone

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Plain data: ``{"count": int, "mean": (dim,), "m2": (dim,)}``. var_floor and eps are
        settings, not state: they come from the run's config."""
        return {"count": self.count, "mean": self._mean.copy(), "m2": self.m2.copy()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        mean = np.array(state["mean"], dtype=np.float64)
        m2 = np.array(state["m2"], dtype=np.float64)
        count = int(state["count"])
        if mean.shape != (self.dim,) or m2.shape != (self.dim,) or count < 0:
            raise ValueError(f"normalizer state does not fit dim {self.dim}")
        self.count, self._mean, self.m2 = count, mean, m2

    def __repr__(self) -> str:
        return f"RunningNorm(dim={self.dim}, count={self.count}, var_floor={self.var_floor}, eps={self.eps})"
