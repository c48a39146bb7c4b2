"""What a run would allocate, checked against this machine before anything is built.

A population of 10 million, a hidden layer of 100,000 units or a window of a billion steps pass
every type check but would hang the machine or die inside an allocator minutes later. `check_run`
estimates the memory of the run's largest parts and refuses (one line, saying how much and why)
a run that would need more than `MEMORY_SHARE` of this machine's memory, or a thread count far
beyond its cores.

The per-simulation costs are measured resident memory, rounded up, of 1,000 simulations after a few
steps (MuJoCo 4.1, this project's tasks, a pool built and stepped once before, so that numba's and
MuJoCo's one-off memory is left out): the Python-thread path (`DataSimulations`: a state row each
and one MjData per thread, e.g. Ant-v5 with contact forces) 8.5 KiB, 2026-12-24 (~485 KiB when
each simulation had an MjData of its own); the native batch path 4.9 (Swimmer) to 7.2 KiB (Go1).
The policy's and the strategy's parts are counted from their array shapes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from engine import config as cfg

#: Refuse a run whose estimate exceeds this share of the machine's physical memory.
MEMORY_SHARE = 0.8
#: Resident bytes per simulation, by simulation path (see the module docstring).
SIMULATION_BYTES = {"data": 16 * 1024, "batch": 8 * 1024}
#: Threads beyond this many per core only add switching; more is surely a typo.
THREADS_PER_CORE = 8
#: Taichi indexes a field with 32-bit integers.
FIELD_ELEMENTS_LIMIT = 2**31 - 1


class SizeError(ValueError):
    """A deployment too large for this machine (one-line message)."""


@dataclass(frozen=True)
class RunShape:
    """What a one-simulation probe of the task says about the run."""

    obs_dim: int
    act_dim: int
    sizes: tuple[int, ...]
    """(obs_dim, hidden widths..., act_dim) of the policy."""
    genome_size: int
    simulation_path: str
    """"batch" (native threads) or "data" (`DataSimulations`, Python threads)."""


def physical_memory() -> int | None:
    """Bytes of physical memory, None where the platform does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def estimate_bytes(config: cfg.EvolveConfig, shape: RunShape) -> dict[str, int]:
    """The run's largest allocations by part, in bytes (an estimate, within a factor of ~2)."""
    sims = config.strategy.population * config.repeats
    real = 8 if config.policy.dtype == "float64" else 4
    units = sum(shape.sizes)
    weights = sum(a * b for a, b in zip(shape.sizes[:-1], shape.sizes[1:]))
    policy = sims * (
        8 * shape.genome_size  # the genomes handed to the kernels (float64)
        + real * (shape.genome_size + weights + units * (config.policy.window + 3))  # coefficients, W, activity
    )
    # the strategy: ask's samples, their copies through tell and the log of the last generation
    strategy = 4 * 8 * config.strategy.population * shape.genome_size
    if config.strategy.name == "cma-es" and shape.genome_size <= 1000:  # full covariance below that
        strategy += 4 * 8 * shape.genome_size**2
    buffers = sims * 8 * (6 * shape.obs_dim + 2 * shape.act_dim + 8)  # observation statistics, rollout arrays
    return {
        "simulations": sims * SIMULATION_BYTES[shape.simulation_path],
        "policy": policy,
        "strategy": strategy,
        "buffers": buffers,
    }


def largest_field(config: cfg.EvolveConfig, shape: RunShape) -> int:
    """Elements of the policy's largest Taichi field (its coefficients or its activity history)."""
    sims = config.strategy.population * config.repeats
    units = sum(shape.sizes)
    return max(sims * shape.genome_size, sims * config.policy.window * units)


def check_run(config: cfg.EvolveConfig, shape: RunShape, memory: int | None = None) -> None:
    """ConfigError (one line) for a run this machine cannot hold."""
    cores = os.cpu_count() or 1
    if config.threads > THREADS_PER_CORE * max(cores, 2):
        raise cfg.ConfigError(
            f"threads must be <= {THREADS_PER_CORE * max(cores, 2)} on this machine ({cores} cores; 0: all of them); "
            f"got {config.threads}"
        )
    elements = largest_field(config, shape)
    if elements > FIELD_ELEMENTS_LIMIT:
        raise cfg.ConfigError(
            f"strategy.population x repeats x the policy's size is too large: a field of {elements:,} values "
            f"exceeds Taichi's limit of {FIELD_ELEMENTS_LIMIT:,}; use a smaller population, repeats, "
            "policy.hidden or policy.window"
        )
    memory = physical_memory() if memory is None else memory
    if memory is None:
        return
    parts = estimate_bytes(config, shape)
    total = sum(parts.values())
    if total > MEMORY_SHARE * memory:
        largest = max(parts, key=parts.get)
        raise cfg.ConfigError(
            f"the run would need about {_gib(total)} GiB ({largest} {_gib(parts[largest])} GiB for "
            f"{config.strategy.population} x {config.repeats} simulations, genome {shape.genome_size:,}, "
            f"window {config.policy.window}), over {MEMORY_SHARE:.0%} of this machine's {_gib(memory)} GiB; "
            "use a smaller strategy.population, repeats, policy.hidden or policy.window"
        )


def _gib(count: int | float) -> str:
    return f"{count / 2**30:.1f}"


def check_deployment(rollouts: int, steps: int, values_per_step: int, memory: int | None = None) -> None:
    """SizeError (one line) for a deployment whose simulations and recordings (`values_per_step`
    8-byte values per rollout and step) would not fit this machine."""
    memory = physical_memory() if memory is None else memory
    if memory is None:
        return
    total = rollouts * (SIMULATION_BYTES["batch"] + (steps + 1) * values_per_step * 8)
    if total > MEMORY_SHARE * memory:
        raise SizeError(
            f"{rollouts:,} rollouts of {steps:,} steps would record about {_gib(total)} GiB, over "
            f"{MEMORY_SHARE:.0%} of this machine's {_gib(memory)} GiB; use fewer rollouts or a shorter time"
        )
