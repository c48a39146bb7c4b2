"""`python run.py bench ...`: speed benchmarks."""

from __future__ import annotations

import click

from . import fail, int_option


def _positive_list(name: str, text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        values = []
    if not values or any(v < 1 for v in values):
        fail(f"{name} must be a comma-separated list of positive integers; got {text!r}")
    return values


def _populations(text: str) -> list[int]:
    return _positive_list("--populations", text)


def _check_task(task: str) -> None:
    import envs

    if task not in envs.TASKS:
        fail(f"--task must be one of {', '.join(sorted(envs.TASKS))}; got {task!r}")


def _write_json(json_path: str | None, data) -> None:
    """`--json PATH`: the report as JSON (atomically), or one line naming the path."""
    from engine.files import write_json

    if json_path is None:
        return
    try:
        write_json(json_path, data, indent=2, sort_keys=False)
    except OSError as error:
        fail(f"cannot write --json {json_path}: {error}")


def _measured(genomes_from: str | None, measure):
    """measure()'s report; where --genomes-from names a folder that is no run of --task (or holds no
    checkpoint, or a population of another size), one line instead of a traceback."""
    try:
        return measure()
    except Exception as error:
        if genomes_from is None:
            raise
        fail(f"--genomes-from {genomes_from}: {str(error).splitlines()[0] if str(error) else type(error).__name__}")


def _throughput_options(command):
    """The options of the full benchmark, shared by `bench` itself and `bench throughput`."""
    from benchmarks import throughput as tp

    options = [
        click.option("--task", default=tp.DEFAULT_TASK, show_default=True, help="Task id."),
        click.option(
            "--populations",
            default=",".join(map(str, tp.DEFAULT_POPULATIONS)),
            show_default=True,
            help="Comma-separated population sizes P (simulations).",
        ),
        click.option(
            "--threads",
            "thread_list",
            default=",".join(map(str, tp.DEFAULT_THREADS)),
            show_default=True,
            help="Comma-separated thread counts for (a) and (b).",
        ),
        int_option("--steps", tp.DEFAULT_STEPS, "Steps per rollout of (a) physics alone and (b) the engine."),
        int_option(
            "--slow-steps",
            tp.DEFAULT_SLOW_STEPS,
            "Steps per rollout of the slow (c) make_vec and (d) per-individual ways.",
        ),
        int_option("--repeats", tp.DEFAULT_REPEATS, "Interleaved rounds; the table shows medians."),
        int_option("--slow-max-population", tp.DEFAULT_SLOW_MAX_POPULATION, "Run (c) and (d) only up to this P."),
        click.option("--force-slow", is_flag=True, help="Run (c) and (d) at every P."),
        click.option("--no-memory", is_flag=True, help="Skip the per-P peak-memory processes."),
        click.option("--no-startup", is_flag=True, help="Skip the `run.py evolve` start-up timing."),
        click.option(
            "--genomes-from",
            type=click.Path(exists=True, file_okay=False),
            default=None,
            help="A run folder (condition E of --task): (b) evaluates its latest population with its "
            "observation statistics, i.e. evolved controllers, instead of U(-1, 1) genomes.",
        ),
        click.option(
            "--json", "json_path", type=click.Path(dir_okay=False), default=None, help="Also write the report as JSON."
        ),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _run_throughput(
    task,
    populations,
    thread_list,
    steps,
    slow_steps,
    repeats,
    slow_max_population,
    force_slow,
    no_memory,
    no_startup,
    genomes_from,
    json_path,
) -> None:
    from benchmarks import throughput as tp

    _check_task(task)
    settings = tp.Settings(
        task=task,
        populations=tuple(_populations(populations)),
        threads=tuple(_positive_list("--threads", thread_list)),
        steps=steps,
        slow_steps=slow_steps,
        repeats=repeats,
        slow_max_population=slow_max_population,
        force_slow=force_slow,
        memory=not no_memory,
        startup=not no_startup,
        genomes_from=genomes_from,
    )
    report = _measured(genomes_from, lambda: tp.run(settings, progress=lambda line: click.echo(line, err=True)))
    click.echo(tp.format_report(report))
    _write_json(json_path, report)


@click.group("bench", invoke_without_command=True)
@_throughput_options
@click.pass_context
def bench(ctx: click.Context, **options) -> None:
    """Speed benchmarks. Without a subcommand: the full throughput benchmark (= `bench throughput`).

    Env-steps/s of (a) physics alone, (b) the engine's evaluation, (c) gymnasium.make_vec + numpy
    and (d) one gymnasium env + numpy net per individual, with the ratios b/a, b/c, b/d, peak
    memory and start-up time; see benchmarks/throughput/.
    """
    if ctx.invoked_subcommand is None:
        _run_throughput(**options)


@bench.command("throughput")
@_throughput_options
def bench_throughput(**options) -> None:
    """The full throughput benchmark (what plain `bench` runs)."""
    _run_throughput(**options)


@bench.command("kernels")
@click.option("--populations", default="128,512,2048,8192", show_default=True, help="Comma-separated population sizes.")
@int_option("--steps", 100, "Steps per timed block.")
@int_option("--repeats", 5, "Interleaved timed blocks per implementation; the table shows their median.")
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=None,
    help="Threads of the Taichi kernel's population loop (default: 1 below 1024 individuals, "
    "above a serial or a parallel loop per step, whichever has been faster lately).",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the rows as a JSON list of {P, taichi_us, numpy_us, ratio}.",
)
def bench_kernels(populations: str, steps: int, repeats: int, threads: int | None, json_path: str | None) -> None:
    """Taichi HebbianMLP vs the same math batched in numpy: us per individual-step.

    17-16-6 HalfCheetah net, window 10, update_every 4, max normalization, float32.
    """
    from benchmarks.kernel_speed import format_kernel_table, json_rows, kernel_rows

    sizes = _populations(populations)
    rows = kernel_rows(sizes, steps=steps, repeats=repeats, threads=threads)
    click.echo(format_kernel_table(rows, steps, repeats))
    _write_json(json_path, json_rows(rows))


# the options of the benchmarks against the replayed physics (`bench evolve`, `bench paired`)
_replay_task = click.option("--task", default="HalfCheetah-v5", show_default=True, help="Task id.")
_replay_population = int_option("--population", 512, "Population size P (simulations: one repeat each).", minimum=2)
_replay_steps = int_option("--steps", 1000, "Steps per rollout.")
_replay_threads = int_option("--threads", 2, "Lanes of the engine and threads of the replay.")
_json_report = click.option(
    "--json", "json_path", type=click.Path(dir_okay=False), default=None, help="Also write the report as JSON."
)


@bench.command("evolve")
@_replay_task
@_replay_population
@_replay_steps
@int_option("--generations", 5, "Generations of the run; the medians leave out the first.")
@_replay_threads
@click.option("--seed", type=int, default=0, show_default=True, help="The run's seed.")
@_json_report
def bench_evolve(task: str, population: int, steps: int, generations: int, threads: int, seed: int, json_path) -> None:
    """A real `evolve` (condition E, one repeat) against its own replayed physics, per generation.

    After each generation the same evaluation is recorded (untimed) and its trajectories replayed
    on the physics-alone floor (a*) at once, so each generation has its floor measured next to
    it; see benchmarks/throughput/evolve_replay.py.
    """
    from benchmarks.throughput import evolve_replay

    _check_task(task)
    report = evolve_replay.measure(
        task, population, threads, steps, generations, seed, progress=lambda line: click.echo(line, err=True)
    )
    click.echo(evolve_replay.format_report(report))
    _write_json(json_path, report)


@bench.command("paired")
@_replay_task
@_replay_population
@_replay_steps
@int_option("--segment", 20, "Control steps per segment: the engine and its replay alternate this often.")
@int_option("--rollouts", 2, "Segmented rollouts measured.")
@_replay_threads
@click.option("--seed", type=int, default=0, show_default=True, help="The benchmark's seed.")
@click.option(
    "--genomes-from",
    type=click.Path(exists=True, file_okay=False),
    default=None,
    help="A run folder (condition E of --task, --population individuals): evaluate its latest population "
    "with its observation statistics instead of U(-1, 1) genomes.",
)
@_json_report
def bench_paired(
    task: str,
    population: int,
    steps: int,
    segment: int,
    rollouts: int,
    threads: int,
    seed: int,
    genomes_from: str | None,
    json_path: str | None,
) -> None:
    """The engine and its own replayed physics (a*) alternating every --segment steps in one rollout.

    Process CPU and wall time per env-step of each engine segment over its replay's, with the
    in-lane physics apart from the lanes' other work, medians and distribution-free intervals over
    the pairs: the paired ratios a drifting machine barely moves; see benchmarks/paired_segments.py.
    """
    from benchmarks import paired_segments

    _check_task(task)
    report = _measured(
        genomes_from,
        lambda: paired_segments.measure(
            task, population, threads, steps, segment, rollouts, seed, genomes_from,
            progress=lambda line: click.echo(line, err=True),
        ),
    )  # fmt: skip
    click.echo(paired_segments.format_report(report))
    _write_json(json_path, report)


def register(cli: click.Group) -> None:
    cli.add_command(bench)
