"""The evolution loop: ask, evaluate, tell, merge observation statistics, log, checkpoint."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import config as cfg
from engine import runs, strategies
from engine.backends import Backend, LocalBackend
from engine.checkpoint import flatten_state, load_checkpoint, save_checkpoint, unflatten_state
from engine.files import write_json
from engine.normalization import RunningNorm
from engine.policies import initial_mean
from engine.provenance import provenance

TIMING_FIELDS = ("wall_s", "env_steps_per_s", "eta_s")


class RunFolderError(ValueError):
    """A run folder that cannot be started or resumed as asked (one-line message)."""


@dataclass
class Progress:
    generation: int
    generations: int
    row: dict


def _finite_stats(fitness: np.ndarray) -> dict:
    finite = fitness[np.isfinite(fitness)]
    if len(finite) == 0:
        return {"best_fitness": None, "mean_fitness": None, "median_fitness": None}
    return {
        "best_fitness": float(finite.max()),
        "mean_fitness": float(finite.mean()),
        "median_fitness": float(np.median(finite)),
    }


def check_run_folder(out: Path, resume: bool) -> None:
    """RunFolderError if `out` cannot take a new run (it holds one) or cannot be resumed (it holds none)."""
    config_path = Path(out) / "config.json"
    if resume and not config_path.exists():
        raise RunFolderError(f"--resume: {out} is not a run folder (no config.json)")
    if not resume and config_path.exists():
        raise RunFolderError(f"--out {out} already holds a run; pass --resume to continue it or choose another --out")


def prepare_run_dir(out: Path, config: cfg.EvolveConfig, resume: bool) -> cfg.EvolveConfig:
    """Create the folder (or check it for --resume) and return the config the run will use."""
    out = Path(out)
    config_path = out / "config.json"
    check_run_folder(out, resume)
    if resume:
        stored = runs.read_config(out)
        # Only the length of a run may change on resume (longer or shorter; a run already past
        # the new length just finishes); everything else is the stored config.
        return dataclasses.replace(stored, generations=config.generations)
    out.mkdir(parents=True, exist_ok=True)
    write_json(config_path, runs.config_json(config, provenance(config.threads)))
    return config


def evolve(
    config: cfg.EvolveConfig,
    out: Path,
    resume: bool = False,
    on_generation: Callable[[Progress], None] | None = None,
    stop_after: int | None = None,
    backend: Backend | None = None,
) -> dict:
    """Run (or resume) an evolution into `out`; returns the summary. `stop_after` ends the call
    after that many generations of this call (for tests and benchmarks). `backend` (default: a
    `LocalBackend`) evaluates the generations; it is started with the run's config and closed."""
    out = Path(out)
    config = prepare_run_dir(out, config, resume)
    if resume and config.generations != runs.read_config(out).generations:
        write_json(out / "config.json", runs.config_json(config, runs.stored_provenance(out)))
    evaluator = backend if backend is not None else LocalBackend()
    try:
        evaluator.start(config)
        return _loop(config, out, evaluator, on_generation, stop_after)
    finally:
        evaluator.close()


def _make_strategy(config: cfg.EvolveConfig, genome_size: int) -> strategies.Strategy:
    rng = np.random.default_rng([config.seed, 0x5EED])
    mean = initial_mean(genome_size, config.strategy.init_range, rng)
    return strategies.make(
        config.strategy.name,
        num_dims=genome_size,
        population_size=config.strategy.population,
        seed=config.seed,
        init_mean=mean,
        **config.strategy.params,
    )


def _loop(config, out, evaluator, on_generation, stop_after) -> dict:
    strategy = _make_strategy(config, evaluator.genome_size)
    obs_norm = RunningNorm(evaluator.obs_dim)
    log = []
    start_generation, best_fitness, best_genome = 0, -np.inf, None
    env_steps_total, wall_total = 0, 0.0
    if runs.checkpoint_exists(out / runs.LATEST):
        arrays, meta = load_checkpoint(out / runs.LATEST)
        strategy.load_state_dict(unflatten_state("strategy", arrays, meta["scalars"]))
        obs_norm = runs.obs_norm_from(arrays, evaluator.obs_dim)
        start_generation = int(meta["generation"])
        best_fitness, best_genome = float(meta["best_fitness"]), arrays["best_genome"]
        env_steps_total, wall_total = int(meta["env_steps_total"]), float(meta["wall_total"])
        # A kill between the log write and the checkpoint leaves one extra line: drop it, it is redone.
        log = runs.read_log(out)[:start_generation]
        runs.write_log(out, log)

    done_this_call = 0
    for generation in range(start_generation, config.generations):
        if stop_after is not None and done_this_call >= stop_after:
            break
        started = time.perf_counter()
        solutions = strategy.ask()
        result = evaluator.evaluate(solutions, generation, obs_norm)
        strategy.tell(solutions, result.fitness)
        if config.obs_norm:
            obs_norm.merge(*result.obs_delta)
        finite = np.isfinite(result.fitness)
        if finite.any():
            champion = int(np.argmax(np.where(finite, result.fitness, -np.inf)))
            if result.fitness[champion] > best_fitness:
                best_fitness, best_genome = float(result.fitness[champion]), solutions[champion].copy()
                save_checkpoint(
                    out / runs.BEST,
                    {"genome": best_genome, **runs.obs_norm_arrays(obs_norm)},
                    {"fitness": best_fitness, "generation": generation + 1},
                )
        wall = time.perf_counter() - started
        env_steps_total += result.env_steps
        wall_total += wall
        remaining = config.generations - generation - 1
        row = {
            "generation": generation + 1,
            **_finite_stats(result.fitness),
            "best_so_far": best_fitness if np.isfinite(best_fitness) else None,
            "sigma_mean": float(strategy.sigma_mean),
            "diverged": int((~finite).sum()),
            "env_steps": int(result.env_steps),
            "wall_s": round(wall, 3),
            "env_steps_per_s": round(result.env_steps / max(wall, 1e-9), 1),
            "eta_s": round(wall_total / (generation + 1) * remaining, 1),
        }
        if config.eval_every and (generation + 1) % config.eval_every == 0 and best_genome is not None:
            row.update(held_out_evaluation(config, best_genome, obs_norm))
        log.append(row)
        runs.write_log(out, log)
        _save_latest(
            out,
            strategy,
            obs_norm,
            solutions,
            result.fitness,
            generation + 1,
            best_fitness,
            best_genome,
            env_steps_total,
            wall_total,
        )
        done_this_call += 1
        if on_generation is not None:
            on_generation(Progress(generation + 1, config.generations, row))

    summary = {
        "generations": len(log),
        "best_fitness": best_fitness if np.isfinite(best_fitness) else None,
        "env_steps": env_steps_total,
        "wall_s": round(wall_total, 2),
        "finished": len(log) >= config.generations,
        "task": config.task.id,
        "condition": config.condition,
        "genome_size": evaluator.genome_size,
    }
    summary["provenance"] = provenance(config.threads)
    write_json(out / "summary.json", summary)
    return summary


#: First environment seed of the held-out evaluations: training's seeds are 32-bit SeedSequence words,
#: so seeds from 2**32 on are never one of them.
HELD_OUT_SEED = 2**32


def held_out_evaluation(config: cfg.EvolveConfig, genome: np.ndarray, obs_norm: RunningNorm) -> dict:
    """The genome's mean and std return over config.eval_rollouts fresh rollouts (deployment: the
    run's task, steps, episode mode and frozen observation statistics)."""
    from engine.deploy import deploy

    seeds = HELD_OUT_SEED + np.arange(config.eval_rollouts)
    traj = deploy(
        config.task.id,
        config.task.kwargs,
        config.policy,
        genome,
        obs_norm.copy() if config.obs_norm else None,
        config.task.steps,
        seeds,
        action_clip=config.task.action_clip,
        record=("rewards",),
        obs_clip=config.obs_clip or None,
        episode=config.task.episode,
        threads=1,
    )
    returns = traj.returns()
    return {"eval_return_mean": float(returns.mean()), "eval_return_std": float(returns.std())}


def _save_latest(
    out, strategy, obs_norm, solutions, fitness, generation, best_fitness, best_genome, env_steps_total, wall_total
) -> None:
    arrays, scalars = flatten_state("strategy", strategy.state_dict())
    arrays.update(runs.obs_norm_arrays(obs_norm))
    arrays.update(
        population=solutions,
        fitness=fitness,
        best_genome=best_genome if best_genome is not None else np.zeros(solutions.shape[1]),
    )
    save_checkpoint(
        out / runs.LATEST,
        arrays,
        {
            "generation": generation,
            "best_fitness": best_fitness,
            "scalars": scalars,
            "env_steps_total": env_steps_total,
            "wall_total": wall_total,
        },
    )


def comparable_log(rows: list[dict]) -> list[dict]:
    """The log without its timing fields: identical across reruns of the same config and seed."""
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in rows]
