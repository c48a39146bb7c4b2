"""The evolution loop: ask, evaluate, tell, merge observation statistics, log, checkpoint."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import config as cfg
from engine import resume as resume_run
from engine import runs, sizing, strategies
from engine.backends import Backend, LocalBackend
from engine.checkpoint import flatten_state, save_checkpoint
from engine.files import write_json
from engine.normalization import RunningNorm
from engine.policies import genome_size, initial_mean, policy_sizes
from engine.provenance import provenance

TIMING_FIELDS = ("wall_s", "env_steps_per_s", "eta_s")


RunFolderError = runs.RunFolderError  # where callers import it from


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
    out = Path(out)
    config_path = out / "config.json"
    too_long = [part for part in out.parts if len(os.fsencode(part)) > 255]
    if too_long or len(os.fsencode(str(out.absolute()))) > 4000:
        what = f"the name {too_long[0][:40]}... is longer than 255 bytes" if too_long else "the path is too long"
        raise RunFolderError(f"--out {str(out)[:80]}...: {what}")
    for folder in (out, *out.parents):
        if folder.exists():
            if not folder.is_dir():
                raise RunFolderError(f"--out {out}: {folder} is a file, not a folder")
            break
    if resume and not config_path.exists():
        raise RunFolderError(f"--resume: {out} is not a run folder (no config.json)")
    if not resume and config_path.exists():
        raise RunFolderError(f"--out {out} already holds a run; pass --resume to continue it or choose another --out")


def user_strategy_refusal(out: Path, name: str) -> str:
    return (
        f"{out} names the user strategy {name!r}: resuming imports and runs that code, so name it yourself: "
        f"python run.py evolve --out {out} --resume --strategy {name}"
    )


def resume_command(out: Path, config: cfg.EvolveConfig | None = None) -> str:
    """The command line that continues the run in `out`."""
    strategy = ""
    if config is not None and cfg.is_user_strategy(config.strategy.name):
        strategy = f" --strategy {config.strategy.name}"
    return f"python run.py evolve --out {out} --resume{strategy}"


def probe(config: cfg.EvolveConfig) -> sizing.RunShape:
    """The run's observation, action and genome sizes, from a one-simulation pool of its task
    (ConfigError for task keywords the task refuses)."""
    import envs
    from envs.simulators import BatchSimulations

    try:
        pool = envs.make_pool(config.task.id, 1, threads=1, **config.task.kwargs)
    except (ValueError, TypeError) as error:
        raise cfg.ConfigError(f"task.kwargs: {str(error).splitlines()[0] if str(error) else error!r}") from None
    except OSError as error:  # a model file named by a keyword (xml_file) that cannot be read
        raise cfg.ConfigError(f"task.kwargs: cannot read {error.filename or 'the model'}: {error.strerror}") from None
    try:
        obs_dim, act_dim = pool.obs_dim, pool.act_dim
        path = "batch" if isinstance(pool.sims, BatchSimulations) else "data"
    finally:
        pool.close()
    return sizing.RunShape(
        obs_dim=obs_dim,
        act_dim=act_dim,
        sizes=tuple(policy_sizes(config.policy, obs_dim, act_dim)),
        genome_size=genome_size(config.policy, obs_dim, act_dim),
        simulation_path=path,
    )


def check_runnable(config: cfg.EvolveConfig) -> sizing.RunShape:
    """The run's shape; ConfigError (one line) when its task refuses the config or this machine
    cannot hold it (engine.sizing)."""
    shape = probe(config)
    sizing.check_run(config, shape)
    return shape


def prepare_run_dir(out: Path, config: cfg.EvolveConfig, resume: bool) -> cfg.EvolveConfig:
    """Check the folder (`check_run_folder`) and return the config the run will use: the given
    one, or on resume the stored one with the given length. Writes nothing."""
    out = Path(out)
    check_run_folder(out, resume)
    if not resume:
        return config
    stored = runs.read_config(out)
    if cfg.is_user_strategy(stored.strategy.name) and stored.strategy.name != config.strategy.name:
        raise RunFolderError(user_strategy_refusal(out, stored.strategy.name))
    # Only the length of a run may change on resume (longer or shorter; a run already past
    # the new length just finishes); everything else is the stored config.
    return cfg.validate(dataclasses.replace(stored, generations=config.generations))


def evolve(
    config: cfg.EvolveConfig,
    out: Path,
    resume: bool = False,
    on_generation: Callable[[Progress], None] | None = None,
    stop_after: int | None = None,
    backend: Backend | None = None,
    on_note: Callable[[str], None] | None = None,
) -> dict:
    """Run (or resume) an evolution into `out`; returns the summary. `stop_after` ends the call
    after that many generations of this call (for tests and benchmarks). `backend` (default: a
    `LocalBackend`) evaluates the generations; it is started with the run's config and closed.
    `on_note` hears what a resume repaired (a cut-short log line, a rebuilt best.npz).

    Everything is checked before anything is written: the config, that this machine can hold the
    run, and on resume that config, checkpoint and log agree (`RunFolderError` otherwise). One
    process at a time runs in a folder (`runs.RunLock`). A new run that fails or is interrupted
    before its first checkpoint leaves no folder behind."""
    out = Path(out)
    notes = on_note or (lambda text: None)
    config = prepare_run_dir(out, config, resume)
    shape = check_runnable(config)
    created = None if resume else _create_folder(out)
    lock, locked = runs.RunLock(out), False
    try:
        lock.acquire()
        locked = True
        check_run_folder(out, resume)  # again, under the lock: another process may have started here
        strategy = _make_strategy(config, shape.genome_size)
        start = resume_run.restore(out, config, shape, strategy, notes) if resume else resume_run.Start()
        # Checked: from here on the folder is written.
        if resume:
            start.apply_repairs(out)
            if config.generations != runs.read_config(out).generations:
                write_json(out / "config.json", runs.config_json(config, runs.stored_provenance(out)))
        else:
            write_json(out / "config.json", runs.config_json(config, provenance(config.threads)))
        evaluator = backend if backend is not None else LocalBackend()
        try:
            evaluator.start(config)
            if evaluator.genome_size != shape.genome_size or evaluator.obs_dim != shape.obs_dim:
                raise RuntimeError("the evaluator's policy differs from the probed one")
            return _loop(config, out, evaluator, strategy, start, on_generation, stop_after)
        finally:
            evaluator.close()
    except BaseException:
        lock.release()
        if locked and not resume and not runs.checkpoint_exists(out / runs.LATEST):
            _discard(out, created)
        raise
    finally:
        lock.release()


def _create_folder(out: Path) -> Path | None:
    """Make `out` (and missing parents); the top-most folder this made, None if `out` existed."""
    missing = [folder for folder in (out, *out.parents) if not folder.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError:
        for folder in missing:  # innermost first: leave no half-made path behind
            try:
                folder.rmdir()
            except OSError:
                pass
        raise
    return missing[-1] if missing else None


def _discard(out: Path, created: Path | None) -> None:
    """Remove what a new run that never got a checkpoint wrote, so the same command can run again:
    the folders it made, or (in a folder that was there before) its files."""
    import shutil

    if created is not None:
        shutil.rmtree(created, ignore_errors=True)
        return
    for name in ("config.json", "log.jsonl", "summary.json", runs.LOCK):
        try:
            (out / name).unlink(missing_ok=True)
        except OSError:
            pass
    shutil.rmtree(out / "checkpoints", ignore_errors=True)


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


def _loop(config, out, evaluator, strategy, start: resume_run.Start, on_generation, stop_after) -> dict:
    obs_norm = start.obs_norm if start.obs_norm is not None else RunningNorm(evaluator.obs_dim)
    log = start.log
    start_generation, best_fitness, best_genome = start.generation, start.best_fitness, start.best_genome
    best_arrays, best_generation = start.best_arrays, start.best_generation
    env_steps_total, wall_total = start.env_steps_total, start.wall_total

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
                best_arrays, best_generation = {"genome": best_genome, **runs.obs_norm_arrays(obs_norm)}, generation + 1
                save_checkpoint(out / runs.BEST, best_arrays, {"fitness": best_fitness, "generation": best_generation})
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
            config,
            strategy,
            obs_norm,
            solutions,
            result.fitness,
            generation + 1,
            best_fitness,
            best_arrays,
            best_generation,
            env_steps_total,
            wall_total,
            row,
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
    out,
    config,
    strategy,
    obs_norm,
    solutions,
    fitness,
    generation,
    best_fitness,
    best_arrays,
    best_generation,
    env_steps_total,
    wall_total,
    last_row,
) -> None:
    """The resume point. It also keeps what best.npz holds (under best/, so that a lost best.npz is
    rebuilt exactly), the config it was made with (so that an edited config.json is noticed) and
    its generation's log row (so that a log cut short at that row is mended)."""
    arrays, scalars = flatten_state("strategy", strategy.state_dict())
    arrays.update(runs.obs_norm_arrays(obs_norm))
    arrays.update(
        population=solutions,
        fitness=fitness,
        best_genome=best_arrays["genome"] if best_arrays is not None else np.zeros(solutions.shape[1]),
    )
    if best_arrays is not None:
        arrays.update({f"best/{key}": value for key, value in best_arrays.items()})
    save_checkpoint(
        out / runs.LATEST,
        arrays,
        {
            "generation": generation,
            "best_fitness": best_fitness,
            "best_generation": best_generation,
            "scalars": scalars,
            "env_steps_total": env_steps_total,
            "wall_total": wall_total,
            "config": resume_run.stored_settings(config),
            "last_row": last_row,
        },
    )


def comparable_log(rows: list[dict]) -> list[dict]:
    """The log without its timing fields: identical across reruns of the same config and seed."""
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in rows]
