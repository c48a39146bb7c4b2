"""Policy kinds: from a PolicyConfig to a population-batched kernels policy, through one registry.

A policy kind is one kernels module (a class with `set_genomes`, `reset`, `step`, `nonfinite`,
`close` and a static `count_parameters`, the formula of its own `genome_size`) plus one
`PolicyKind` entry here; `policy.kind` in a config names the entry. Registered kinds:

    hebbian   kernels.HebbianMLP (HNN / HAN: the ABCD rule evolved per weight), plastic
    static    kernels.StaticMLP (the weights evolved directly, with or without biases)
    gru       kernels.GRUPolicy (recurrence instead of plasticity)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import kernels
from engine.config import PolicyConfig

__all__ = [
    "POLICY_KINDS",
    "PolicyKind",
    "build_policy",
    "genome_size",
    "han_parameter_count",
    "initial_mean",
    "policy_kind",
    "policy_sizes",
    "register_policy_kind",
    "resolved_hidden",
]

#: The HAN's hidden width, whose parameter count the baselines match when policy.hidden = 0.
HAN_HIDDEN = 16


@dataclass(frozen=True)
class PolicyKind:
    """One registered controller family."""

    name: str
    """The value of policy.kind."""
    plastic: bool
    """Its weights change during a rollout (the analyses of weight dynamics apply)."""
    build: Callable[..., Any]
    """(policy, sizes, population, dtype, threads, update_every) -> the kernels policy; sizes are
    (obs_dim, hidden widths..., act_dim) and update_every the resolved tau."""
    count_parameters: Callable[[PolicyConfig, tuple[int, int, int]], int]
    """(policy, sizes) -> genome size: the kernels class's own count_parameters."""
    paper_hidden: Mapping[tuple[int, int], int] = field(default_factory=dict)
    """policy.hidden = 0: the paper's hidden size by (obs_dim, act_dim), where it gives one."""


#: policy.kind -> its PolicyKind; filled by `register_policy_kind`.
POLICY_KINDS: dict[str, PolicyKind] = {}


def register_policy_kind(kind: PolicyKind) -> PolicyKind:
    """Add a kind to the registry (a config may then name it in policy.kind)."""
    if kind.name in POLICY_KINDS and POLICY_KINDS[kind.name] is not kind:
        raise ValueError(f"policy kind {kind.name!r} is already registered")
    POLICY_KINDS[kind.name] = kind
    return kind


def policy_kind(policy: PolicyConfig) -> PolicyKind:
    """The registered kind of a policy config; ValueError naming the registered ones."""
    try:
        return POLICY_KINDS[policy.kind]
    except KeyError:
        raise ValueError(f"policy.kind must be one of {', '.join(POLICY_KINDS)}; got {policy.kind!r}") from None


register_policy_kind(
    PolicyKind(
        name="hebbian",
        plastic=True,
        build=lambda p, sizes, population, dtype, threads, update_every: kernels.HebbianMLP(
            sizes=sizes,
            population=population,
            window=p.window,
            update_every=update_every,
            normalization=p.normalization,
            clip=p.clip,
            rule=p.rule,
            eta=p.eta,
            dtype=dtype,
            threads=threads,
            init_range=p.init_weight_range,
        ),
        count_parameters=lambda p, sizes: kernels.HebbianMLP.count_parameters(sizes, p.rule),
    )
)
register_policy_kind(
    PolicyKind(
        name="static",
        plastic=False,
        build=lambda p, sizes, population, dtype, threads, update_every: kernels.StaticMLP(
            sizes, population, bias=p.bias, dtype=dtype, threads=threads
        ),
        count_parameters=lambda p, sizes: kernels.StaticMLP.count_parameters(sizes, p.bias),
    )
)
register_policy_kind(
    PolicyKind(
        name="gru",
        plastic=False,
        build=lambda p, sizes, population, dtype, threads, update_every: kernels.GRUPolicy(
            *sizes, population, dtype=dtype, threads=threads
        ),
        count_parameters=lambda p, sizes: kernels.GRUPolicy.count_parameters(sizes),
        # the paper's GRU sizes: Swimmer, Hopper, HalfCheetah/Walker2d (782, 1137, 1893 parameters)
        paper_hidden={(8, 2): 12, (11, 3): 14, (17, 6): 17},
    )
)


def han_parameter_count(obs_dim: int, act_dim: int) -> int:
    """Genome size of the paper's HAN (16 hidden units, A, B, C, D and eta per weight)."""
    return kernels.HebbianMLP.count_parameters((obs_dim, HAN_HIDDEN, act_dim), "eta_abcd")


def policy_sizes(policy: PolicyConfig, obs_dim: int, act_dim: int) -> tuple[int, ...]:
    """(obs_dim, hidden widths..., act_dim) of the network policy builds."""
    hidden = policy.hidden if isinstance(policy.hidden, list) else [resolved_hidden(policy, obs_dim, act_dim)]
    return (obs_dim, *hidden, act_dim)


def resolved_hidden(policy: PolicyConfig, obs_dim: int, act_dim: int) -> int:
    """One hidden width: policy.hidden, or for hidden = 0 the paper's size for this kind and task,
    else the size whose genome is nearest the HAN's parameter count (the smaller on a tie)."""
    if isinstance(policy.hidden, list):
        raise ValueError(f"policy.hidden {policy.hidden} is a list of widths: use policy_sizes")
    if policy.hidden > 0:
        return policy.hidden
    kind = policy_kind(policy)
    if (obs_dim, act_dim) in kind.paper_hidden:
        return kind.paper_hidden[(obs_dim, act_dim)]
    target = han_parameter_count(obs_dim, act_dim)
    return min(
        range(1, 4 * target),
        key=lambda h: (abs(kind.count_parameters(policy, (obs_dim, h, act_dim)) - target), h),
    )


def build_policy(
    policy: PolicyConfig,
    obs_dim: int,
    act_dim: int,
    population: int,
    threads: int | None = None,
    dtype: str | None = None,
    update_every: int | None = None,
):
    """The kernels policy of `policy.kind` for `population` individuals."""
    sizes = policy_sizes(policy, obs_dim, act_dim)
    return policy_kind(policy).build(
        policy, sizes, population, dtype or policy.dtype, threads, update_every or policy.update_every
    )


def genome_size(policy: PolicyConfig, obs_dim: int, act_dim: int) -> int:
    """The genome size the built policy will have (its kernels class's count), without building it."""
    return policy_kind(policy).count_parameters(policy, policy_sizes(policy, obs_dim, act_dim))


def initial_mean(size: int, init_range: float, rng: np.random.Generator) -> np.ndarray:
    """The strategy's starting point: U(-r, r) (Hebbian coefficients: r = 1, as in the paper)."""
    return rng.uniform(-init_range, init_range, size)
