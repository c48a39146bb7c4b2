"""Argument checking and small helpers shared by the Taichi policies and their numpy references."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

DTYPES = {"float32": np.float32, "float64": np.float64}
NORMALIZATIONS = ("max", "none", "clip", "oja")
RULES = ("eta_abcd", "abcd")
INIT_WEIGHT_RANGE = 0.1


def hebbian_genome_size(sizes, rule: str = "eta_abcd") -> int:
    """Evolved numbers of a Hebbian MLP: A, B, C, D (and eta for rule "eta_abcd") per weight."""
    per_weight = 5 if rule == "eta_abcd" else 4
    return per_weight * sum(n_in * n_out for n_in, n_out in zip(sizes[:-1], sizes[1:]))


def static_genome_size(sizes, bias: bool = False) -> int:
    """Weights (and biases) of a static MLP."""
    return sum(n_in * n_out + (n_out if bias else 0) for n_in, n_out in zip(sizes[:-1], sizes[1:]))


def gru_genome_size(sizes) -> int:
    """Parameters of a GRU cell with a tanh read-out; sizes = (obs_dim, hidden, act_dim)."""
    n, H, m = sizes
    return 3 * H * n + 3 * H * H + 3 * H + m * H + m


def dtype_name(dtype) -> str:
    """ "float32" or "float64" from a name, a numpy type (np.float32) or a dtype; ValueError otherwise."""
    try:
        name = np.dtype(dtype).name if not isinstance(dtype, str) else dtype
    except TypeError:
        name = dtype
    return check_choice("dtype", name, tuple(DTYPES))


def check_choice(name: str, value, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}; got {value!r}")
    return value


def check_positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def check_sizes(sizes, min_layers: int = 1) -> tuple[int, ...]:
    try:
        sizes = tuple(sizes)
    except TypeError:
        raise ValueError(f"sizes must be a sequence of layer widths; got {sizes!r}") from None
    if len(sizes) < min_layers + 1 or any(
        isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1 for s in sizes
    ):
        raise ValueError(
            f"sizes must be at least {min_layers + 1} positive integers (input, ..., output); got {sizes!r}"
        )
    return tuple(int(s) for s in sizes)


def as_batch(name: str, array, shape: tuple[int, ...], dtype) -> np.ndarray:
    """Return `array` as a C-contiguous array of `shape` and `dtype` (no copy when it already is)."""
    array = np.asarray(array)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got {array.shape}")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise ValueError(f"{name} must hold real numbers (float32 or float64); got dtype {array.dtype}")
    return np.ascontiguousarray(array, dtype=dtype)


def as_mask(name: str, mask, population: int) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.shape != (population,) or mask.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool array of shape ({population},); got {mask.dtype} {mask.shape}")
    return mask


def initial_weights(layer_shapes, population: int, seed, init_range: float = INIT_WEIGHT_RANGE) -> list[np.ndarray]:
    """W0 ~ U(-init_range, init_range) (default 0.1, the paper's), one (P, out, in) array per layer.

    seed: an int (one stream for the whole population) or a sequence of P ints (one stream per
    individual, so an individual's W0 does not depend on which shard of a population it is in).
    """
    seeds = np.asarray(seed)
    if seeds.ndim == 0:
        rng = np.random.default_rng(int(seeds))
        return [rng.uniform(-init_range, init_range, (population, o, i)) for o, i in layer_shapes]
    if seeds.shape != (population,):
        raise ValueError(f"seed must be an int or a sequence of {population} ints; got shape {seeds.shape}")
    out = [np.empty((population, o, i)) for o, i in layer_shapes]
    for p, s in enumerate(seeds.tolist()):
        rng = np.random.default_rng(int(s))
        for layer, (o, i) in zip(out, layer_shapes):
            layer[p] = rng.uniform(-init_range, init_range, (o, i))
    return out


def split_layers(flat: np.ndarray, layer_shapes) -> list[np.ndarray]:
    """(P, sum(out*in)) -> list of (P, out, in) views."""
    out, start = [], 0
    for o, i in layer_shapes:
        out.append(flat[:, start : start + o * i].reshape(len(flat), o, i))
        start += o * i
    return out


def check_init_range(value) -> float:
    """A positive finite W0 range r (W0 ~ U(-r, r))."""
    try:
        r = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"init_range must be a positive number; got {value!r}") from None
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"init_range must be a positive number; got {value!r}")
    return r
