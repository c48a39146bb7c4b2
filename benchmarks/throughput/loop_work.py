"""The evolution loop's own work per generation, everything but the rollouts: ask, tell, the
observation statistics' merge, the best genome's checkpoint when it improves, the latest
checkpoint (written atomically, fsync included), the log row and the whole log's rewrite.

It runs the real loop (`engine.evolve._loop`) into a temporary run folder with an evaluator that
returns a generation's result at once (fitness drawn afresh, rising now and then so that best.npz
is written as often as in a run that improves), so what is timed is the loop itself. Measured at
the start of a run and with a log of `LATE_ROWS` rows (the log is rewritten whole every generation,
so its cost grows with the run).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from .ways import engine_config

LATE_ROWS = 1000
GENERATIONS = 8


class _InstantEvaluator:
    """What `_loop` needs of an evaluator, answering with prepared numbers."""

    def __init__(self, population: int, genome_size: int, obs_dim: int, env_steps: int, seed: int):
        self.genome_size, self.obs_dim, self.env_steps = genome_size, obs_dim, env_steps
        self.rng = np.random.default_rng([seed, 0x100])
        self.population = population
        self.level = 0.0

    def evaluate(self, genomes, generation, obs_norm):
        from engine.evaluate import EvalResult

        self.level += 1.0  # a run that improves: a new best (and best.npz) most generations
        fitness = self.level + self.rng.normal(0.0, 1.0, self.population)
        n = self.env_steps
        return EvalResult(
            returns=fitness[:, None].copy(),
            fitness=fitness,
            nonfinite=np.zeros(self.population, bool),
            obs_delta=(n, self.rng.normal(size=self.obs_dim), np.abs(self.rng.normal(size=self.obs_dim)) * n),
            env_steps=n,
        )


def measure(task: str, population: int, genome_size: int, obs_dim: int, steps: int, seed: int = 0) -> dict:
    """Median seconds per generation of the loop's own work, early and late in a run: the time
    between consecutive generations' ends, the evaluation taking no time."""
    import dataclasses

    from engine import evolve
    from engine import resume as resume_run

    config = engine_config(task, population, 1, steps, seed)
    template = {
        "generation": 0,
        "best": 1.0,
        "mean": 0.5,
        "median": 0.5,
        "worst": 0.0,
        "best_so_far": 1.0,
        "sigma_mean": 0.1,
        "diverged": 0,
        "env_steps": population * steps,
        "wall_s": 1.0,
        "env_steps_per_s": 1.0,
        "eta_s": 1.0,
    }
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, rows in (("first", 0), ("late", LATE_ROWS)):
            folder = Path(tmp) / label
            (folder / "checkpoints").mkdir(parents=True)
            evaluator = _InstantEvaluator(population, genome_size, obs_dim, population * steps, seed)
            strategy = evolve._make_strategy(config, genome_size)
            start = resume_run.Start(generation=rows, log=[dict(template, generation=g + 1) for g in range(rows)])
            ends: list[float] = []

            def generation_ended(_progress, ends=ends) -> None:
                ends.append(time.perf_counter())

            run_config = dataclasses.replace(config, generations=rows + GENERATIONS + 1)
            evolve._loop(run_config, folder, evaluator, strategy, start, generation_ended, None)
            out[label] = statistics.median(np.diff(ends))
    return {"seconds_first": out["first"], "seconds_late": out["late"], "late_rows": LATE_ROWS}
