"""What every backend shares: the interface, the shard layout and how shard results are combined.

A backend evaluates a whole population per generation. The population is split into
`config.backend.shards` contiguous shards (sizes differ by at most 1); each shard is one batched
`Evaluator.evaluate` call, seeded per individual, so its numbers do not depend on where it runs.
The shard results are concatenated in index order and their observation statistics merged with
Chan's formula in shard order. The merged statistics do depend on the shard layout (floating-point
addition is not associative), which is why the layout is part of the config and not of the
backend: the same config gives the same numbers on any backend and any number of workers.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from engine import config as cfg
from engine.evaluate import EvalResult
from engine.normalization import RunningNorm


class BackendError(RuntimeError):
    """A backend that cannot start or go on (one-line message for the command line)."""


class NoWorkersLeft(BackendError):
    """Every worker died; the generation in progress cannot be finished."""


def shard_ranges(population: int, shards: int) -> list[tuple[int, int]]:
    """Contiguous (start, stop) ranges covering range(population); the first ones are 1 larger."""
    if not 1 <= shards <= population:
        raise ValueError(f"shards must be in 1..{population}; got {shards}")
    base, extra = divmod(population, shards)
    ranges, start = [], 0
    for index in range(shards):
        stop = start + base + (1 if index < extra else 0)
        ranges.append((start, stop))
        start = stop
    return ranges


def combine(parts: list[EvalResult], obs_dim: int) -> EvalResult:
    """Shard results in index order -> the population's result; a single shard is returned as is."""
    if len(parts) == 1:
        return parts[0]
    merged = RunningNorm(obs_dim)
    for part in parts:  # shard order: deterministic
        merged.merge(*part.obs_delta)
    state = merged.state_dict()
    return EvalResult(
        returns=np.concatenate([p.returns for p in parts]),
        fitness=np.concatenate([p.fitness for p in parts]),
        nonfinite=np.concatenate([p.nonfinite for p in parts]),
        obs_delta=(int(state["count"]), state["mean"], state["m2"]),
        env_steps=int(sum(p.env_steps for p in parts)),
    )


class Backend(ABC):
    """Evaluates populations for the evolution loop: `start(config)`, `evaluate(...)` per
    generation, `close()`. After `start`, `genome_size` and `obs_dim` are set."""

    name = "backend"
    genome_size: int
    obs_dim: int

    @abstractmethod
    def start(self, config: cfg.EvolveConfig) -> None:
        """Build the evaluators for the run's config (the one `evolve` resolved, resume included)."""

    @abstractmethod
    def evaluate(self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm) -> EvalResult:
        """Roll out the whole population `genomes` (P, d) with `obs_norm` frozen."""

    @abstractmethod
    def close(self) -> None:
        """Release pools, kernels and workers; safe to call twice."""


def check_genomes(genomes: np.ndarray, population: int, genome_size: int) -> np.ndarray:
    genomes = np.asarray(genomes, np.float64)
    if genomes.shape != (population, genome_size):
        raise ValueError(f"genomes must have shape ({population}, {genome_size}); got {genomes.shape}")
    return genomes
