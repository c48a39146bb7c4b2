"""The throughput benchmark's settings and defaults."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: The checkout (run.py lives there): the start-up timing runs `python run.py evolve` in it.
ROOT = Path(__file__).resolve().parents[2]
DEFAULT_TASK = "HalfCheetah-v5"
DEFAULT_POPULATIONS = (128, 512, 2048, 8192)
DEFAULT_THREADS = (1, 2)
DEFAULT_STEPS = 100
DEFAULT_SLOW_STEPS = 20
DEFAULT_REPEATS = 3
DEFAULT_SLOW_MAX_POPULATION = 512
ACTION_BATCHES = 16  # distinct random action batches cycled through by (a), drawn before timing
CONDITION = "E"
MEMORY_PROBE_STEPS = 20
RSS_METHOD = (
    "peak resident set: VmHWM of /proc/self/status for the fresh per-P processes (ru_maxrss would "
    "count the forked parent's pages), resource.getrusage(RUSAGE_SELF).ru_maxrss for this process"
)


@dataclass
class Settings:
    task: str = DEFAULT_TASK
    populations: tuple[int, ...] = DEFAULT_POPULATIONS
    threads: tuple[int, ...] = DEFAULT_THREADS
    steps: int = DEFAULT_STEPS
    """Steps per rollout of (a) and (b)."""
    slow_steps: int = DEFAULT_SLOW_STEPS
    """Steps per rollout of (c) and (d)."""
    repeats: int = DEFAULT_REPEATS
    slow_max_population: int = DEFAULT_SLOW_MAX_POPULATION
    """(c) and (d) run only for P up to this, unless force_slow."""
    force_slow: bool = False
    memory: bool = True
    """Measure each P's peak memory in a fresh process."""
    startup: bool = True
    """Measure the start-up time of `run.py evolve`."""
    seed: int = 0
    genomes_from: str | None = None
    """A run folder: (b) evaluates its latest population with its observation statistics (evolved
    controllers, whose trajectories cost what a real run's do) instead of U(-1, 1) genomes."""
