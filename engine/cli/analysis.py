"""`python run.py analyze | perturb | switch | grid-report | morph | gait | render`: deploy evolved rules and
look at what the weights do (engine.analysis)."""

from __future__ import annotations

import json

import click

from engine.cli import fail


def _seconds(ctx, param, value):
    """Click callback: '20', '20s' -> 20.0 seconds (None stays None)."""
    if value is None:
        return None
    from engine.analysis.inputs import AnalysisError, parse_seconds

    try:
        return parse_seconds(value)
    except AnalysisError as error:
        fail(f"--{param.name.replace('_', '-')}: {error}")


def _call(fn, *args, **kwargs):
    """Run a workflow; user errors become one line and exit code 2."""
    from engine.analysis.inputs import AnalysisError

    try:
        return fn(*args, **kwargs)
    except AnalysisError as error:
        fail(str(error))


def _threads(threads):
    """Start Taichi with --threads (0: all cores) unless it already runs in this process."""
    import kernels

    if threads and not kernels.is_initialized():
        kernels.init(threads=threads)
    return threads or None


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


_RUN = click.argument("run_dir", type=click.Path(file_okay=False))
_THREADS = click.option(
    "--threads",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Threads for physics and kernels (0: all cores).",
)
_SEED = click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="First environment seed of the deployments.",
)
_GENOME = click.option(
    "--genome", default="best", show_default=True, help="'best', or the index K of a member of the last population."
)


def register(cli: click.Group) -> None:
    @cli.command()
    @_RUN
    @_GENOME
    @click.option("--seconds", default="10", show_default=True, callback=_seconds, help="Deployment length (s).")
    @click.option(
        "--rho",
        type=float,
        default=None,
        help="Threshold factor of the fixed-point criterion [default: 0.9; 0.4 for Go1].",
    )
    @click.option(
        "--rollouts",
        type=click.IntRange(min=1),
        default=30,
        show_default=True,
        help="Rollouts per member for the convergence fraction.",
    )
    @click.option(
        "--members",
        type=click.IntRange(min=1),
        default=3,
        show_default=True,
        help="Top members of the last population for the convergence fraction.",
    )
    @click.option(
        "--freeze-at",
        default=None,
        callback=_seconds,
        help="Time (s) at which the freeze experiment stops plasticity [default: half-way].",
    )
    @click.option(
        "--init-seeds",
        type=click.IntRange(min=2),
        default=5,
        show_default=True,
        help="Random initial weights compared in the sensitivity analysis.",
    )
    @click.option(
        "--out", type=click.Path(file_okay=False), default=None, help="Output folder [default: RUN_DIR/analysis]."
    )
    @_SEED
    @_THREADS
    def analyze(run_dir, genome, seconds, rho, rollouts, members, freeze_at, init_seeds, out, seed, threads):
        """Weight dynamics of a deployed genome: plasticity, PCA, convergence, Fourier, freeze, self-distance."""
        from engine.analysis.commands import analyze as run_analyze

        summary = _call(
            run_analyze,
            run_dir,
            genome=genome,
            seconds=seconds,
            rho=rho,
            rollouts=rollouts,
            members=members,
            freeze_at=freeze_at,
            seed=seed,
            out=out,
            init_seeds=init_seeds,
            threads=_threads(threads),
        )
        _echo_summary(
            summary,
            (
                "return",
                "verdict.fixed_point",
                "verdict.ratio",
                "convergence.fraction_fixed_point",
                "fourier.action_dominant_hz",
                "fourier.weights_dominant_hz",
            ),
            f"{out or run_dir + '/analysis'}/summary.json, index.html",
        )

    @cli.command()
    @_RUN
    @click.option(
        "--pendulum",
        "mass",
        default=None,
        metavar="MASS",
        help="Pendulum bob mass: 50kg, '50 kg' or 50 [default: 50kg unless only --force is given].",
    )
    @click.option("--force", type=float, default=None, help="A one-step push of N newtons along x on the torso.")
    @click.option("--push-at", default=None, callback=_seconds, help="Time of the push (s) [default: 38 % of the run].")
    @click.option("--pendulum-x", type=float, default=None, help="x of the pendulum, m [default: the task's, 133 m].")
    @click.option("--seconds", default="50", show_default=True, callback=_seconds, help="Deployment length (s).")
    @click.option(
        "--out", type=click.Path(file_okay=False), default=None, help="Output folder [default: RUN_DIR/perturb]."
    )
    @_GENOME
    @_SEED
    @_THREADS
    def perturb(run_dir, mass, force, push_at, pendulum_x, seconds, out, genome, seed, threads):
        """A HalfCheetah genome runs into a heavy pendulum (or gets a push): recovery and weight return."""
        from engine.analysis.commands import perturb as run_perturb

        if mass is None and force is None:
            mass = "50kg"
        summary = _call(
            run_perturb,
            run_dir,
            mass=mass,
            seconds=seconds,
            force=force,
            push_at=push_at,
            pendulum_x=pendulum_x,
            genome=genome,
            seed=seed,
            out=out,
            threads=_threads(threads),
        )
        if summary.get("note"):
            click.echo(f"note: {summary['note']}", err=True)
        _echo_summary(
            summary,
            (
                "hit",
                "collision_time_s",
                "reward_drop",
                "recovery_time_s",
                "weights_return",
                "return_distance",
                "typical_step_distance",
            ),
            f"{out or run_dir + '/perturb'}/perturb.json, index.html",
        )

    @cli.command()
    @click.argument("run_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
    @click.option("--at", "at", default="16.6s,33.3s", show_default=True, help="Switch times, comma-separated.")
    @click.option(
        "--seconds",
        default=None,
        callback=_seconds,
        help="Deployment length (s) [default: last switch + the phase before it; 50 s for the default].",
    )
    @click.option(
        "--init-range",
        type=float,
        default=None,
        help="Initial weights U(-r, r) [default: RUN_A's policy.init_weight_range; the paper's switching runs use 1].",
    )
    @click.option(
        "--out", type=click.Path(file_okay=False), default=None, help="Output folder [default: RUN_A/switch]."
    )
    @_SEED
    @_THREADS
    def switch(run_dirs, at, seconds, init_range, out, seed, threads):
        """Start with RUN_A's coefficients, swap in RUN_B's, RUN_C's, ... at --at without resetting the weights."""
        from engine.analysis.commands import switch as run_switch

        summary = _call(
            run_switch,
            list(run_dirs),
            at=at,
            seconds=seconds,
            seed=seed,
            init_range=init_range,
            out=out,
            threads=_threads(threads),
        )
        for phase in summary["phases"]:
            click.echo(
                f"{phase['start_s']:6.1f}-{phase['end_s']:6.1f} s  target {phase['target_velocity']}  "
                f"settled v_x {phase['settled_mean']:.3f}"
            )
        click.echo(f"written: {out or run_dirs[0] + '/switch'}/summary.json, index.html")

    @cli.command("grid-report")
    @click.argument("grid_dir", type=click.Path(file_okay=False))
    @click.option("--members", type=click.IntRange(min=1), default=3, show_default=True)
    @click.option("--rollouts", type=click.IntRange(min=1), default=30, show_default=True)
    @click.option(
        "--seconds", default=None, callback=_seconds, help="Rollout length (s) [default: the runs' task.steps]."
    )
    @click.option("--rho", type=float, default=None, help="[default: 0.9; 0.4 for Go1]")
    @click.option(
        "--out", type=click.Path(file_okay=False), default=None, help="Output folder [default: GRID_DIR/report]."
    )
    @_SEED
    @_THREADS
    def grid_report(grid_dir, members, rollouts, seconds, rho, out, seed, threads):
        """Convergence ratio over the M x f_hebb grid (top members x seeds x rollouts) beside the fitness."""
        from engine.analysis.commands import grid_report as run_grid_report

        summary = _call(
            run_grid_report,
            grid_dir,
            members=members,
            rollouts=rollouts,
            seconds=seconds,
            rho=rho,
            seed=seed,
            out=out,
            threads=_threads(threads),
        )
        for row in summary["table"]:
            click.echo(
                f"M {row['window']:3d}  f_hebb {row['hebb_hz']:g} Hz  fixed point {row['fraction_fixed_point']:.3f}"
                f"  ({row['evaluations']} evaluations)  fitness {row['fitness_mean']}"
            )
        click.echo(f"written: {out or grid_dir + '/report'}/summary.json, index.html")

    @cli.command()
    @_RUN
    @click.option("--seeds", type=click.IntRange(min=1), default=30, show_default=True, help="Rollouts per variant.")
    @click.option(
        "--seconds", default=None, callback=_seconds, help="Rollout length (s) [default: the run's task.steps]."
    )
    @click.option(
        "--out", type=click.Path(file_okay=False), default=None, help="Output folder [default: RUN_DIR/morph]."
    )
    @_GENOME
    @_SEED
    @_THREADS
    def morph(run_dir, seeds, seconds, out, genome, seed, threads):
        """An Ant rule on AntMutilated none/FR/FL/RL/RR: mean return and 95 % CI, seen vs unseen."""
        from engine.analysis.commands import morph as run_morph

        summary = _call(
            run_morph,
            run_dir,
            seeds=seeds,
            seconds=seconds,
            genome=genome,
            seed=seed,
            out=out,
            threads=_threads(threads),
        )
        for v in summary["variants"]:
            low, high = (f"{x:.2f}" if x == x else "n/a" for x in (v["ci_low"], v["ci_high"]))
            click.echo(
                f"{v['leg']:5s} {'seen' if v['seen'] else 'unseen':6s} return {v['mean']:9.2f} "
                f"95 % CI [{low}, {high}] (n = {v['n']})"
            )
        click.echo(f"written: {out or run_dir + '/morph'}/morph.json, index.html")

    @cli.command()
    @click.argument("run_dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
    @click.option("--rollouts", type=click.IntRange(min=1), default=5, show_default=True)
    @click.option(
        "--seconds", default=None, callback=_seconds, help="Rollout length (s) [default: the runs' task.steps]."
    )
    @click.option(
        "--rho",
        type=float,
        default=None,
        help="Threshold factor of the fixed-point criterion [default: the task's, 0.4 for Go1].",
    )
    @click.option(
        "--out",
        type=click.Path(file_okay=False),
        default=None,
        help="Output folder [default: gait/ beside the first run].",
    )
    @_SEED
    @_THREADS
    def gait(run_dirs, rollouts, seconds, rho, out, seed, threads):
        """Go1 runs: mean foot air time vs forward velocity, each marked fixed point or limit cycle."""
        from engine.analysis.commands import gait as run_gait

        summary = _call(
            run_gait,
            list(run_dirs),
            rollouts=rollouts,
            seconds=seconds,
            rho=rho,
            seed=seed,
            out=out,
            threads=_threads(threads),
        )
        for e in summary["runs"]:
            air = "n/a" if e["mean_air_time"] is None else f"{e['mean_air_time']:.3f} s"
            click.echo(f"{e['run']}: v_x {e['mean_velocity']:.3f} m/s, mean foot air time {air}, {e['attractor']}")
        click.echo("written: summary.json, gait.png, index.html")

    @cli.command()
    @_RUN
    @click.option(
        "--out",
        type=click.Path(dir_okay=False),
        default=None,
        help="Output .gif (or .mp4 with imageio-ffmpeg) [default: RUN_DIR/render.gif].",
    )
    @click.option("--seconds", default="10", show_default=True, callback=_seconds)
    @click.option("--fps", type=float, default=None, help="Frames per second [default: min(30, 1/dt)].")
    @click.option("--width", type=click.IntRange(min=16), default=480, show_default=True)
    @click.option("--height", type=click.IntRange(min=16), default=320, show_default=True)
    @_GENOME
    @_SEED
    @_THREADS
    def render(run_dir, out, seconds, fps, width, height, genome, seed, threads):
        """Render the deployed genome with MuJoCo's offscreen renderer (EGL or OSMesa)."""
        from engine.analysis.commands import render as run_render

        out = out or f"{run_dir}/render.gif"
        summary = _call(
            run_render,
            run_dir,
            out=out,
            seconds=seconds,
            genome=genome,
            seed=seed,
            fps=fps,
            width=width,
            height=height,
            threads=_threads(threads),
        )
        click.echo(json.dumps(summary))
