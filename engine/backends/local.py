"""The default backend: every shard on this machine, one after the other.

One process runs the lanes as threads; past `processes.LANES_PER_PROCESS` lanes (or with
`processes` given, `run.py evolve --processes N`) each shard's individuals are split over worker
processes instead (`engine.backends.processes`), with the same numbers bit for bit.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from engine import config as cfg
from engine.backends.base import Backend, BackendError, check_genomes, combine, shard_ranges
from engine.evaluate import EvalResult, Evaluator, resolve_threads
from engine.normalization import RunningNorm


class LocalBackend(Backend):
    """One `Evaluator` per distinct shard size, kept for the whole run (with the default single
    shard, one `Evaluator` over the population), or one pool of worker processes.

    threads: lanes in all (None: config.threads, 0: every core); processes: worker processes (None:
    `processes.auto_processes(threads)`, 1 on machines of up to LANES_PER_PROCESS cores).
    """

    name = "local"

    def __init__(self, threads: int | None = None, processes: int | None = None):
        if processes is not None and (isinstance(processes, bool) or not isinstance(processes, int) or processes < 1):
            raise BackendError(f"--processes must be a whole number >= 1; got {processes!r}")
        self.threads = threads
        self.processes = processes
        self._evaluators: dict[int, Evaluator] = {}
        self._pool = None

    def start(self, config: cfg.EvolveConfig) -> None:
        from engine.backends import processes as worker_processes

        self.config = config
        self.population = config.strategy.population
        self.ranges = shard_ranges(self.population, config.backend.shards)
        threads = resolve_threads(self.threads if self.threads is not None else config.threads)
        wanted = self.processes or worker_processes.auto_processes(threads)
        # a process needs a block of individuals, in the smallest shard too
        processes = max(1, min(wanted, min(stop - start for start, stop in self.ranges)))
        if processes == 1:
            for size in sorted({stop - start for start, stop in self.ranges}, reverse=True):
                self._evaluators[size] = Evaluator(config, size, threads)
            first = next(iter(self._evaluators.values()))
            self.genome_size, self.obs_dim = first.genome_size, first.obs_dim
            return
        from engine.evolve import probe

        shape = probe(config)
        self.genome_size, self.obs_dim = shape.genome_size, shape.obs_dim
        self._pool = worker_processes.ProcessPool(
            config,
            processes,
            max(threads, processes),
            SimpleNamespace(repeats=config.repeats, obs_dim=shape.obs_dim),
            shard_sizes=[stop - start for start, stop in self.ranges],
        )

    def _shard(self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm, start: int, stop: int):
        if self._pool is not None:
            from engine.backends.processes import WorkerError

            try:
                return self._pool.evaluate(genomes, generation, obs_norm, np.arange(start, stop))
            except WorkerError as error:
                raise BackendError(str(error)) from None
        individuals = None if (start, stop) == (0, self.population) else np.arange(start, stop)
        return self._evaluators[stop - start].evaluate(genomes, generation, obs_norm, individuals=individuals)

    def evaluate(self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm) -> EvalResult:
        genomes = check_genomes(genomes, self.population, self.genome_size)
        parts = [self._shard(genomes[start:stop], generation, obs_norm, start, stop) for start, stop in self.ranges]
        return combine(parts, self.obs_dim)

    def close(self) -> None:
        evaluators, self._evaluators = self._evaluators, {}
        for evaluator in evaluators.values():
            evaluator.close()
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.close()
