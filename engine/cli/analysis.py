"""`python run.py analyze | perturb | switch | grid-report | morph | gait | render`: deploy evolved rules and
look at what the weights do (engine.analysis).

Each command's options are the keyword arguments of its function in `engine.analysis.commands`,
passed through as they are; user errors become one line and exit code 2.
"""

from __future__ import annotations

import json
import os

import click

from engine.cli import POSITIVE_FLOAT, fail, int_option


def _quantity(kind: str, **limits):
    """A click callback parsing a quantity with units (engine.units): '20s', '500ms', '-500N', '50kg'."""

    def parse(ctx, param, value):
        if value is None:
            return None
        from engine.units import QuantityError, parse_quantity

        try:
            return parse_quantity(value, kind, param.opts[0], **limits)
        except QuantityError as error:
            fail(str(error))

    return parse


_seconds = _quantity("time", positive=True)


def _times(ctx, param, value):
    from engine.units import QuantityError, parse_quantities

    try:
        return parse_quantities(value, "time", param.opts[0])
    except QuantityError as error:
        fail(str(error))


def _run(command: str, *args, threads: int = 0, **options) -> dict:
    """Run the analysis command `command` with Taichi started on --threads (0: all cores) unless it
    already runs in this process; user errors become one line and exit code 2."""
    import kernels
    from engine import sizing
    from engine.analysis import commands
    from engine.analysis.inputs import AnalysisError
    from engine.sizing import SizeError

    limit = sizing.THREADS_PER_CORE * max(os.cpu_count() or 1, 2)
    if threads > limit:
        fail(f"--threads must be <= {limit} on this machine ({os.cpu_count()} cores; 0: all of them); got {threads}")
    if threads and not kernels.is_initialized():
        kernels.init(threads=threads)
    try:
        return getattr(commands, command)(*args, threads=threads or None, **options)
    except (AnalysisError, SizeError) as error:
        fail(str(error))
    except OSError as error:  # a report that cannot be written: a full disk, a read-only folder
        fail(f"cannot write {error.filename or 'the report'}: {error.strerror or error}")
    except MemoryError:
        fail(f"{command}: out of memory; use fewer rollouts or a shorter time")


def _echo_summary(summary: dict, keys, where: str) -> None:
    parts = []
    for key in keys:
        node = summary
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, float):
            node = f"{node:.4g}"
        parts.append(f"{key.split('.')[-1]} {node}")
    click.echo(", ".join(parts))
    click.echo(f"written: {where}")


def _length(default: str | None, help: str):
    """--seconds: the deployment's length."""
    return click.option("--seconds", default=default, show_default=default is not None, callback=_seconds, help=help)


def _out(default: str):
    return click.option(
        "--out", type=click.Path(file_okay=False), default=None, help=f"Output folder [default: {default}]."
    )


_RUN_DIR = click.argument("run_dir", type=click.Path(file_okay=False))
_RUN_DIRS = click.argument("run_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
_THREADS = int_option("--threads", 0, "Threads for physics and kernels (0: all cores).", minimum=0)
_SEED = int_option("--seed", 0, "First environment seed of the deployments.", minimum=0)
_GENOME = click.option(
    "--genome", default="best", show_default=True, help="'best', or the index K of a member of the last population."
)
_RHO = click.option(
    "--rho",
    type=POSITIVE_FLOAT,
    default=None,
    help="Factor of the fixed-point criterion [default: the task's: 0.9; Go1 0.4].",
)
_PCA = click.option(
    "--pca-layers",
    default="0",
    show_default=True,
    help="Weights the PCA looks at: a layer index (0: the input layer, as the authors' notebooks) or 'all'.",
)
_MEMBERS = int_option("--members", 3, "Top members of the last population for the convergence fraction.")
_TASK_STEPS = "Rollout length (s) [default: the runs' task.steps]."


def register(cli: click.Group) -> None:
    @cli.command()
    @_RUN_DIR
    @_GENOME
    @_length("10", "Deployment length (s).")
    @_RHO
    @int_option("--rollouts", 30, "Rollouts per member for the convergence fraction.")
    @_MEMBERS
    @click.option(
        "--freeze-at",
        default=None,
        callback=_seconds,
        help="Time (s) at which the freeze experiment stops plasticity [default: half-way].",
    )
    @int_option("--init-seeds", 5, "Random initial weights compared in the sensitivity analysis.", minimum=2)
    @_out("RUN_DIR/analysis")
    @_PCA
    @_SEED
    @_THREADS
    def analyze(run_dir, **options):
        """Weight dynamics of a deployed genome: plasticity, PCA, convergence, Fourier, freeze, self-distance."""
        summary = _run("analyze", run_dir, **options)
        keys = ("return", "verdict.fixed_point", "verdict.ratio", "convergence.fraction_fixed_point")
        keys += ("fourier.action_dominant_hz", "fourier.weights_dominant_hz")
        _echo_summary(summary, keys, f"{options['out'] or run_dir + '/analysis'}/summary.json, index.html")

    @cli.command()
    @_RUN_DIR
    @click.option(
        "--pendulum",
        "mass",
        default=None,
        metavar="MASS",
        callback=_quantity("mass", positive=True),
        help="Pendulum bob mass: 50kg, '50 kg' or 50 [default: 50kg unless only --force is given].",
    )
    @click.option(
        "--force", default=None, callback=_quantity("force"), help="A one-step push along x on the torso: -500N, 1.5kN."
    )
    @click.option(
        "--push-at",
        default=None,
        callback=_quantity("time", nonnegative=True),
        help="Time of the push: 19s, 19000ms [default: 38 % of the run].",
    )
    @click.option(
        "--pendulum-x",
        default=None,
        callback=_quantity("length"),
        help="x of the pendulum: 133m [default: the task's].",
    )
    @_length("50", "Deployment length (s).")
    @_out("RUN_DIR/perturb")
    @_GENOME
    @_PCA
    @_SEED
    @_THREADS
    def perturb(run_dir, **options):
        """A HalfCheetah genome runs into a heavy pendulum (or gets a push): recovery and weight return."""
        if options["mass"] is None and options["force"] is None:
            options["mass"] = 50.0
        summary = _run("perturb", run_dir, **options)
        if summary.get("note"):
            click.echo(f"note: {summary['note']}", err=True)
        keys = ("hit", "collision_time_s", "reward_drop", "recovery_time_s", "weights_return")
        keys += ("return_distance", "typical_step_distance")
        _echo_summary(summary, keys, f"{options['out'] or run_dir + '/perturb'}/perturb.json, index.html")

    @cli.command()
    @_RUN_DIRS
    @click.option(
        "--at", "at", default="16.6s,33.3s", show_default=True, callback=_times, help="Switch times, comma-separated."
    )
    @_length(None, "Deployment length (s) [default: last switch + the phase before it; 50 s for the default].")
    @click.option(
        "--init-range",
        type=POSITIVE_FLOAT,
        default=None,
        help="Initial weights U(-r, r) [default: RUN_A's policy.init_weight_range; the paper's switching runs use 1].",
    )
    @_out("RUN_A/switch")
    @_PCA
    @_SEED
    @_THREADS
    def switch(run_dirs, **options):
        """Start with RUN_A's coefficients, swap in RUN_B's, RUN_C's, ... at --at without resetting the weights."""
        summary = _run("switch", list(run_dirs), **options)
        for phase in summary["phases"]:
            click.echo(
                f"{phase['start_s']:6.1f}-{phase['end_s']:6.1f} s  target {phase['target_velocity']}  "
                f"settled v_x {phase['settled_mean']:.3f}"
            )
        click.echo(f"written: {options['out'] or run_dirs[0] + '/switch'}/summary.json, index.html")

    @cli.command("grid-report")
    @click.argument("grid_dir", type=click.Path(file_okay=False))
    @_MEMBERS
    @int_option("--rollouts", 30, "Rollouts per member and cell.")
    @_length(None, _TASK_STEPS)
    @_RHO
    @_out("GRID_DIR/report")
    @click.option(
        "--fitness",
        type=click.Choice(["final", "best-so-far"]),
        default="final",
        show_default=True,
        help="The heatmap's fitness: the best individual's at the final generation (the paper's) or the best so far.",
    )
    @_SEED
    @_THREADS
    def grid_report(grid_dir, **options):
        """Convergence ratio over the M x f_hebb grid (top members x seeds x rollouts) beside the fitness;
        GRID_DIR is an `evolve --grid` folder or a suite with the axes policy.window and policy.hebb_hz."""
        summary = _run("grid_report", grid_dir, **options)
        for row in summary["table"]:
            click.echo(
                f"M {row['window']:3d}  f_hebb {row['hebb_hz']:g} Hz  fixed point {row['fraction_fixed_point']:.3f}"
                f"  ({row['evaluations']} evaluations)  fitness {row['fitness_mean']}"
            )
        click.echo(f"written: {options['out'] or grid_dir + '/report'}/summary.json, index.html")

    @cli.command()
    @_RUN_DIRS
    @int_option("--seeds", 30, "Rollouts per variant (and run).")
    @_length(None, _TASK_STEPS)
    @_out("RUN_DIR/morph for one run, SUITE/morph for a suite, else morph/ beside the first run")
    @_GENOME
    @_SEED
    @_THREADS
    def morph(run_dirs, **options):
        """An Ant rule on AntMutilated none/FR/FL/RL/RR: mean return and 95 % CI, seen vs unseen; several runs
        or a suite: per controller the mean over its runs, 95 % CI over runs."""
        summary = _run("morph", list(run_dirs), **options)
        groups = {"": summary} if "variants" in summary else summary["aggregate"]
        for controller, group in groups.items():
            for v in group["variants"]:
                low, high = (f"{x:.2f}" if x == x else "n/a" for x in (v["ci_low"], v["ci_high"]))
                click.echo(
                    f"{controller + ' ' if controller else ''}{v['leg']:5s} {'seen' if v['seen'] else 'unseen':6s} "
                    f"return {v['mean']:9.2f} 95 % CI [{low}, {high}] (n = {v['n']})"
                )
        click.echo("written: morph.json, index.html")

    @cli.command()
    @_RUN_DIRS
    @int_option("--rollouts", 5, "Rollouts per run.")
    @_length(None, _TASK_STEPS)
    @_RHO
    @_out("gait/ beside the first run")
    @_SEED
    @_THREADS
    def gait(run_dirs, **options):
        """Go1 runs (run folders or suites): mean foot air time vs forward velocity; each run sustained
        locomotion or not, and a fixed point or a limit cycle, counted per controller."""
        summary = _run("gait", list(run_dirs), **options)
        for e in summary["runs"]:
            air = "n/a" if e["mean_air_time"] is None else f"{e['mean_air_time']:.3f} s"
            walks = "walks" if e["sustained_locomotion"] else "no sustained locomotion"
            click.echo(
                f"{e['run']}: v_x {e['mean_velocity']:.3f} m/s, mean foot air time {air}, {walks}, {e['attractor']}"
            )
        for controller, n in summary["counts"].items():
            click.echo(
                f"{controller}: {n['runs']} runs, {n['sustained_locomotion']} sustained locomotion "
                f"({n['fixed_point']} fixed point, {n['limit_cycle']} limit cycle)"
            )
        click.echo("written: summary.json, gait.png, index.html")

    @cli.command("table")
    @click.argument("dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
    @click.option("--out", type=click.Path(file_okay=False), required=True, help="Output folder.")
    @click.option(
        "--statistic",
        type=click.Choice(["final", "best-so-far", "reeval"]),
        default="final",
        show_default=True,
        help="A run's number: the best individual's fitness at the final generation (the paper's), the best "
        "fitness so far, or the final best genome's mean return over --rollouts fresh rollouts.",
    )
    @int_option("--rollouts", 10, "Fresh rollouts per run for --statistic reeval.")
    @_THREADS
    def table_command(dirs, **options):
        """Tables (mean and Student-t 95 % CI over seeds) and learning curves of suite or run folders."""
        from engine.analysis.commands.table import format_number

        summary = _run("table", list(dirs), **options)
        for r in summary["rows"]:
            paper = "" if r["paper_mean"] is None else f"  (paper {r['paper_mean']} ± {r['paper_ci95_half']})"
            click.echo(
                f"{r['task']:16s} {r['controller']:24s} n {r['n']:2d}  {format_number(r['mean']):>10s}  "
                f"[{format_number(r['ci95_low'])}, {format_number(r['ci95_high'])}]{paper}"
            )
        if summary["unfinished"]:
            click.echo(f"left out {len(summary['unfinished'])} unfinished run(s), e.g. {summary['unfinished'][0]}")
        click.echo(f"written: {options['out']}/table.md, table.tex, table.csv, curves.png, index.html")

    @cli.command()
    @_RUN_DIR
    @click.option(
        "--out",
        type=click.Path(dir_okay=False),
        default=None,
        help="Output .gif (or .mp4 with imageio-ffmpeg) [default: RUN_DIR/render.gif].",
    )
    @_length("10", "Length of the rendered deployment (s).")
    @click.option("--fps", type=POSITIVE_FLOAT, default=None, help="Frames per second [default: min(30, 1/dt)].")
    @int_option("--width", 480, "Frame width (pixels).", minimum=16)
    @int_option("--height", 320, "Frame height (pixels).", minimum=16)
    @_GENOME
    @_SEED
    @_THREADS
    def render(run_dir, **options):
        """Render the deployed genome with MuJoCo's offscreen renderer (EGL or OSMesa)."""
        options["out"] = options["out"] or f"{run_dir}/render.gif"
        click.echo(json.dumps(_run("render", run_dir, **options)))
