"""The default backend: every shard in this process, one after the other."""

from __future__ import annotations

import numpy as np

from engine import config as cfg
from engine.backends.base import Backend, check_genomes, combine, shard_ranges
from engine.evaluate import EvalResult, Evaluator
from engine.normalization import RunningNorm


class LocalBackend(Backend):
    """One `Evaluator` per distinct shard size, kept for the whole run. With the default single
    shard this is exactly one `Evaluator` over the population."""

    name = "local"

    def __init__(self, threads: int | None = None):
        self.threads = threads
        self._evaluators: dict[int, Evaluator] = {}

    def start(self, config: cfg.EvolveConfig) -> None:
        self.config = config
        self.population = config.strategy.population
        self.ranges = shard_ranges(self.population, config.backend.shards)
        for size in sorted({stop - start for start, stop in self.ranges}, reverse=True):
            self._evaluators[size] = Evaluator(config, size, self.threads)
        first = next(iter(self._evaluators.values()))
        self.genome_size, self.obs_dim = first.genome_size, first.obs_dim

    def evaluate(self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm) -> EvalResult:
        genomes = check_genomes(genomes, self.population, self.genome_size)
        if len(self.ranges) == 1:
            return self._evaluators[self.population].evaluate(genomes, generation, obs_norm)
        parts = [
            self._evaluators[stop - start].evaluate(
                genomes[start:stop], generation, obs_norm, individuals=np.arange(start, stop)
            )
            for start, stop in self.ranges
        ]
        return combine(parts, self.obs_dim)

    def close(self) -> None:
        evaluators, self._evaluators = self._evaluators, {}
        for evaluator in evaluators.values():
            evaluator.close()
