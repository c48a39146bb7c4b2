"""`python run.py evolve`: one run, or the paper's window x f_hebb grid with --grid."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import click

from engine.cli import fail, isolate_private_ray

DEFAULT_CONFIG = "default.toml"
CONNECT_LIMIT_S = 60


def _options_layer(task, condition, strategy, generations, population, repeats, steps, seed, threads):
    layer: dict = {}
    if strategy is not None:
        layer.setdefault("strategy", {})["name"] = strategy
    if population is not None:
        layer.setdefault("strategy", {})["population"] = population
    if steps is not None:
        layer.setdefault("task", {})["steps"] = steps
    for key, value in (("generations", generations), ("repeats", repeats), ("seed", seed), ("threads", threads)):
        if value is not None:
            layer[key] = value
    return layer


def _progress_printer(quiet: bool, prefix: str = ""):
    def show(progress) -> None:
        if quiet:
            return
        row = progress.row
        best, mean, so_far = (
            f"{'n/a':>10}" if row[key] is None else f"{row[key]:10.2f}"
            for key in ("best_fitness", "mean_fitness", "best_so_far")
        )
        diverged = f"  diverged {row['diverged']}" if row["diverged"] else ""
        if "eval_return_mean" in row:
            diverged += f"  held-out {row['eval_return_mean']:.2f}"
        click.echo(
            f"{prefix}gen {progress.generation:4d}/{progress.generations}  best {best}  mean {mean}  "
            f"best so far {so_far}  {row['env_steps_per_s']:9.0f} env-steps/s  "
            f"left {row['eta_s']:7.1f} s{diverged}"
        )

    return show


def _backend_for(name, ray_address, workers, grid):
    """None for the local backend; a connected RayBackend for "ray" (one-line errors, exit 2)."""
    from engine.backends import BackendError, make

    try:
        backend = make(name, ray_address, workers)
    except BackendError as error:
        fail(str(error))
    if name == "local":
        return None
    if grid:
        fail("--grid runs on the local backend only; run the cells one by one with --backend ray")
    # ray.init retries an address that answers but is no Ray head for minutes: bound the wait.
    watchdog = threading.Timer(CONNECT_LIMIT_S, _give_up_connecting, args=(ray_address,))
    watchdog.daemon = True
    watchdog.start()
    try:
        backend.connect()
    except BackendError as error:
        fail(str(error))
    finally:
        watchdog.cancel()
    return backend


def _give_up_connecting(address) -> None:
    click.echo(f"error: no Ray cluster answered at {address or 'this machine'} within {CONNECT_LIMIT_S} s", err=True)
    os._exit(2)


def _ray_shards(config, backend, config_file, assignments):
    """A fresh Ray run gets one shard per worker unless backend.shards was given (file or --set)."""
    from engine import config as cfg

    given = any(a.split("=", 1)[0].strip() == "backend.shards" for a in assignments)
    if config_file:
        given = given or "shards" in cfg.load_file(config_file).get("backend", {})
    if given:
        return config
    shards = min(backend.planned_workers(config.threads or 1), config.strategy.population)
    return cfg.validate(cfg.merge(config, {"backend": {"shards": shards}}))


def _loggers(tensorboard, wandb, mlflow):
    from engine.loggers import Loggers, MLflowLogger, TensorBoardLogger, WandbLogger

    chosen = [
        TensorBoardLogger(tensorboard) if tensorboard else None,
        WandbLogger(wandb) if wandb else None,
        MLflowLogger(mlflow) if mlflow else None,
    ]
    return Loggers([logger for logger in chosen if logger is not None])


def _os_error_line(error: BaseException, out) -> str:
    """'cannot write runs/x: No space left on device': an OSError (or MemoryError) in one line."""
    if isinstance(error, MemoryError):
        return "out of memory"
    where = error.filename or out
    return f"cannot write {where}: {error.strerror or error}"


def _network(config, shape) -> str:
    """'hebbian 17-16-6, 1840 parameters': the policy the run evolves."""
    return f"{config.policy.kind} {'-'.join(map(str, shape.sizes))}, {shape.genome_size} parameters"


def _resume_conflicts(stored, task, condition, options: dict, assignments) -> list[str]:
    """Settings given beside --resume that differ from the stored run's (only --generations may)."""
    from engine import config as cfg

    given: dict = {}
    for layer in (options, *(cfg.parse_assignment(a) for a in assignments)):
        given = _deep_update(given, layer)
    if task is not None:
        given.setdefault("task", {})["id"] = task
    if condition is not None:
        given["condition"] = condition
    given.pop("generations", None)
    conflicts: list[str] = []

    def visit(node: dict, current: dict, prefix: str) -> None:
        for key, value in node.items():
            name, have = f"{prefix}{key}", current.get(key) if isinstance(current, dict) else None
            if isinstance(value, dict) and isinstance(have, dict) and key != "kwargs" and key != "params":
                visit(value, have, f"{name}.")
            elif isinstance(value, dict) and isinstance(have, dict):
                if {**have, **value} != have:
                    conflicts.append(f"{name} is {have!r}, not {value!r}")
            elif have != value:
                conflicts.append(f"{name} is {have!r}, not {value!r}")

    visit(given, cfg.to_dict(stored), "")
    return conflicts


def _deep_update(base: dict, layer: dict) -> dict:
    merged = dict(base)
    for key, value in layer.items():
        nested = isinstance(value, dict) and isinstance(merged.get(key), dict)
        merged[key] = _deep_update(merged[key], value) if nested else value
    return merged


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt."""


def _raise_terminated(signum, frame) -> None:
    raise _Terminated


def _stopped_line(out, config, why: str, interrupted: bool = False) -> tuple[str, int]:
    """The one line (and exit code) for a run that stopped before its end: what was kept and how to go on."""
    from engine import runs
    from engine.checkpoint import load_checkpoint_meta
    from engine.evolve import resume_command

    latest = Path(out) / runs.LATEST
    if not runs.checkpoint_exists(latest):
        when = " before the first generation was saved" if interrupted else ""
        return f"{why}{when}; nothing was kept in {out}", 2
    try:
        done = int(load_checkpoint_meta(latest)["generation"])
    except (ValueError, KeyError, OSError):
        done = "?"
    return f"{why} after generation {done} of {config.generations}; continue with: {resume_command(out, config)}", 1


def register(cli: click.Group) -> None:
    preset = "[default: the task preset's, else configs/default.toml's]"

    @cli.command()
    @click.option("--task", help="Task id, e.g. Swimmer-v5, HalfCheetah-v5, han/Go1Walk-v0 [default: Swimmer-v5].")
    @click.option("--condition", help="Preset: A-E, E20, static, static-bias, gru (configs/conditions/).")
    @click.option("--strategy", help=f"simple-es, openai-es, cma-es or package.module:ClassName {preset}.")
    @click.option("--generations", type=int, help=f"Generations to run {preset}.")
    @click.option("--population", type=int, help=f"Genomes per generation {preset}.")
    @click.option("--repeats", type=int, help=f"Rollouts per genome; fitness is their mean {preset}.")
    @click.option("--steps", type=int, help=f"Environment steps per rollout {preset}.")
    @click.option("--seed", type=int, help="Run seed: every random number of the run derives from it [default: 0].")
    @click.option("--threads", type=int, help="Threads for physics and kernels, 0: all cores [default: 0].")
    @click.option(
        "--out", type=click.Path(file_okay=False), help="Run folder [default: runs/<task>-<condition>-s<seed>]."
    )
    @click.option("--config", "config_file", type=click.Path(dir_okay=False), help="A TOML config file.")
    @click.option(
        "--set",
        "assignments",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override any config key, e.g. --set policy.window=10 (repeatable).",
    )
    @click.option("--resume", is_flag=True, help="Continue the run in --out from its latest checkpoint.")
    @click.option(
        "--eval-every",
        type=int,
        help="Every N generations evaluate the best genome so far on held-out seeds, logged beside the "
        "training fitness [default: 0, never].",
    )
    @click.option("--eval-rollouts", type=int, help="Rollouts of each held-out evaluation [default: 10].")
    @click.option(
        "--tensorboard",
        metavar="DIR",
        help='Also log to TensorBoard event files in DIR (pip install -e ".[tensorboard]").',
    )
    @click.option(
        "--wandb", metavar="PROJECT", help="Also log to a Weights & Biases run in PROJECT (pip install wandb)."
    )
    @click.option(
        "--mlflow", metavar="EXPERIMENT", help="Also log to an MLflow run in EXPERIMENT (pip install mlflow)."
    )
    @click.option("--grid", is_flag=True, help="Run the paper's grid: window x f_hebb x seeds.")
    @click.option("--grid-windows", default="1,2,4,10,20", show_default=True, help="Windows M of the grid.")
    @click.option("--grid-hz", default="1,5,10,20", show_default=True, help="Hebbian frequencies (Hz) of the grid.")
    @click.option("--grid-seeds", default="0", show_default=True, help="Seeds of every grid cell.")
    @click.option("--quiet", is_flag=True, help="No per-generation progress lines.")
    @click.option(
        "--backend",
        "backend_name",
        type=click.Choice(["local", "ray"]),
        default="local",
        show_default=True,
        help='Where rollouts run: this process, or Ray actors (pip install -e ".[ray]").',
    )
    @click.option(
        "--ray-address",
        metavar="auto|HOST:PORT",
        help="Ray cluster: auto (the one this machine joined with `ray start`) or the head's HOST:PORT "
        "[default: a private Ray instance on this machine].",
    )
    @click.option(
        "--workers",
        type=int,
        help="Ray actors, each with --threads threads (1 when 0) [default: the cluster's CPUs / threads per worker].",
    )
    @click.option(
        "--processes",
        type=click.IntRange(min=1),
        help="Local backend: worker processes sharing --threads lanes (the log is the same for any number) "
        "[default: 1 up to 8 lanes, then one per 8: past that one process's GIL, not its cores, sets the pace].",
    )
    def evolve(
        task,
        condition,
        strategy,
        generations,
        population,
        repeats,
        steps,
        seed,
        threads,
        out,
        config_file,
        assignments,
        resume,
        eval_every,
        eval_rollouts,
        tensorboard,
        wandb,
        mlflow,
        grid,
        grid_windows,
        grid_hz,
        grid_seeds,
        quiet,
        backend_name,
        ray_address,
        workers,
        processes,
    ):
        """Evolve a population of controllers (with no options: the built-in default, Swimmer HAN E)."""
        from engine import config as cfg
        from engine import runs
        from engine.evolve import RunFolderError, check_run_folder, check_runnable, user_strategy_refusal
        from engine.evolve import evolve as run_evolution
        from engine.loggers import LoggerError

        options = _options_layer(task, condition, strategy, generations, population, repeats, steps, seed, threads)
        for key, value in (("eval_every", eval_every), ("eval_rollouts", eval_rollouts)):
            if value is not None:
                options[key] = value
        if grid and task is None and config_file is None:
            task = "HalfCheetah-v5"
        if task is None and condition is None and config_file is None and not resume:
            config_file = str(cfg.CONFIG_DIR / DEFAULT_CONFIG)
        try:
            if resume and not grid:
                if not out or not (Path(out) / "config.json").exists():
                    fail(f"--resume needs --out pointing at a run folder; {out!r} has no config.json")
                stored = runs.read_config(Path(out))
                if cfg.is_user_strategy(stored.strategy.name) and strategy != stored.strategy.name:
                    fail(user_strategy_refusal(Path(out), stored.strategy.name))
                conflicts = _resume_conflicts(stored, task, condition, options, assignments)
                if config_file or eval_every is not None or eval_rollouts is not None:
                    conflicts.append("--config/--eval-every/--eval-rollouts cannot change a stored run")
                if conflicts:
                    fail(f"--resume continues {out} as it was made: {conflicts[0]} (only --generations may change)")
                length = {k: v for k, v in options.items() if k == "generations"}
                config = cfg.validate(cfg.merge(stored, length), import_user_code=strategy is not None)
            else:
                config = cfg.resolve(
                    task=task, condition=condition, config_file=config_file, options=options, assignments=assignments
                )
        except (cfg.ConfigError, RunFolderError) as error:
            fail(str(error))
        if backend_name == "ray" and not grid:
            isolate_private_ray(ray_address)
        if processes is not None and backend_name != "local":
            fail("--processes is for the local backend; on Ray, --workers sets the processes")
        backend = _backend_for(backend_name, ray_address, workers, grid)
        if backend is None and processes is not None and not grid:
            from engine.backends import LocalBackend

            backend = LocalBackend(processes=processes)
        if backend is not None and backend.name == "ray" and not resume:
            config = _ray_shards(config, backend, config_file, assignments)
        if grid:
            from engine.grid import parse_list, run_grid

            try:
                cells = dict(
                    windows=parse_list("grid-windows", grid_windows, int),
                    hebb_hz=parse_list("grid-hz", grid_hz, float),
                    seeds=parse_list("grid-seeds", grid_seeds, int),
                )
            except ValueError as error:
                fail(str(error))
            out = Path(out or f"runs/grid-{config.task.id.split('/')[-1]}")
            try:
                check_runnable(config)
                run_grid(config, out, **cells, progress=lambda prefix: _progress_printer(quiet, prefix))
            except (cfg.ConfigError, RunFolderError) as error:
                fail(str(error))
            except OSError as error:
                fail(_os_error_line(error, out))
            click.echo(f"grid summary: {out / 'grid.md'}")
            return
        out = Path(out or f"runs/{config.task.id.split('/')[-1]}-{config.condition or 'custom'}-s{config.seed}")
        try:  # everything that can refuse the run, before anything is printed or written
            check_run_folder(out, resume)
            shape = check_runnable(config)
            loggers = _loggers(tensorboard, wandb, mlflow)
            loggers.start(config, out)
        except (RunFolderError, LoggerError, cfg.ConfigError) as error:
            if backend is not None:
                backend.close()
            fail(str(error))
        if not quiet:
            click.echo(
                f"run folder {out}: {config.task.id}, condition {config.condition or 'custom'}, "
                f"{_network(config, shape)}, "
                f"{config.strategy.name} population {config.strategy.population} x {config.repeats} repeats, "
                f"{config.task.steps} steps, {config.generations} generations"
            )
        if backend is not None and backend.name == "local" and not quiet:
            click.echo(f"local: {processes} worker processes sharing the lanes of --threads")
        if backend is not None and backend.name == "ray" and not quiet:
            nodes, threads = backend.cluster_nodes(), config.threads or 1
            workers = min(backend.planned_workers(threads), config.backend.shards)
            click.echo(
                f"Ray: {backend.cluster_cpus()} CPUs on {nodes} node{'s' * (nodes != 1)}; {workers} "
                f"worker{'s' * (workers != 1)} x {threads} thread{'s' * (threads != 1)}, "
                f"{config.backend.shards} shard{'s' * (config.backend.shards != 1)}"
            )
        from engine.backends import BackendError

        started = time.perf_counter()
        previous_term = signal.signal(signal.SIGTERM, _raise_terminated)
        try:
            printer = _progress_printer(quiet)

            def on_generation(progress):
                printer(progress)
                loggers.log(progress.generation, progress.row)

            def on_note(text):
                click.echo(f"note: {text}", err=True)

            summary = run_evolution(
                config, out, resume=resume, on_generation=on_generation, backend=backend, on_note=on_note
            )
        except (RunFolderError, cfg.ConfigError) as error:
            fail(str(error))
        except BackendError as error:
            again = f" --ray-address {ray_address}" if ray_address else ""
            hint = f"; continue with: python run.py evolve --out {out} --resume --backend {backend_name}{again}"
            fail(f"{error}{hint if runs.checkpoint_exists(out / runs.LATEST) else ''}", code=1)
        except KeyboardInterrupt:
            fail(_stopped_line(out, config, "interrupted (SIGINT)", True)[0], code=130)
        except _Terminated:
            fail(_stopped_line(out, config, "terminated (SIGTERM)", True)[0], code=143)
        except SystemError as error:
            # Ray's Cython calls (ray.wait, ray.get) report a signal handler's exception this way
            if isinstance(error.__cause__, KeyboardInterrupt):
                fail(_stopped_line(out, config, "interrupted (SIGINT)", True)[0], code=130)
            if isinstance(error.__cause__, _Terminated):
                fail(_stopped_line(out, config, "terminated (SIGTERM)", True)[0], code=143)
            raise
        except (OSError, MemoryError) as error:
            line, code = _stopped_line(out, config, _os_error_line(error, out))
            fail(line, code=code)
        finally:
            signal.signal(signal.SIGTERM, previous_term)
            loggers.close()
            if backend is not None:
                backend.close()
        if not quiet:
            click.echo(
                f"done in {time.perf_counter() - started:.1f} s: best fitness {summary['best_fitness']}, "
                f"{summary['env_steps']} env steps; summary in {out / 'summary.json'}"
            )
