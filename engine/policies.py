"""From a PolicyConfig to a population-batched kernels policy, and the genomes' initial mean."""

from __future__ import annotations

import numpy as np

import kernels
from engine.config import PolicyConfig

# The paper's GRU sizes by (obs_dim, act_dim): Swimmer, Hopper, HalfCheetah/Walker2d.
PAPER_GRU_HIDDEN = {(8, 2): 12, (11, 3): 14, (17, 6): 17}
HAN_HIDDEN = 16


def han_parameter_count(obs_dim: int, act_dim: int) -> int:
    return 5 * (obs_dim * HAN_HIDDEN + HAN_HIDDEN * act_dim)


def resolved_hidden(policy: PolicyConfig, obs_dim: int, act_dim: int) -> int:
    """policy.hidden, or for hidden = 0 the size that matches the HAN's parameter count."""
    if policy.hidden > 0:
        return policy.hidden
    target = han_parameter_count(obs_dim, act_dim)
    if policy.kind == "gru":
        if (obs_dim, act_dim) in PAPER_GRU_HIDDEN:
            return PAPER_GRU_HIDDEN[(obs_dim, act_dim)]
        count = lambda h: 3 * h * obs_dim + 3 * h * h + 3 * h + act_dim * h + act_dim  # noqa: E731
    elif policy.bias:
        count = lambda h: (obs_dim + 1) * h + (h + 1) * act_dim  # noqa: E731
    else:
        count = lambda h: obs_dim * h + h * act_dim  # noqa: E731
    return min(range(1, 4 * target), key=lambda h: (abs(count(h) - target), h))


def build_policy(
    policy: PolicyConfig,
    obs_dim: int,
    act_dim: int,
    population: int,
    threads: int | None = None,
    dtype: str | None = None,
    update_every: int | None = None,
):
    """A kernels policy for `population` individuals (HebbianMLP, StaticMLP or GRUPolicy)."""
    hidden = resolved_hidden(policy, obs_dim, act_dim)
    dtype = dtype or policy.dtype
    if policy.kind == "hebbian":
        return kernels.HebbianMLP(
            sizes=(obs_dim, hidden, act_dim),
            population=population,
            window=policy.window,
            update_every=update_every or policy.update_every,
            normalization=policy.normalization,
            clip=policy.clip,
            rule=policy.rule,
            eta=policy.eta,
            dtype=dtype,
            threads=threads,
            init_range=policy.init_weight_range,
        )
    if policy.kind == "static":
        return kernels.StaticMLP((obs_dim, hidden, act_dim), population, bias=policy.bias, dtype=dtype, threads=threads)
    return kernels.GRUPolicy(obs_dim, hidden, act_dim, population, dtype=dtype, threads=threads)


def genome_size(policy: PolicyConfig, obs_dim: int, act_dim: int) -> int:
    hidden = resolved_hidden(policy, obs_dim, act_dim)
    sizes = [obs_dim, hidden, act_dim]
    if policy.kind == "hebbian":
        per_weight = 5 if policy.rule == "eta_abcd" else 4
        return per_weight * (sizes[0] * sizes[1] + sizes[1] * sizes[2])
    if policy.kind == "static":
        extra = hidden + act_dim if policy.bias else 0
        return sizes[0] * sizes[1] + sizes[1] * sizes[2] + extra
    return 3 * hidden * obs_dim + 3 * hidden * hidden + 3 * hidden + act_dim * hidden + act_dim


def initial_mean(size: int, init_range: float, rng: np.random.Generator) -> np.ndarray:
    """The strategy's starting point: U(-r, r) (Hebbian coefficients: r = 1, as in the paper)."""
    return rng.uniform(-init_range, init_range, size)
