"""Compiled loops of the rollout's per-step work: observation statistics, normalization, clipping.

A lane's control step used to run a dozen numpy calls here on (simulations, obs_dim) buffers, each
paying numpy's per-call overhead and, right after the physics, cold caches for its code: together
about 1.5 % of HalfCheetah's physics in the evaluator's lanes. Each function below does one of
those jobs in one compiled pass (numba), with the same IEEE operations on each element in the same
order as the numpy code it replaces, so results are bit-identical (tests/engine/test_compiled.py
checks each against that numpy code on fresh random inputs, non-finite ones included). numba
compiles without fast-math: no fused multiply-adds, no reassociation; Taichi's kernels could not
stand in, as Taichi compiles every kernel of a process with fast-math.

Compiled on first call for each argument type and cached on disk (numba's `cache=True`); numba
itself is imported at the first call (`envs.compiled.lazy_njit`).
"""

from __future__ import annotations

import numpy as np

from envs.compiled import lazy_njit as _jit

__all__ = ["accumulate_deviations", "clip_in_place", "normalize_into"]


@_jit
def accumulate_deviations(obs, shift, s1, s2, counts) -> bool:
    """dev = obs - shift; s1 += dev; s2 += dev * dev; counts += 1, for (n, d) float64 buffers and
    (n,) counts. Returns False, having changed nothing, when some dev is not finite (the caller
    then takes its row-by-row path)."""
    n, d = obs.shape
    for i in range(n):
        for j in range(d):
            if not np.isfinite(obs[i, j] - shift[i, j]):
                return False
    for i in range(n):
        for j in range(d):
            dev = obs[i, j] - shift[i, j]
            s1[i, j] += dev
            s2[i, j] += dev * dev
        counts[i] += 1
    return True


@_jit
def normalize_into(obs, mean, std, bounds, out) -> None:
    """out = clip((obs - mean) / std, bounds[0], bounds[1]) as `RunningNorm.normalize` computes it
    into `out`: the difference rounded to out's dtype, then divided in float64 and rounded again;
    bounds in out's dtype, as numpy's clip takes them (±inf: no clipping). NaN stays NaN."""
    n, d = obs.shape
    low, high = bounds[0], bounds[1]
    for i in range(n):
        for j in range(d):
            out[i, j] = obs[i, j] - mean[j]
            out[i, j] = out[i, j] / std[j]
            value = out[i, j]
            if value < low:
                out[i, j] = low
            elif value > high:
                out[i, j] = high


@_jit
def clip_in_place(values, bounds) -> None:
    """values = clip(values, bounds[0], bounds[1]) (bounds in values' dtype); NaN stays NaN."""
    n, d = values.shape
    low, high = bounds[0], bounds[1]
    for i in range(n):
        for j in range(d):
            value = values[i, j]
            if value < low:
                values[i, j] = low
            elif value > high:
                values[i, j] = high
