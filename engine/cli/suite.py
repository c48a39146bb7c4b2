"""`python run.py suite SPEC.toml --out DIR`: tasks x controllers x seeds, each cell a run folder."""

from __future__ import annotations

import time
from pathlib import Path

import click

from engine.cli import fail, int_option, isolate_private_ray


def _hms(seconds: float) -> str:
    seconds = max(0.0, float(seconds))
    hours, rest = divmod(int(round(seconds)), 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}"


def _dry_run(cells, states, rates) -> None:
    width = max(len(c.label) for c in cells)
    click.echo(
        f"{'cell':<{width}}  {'state':7} {'generations':>11} {'P x repeats x steps':>20} {'env-steps':>12} {'time':>9}"
    )
    total = left = 0.0
    for cell, state in zip(cells, states):
        c = cell.config
        seconds = cell.env_steps / rates[cell.task]
        total += seconds
        left += 0.0 if state == "done" else seconds
        shape = f"{c.strategy.population} x {c.repeats} x {c.task.steps}"
        click.echo(
            f"{cell.label:<{width}}  {state:7} {c.generations:>11} {shape:>20} {cell.env_steps:>12,} {_hms(seconds):>9}"
        )
    steps = sum(c.env_steps for c in cells)
    rate_text = ", ".join(f"{task} {rate:,.0f}" for task, rate in rates.items())
    click.echo(
        f"{len(cells)} cells, {steps:,} env-steps: {_hms(total)} at this machine's env-steps/s ({rate_text}); "
        f"{_hms(left)} left for the cells not done"
    )


def register(cli: click.Group) -> None:
    @cli.command()
    @click.argument("spec", type=click.Path(dir_okay=False))
    @click.option("--out", type=click.Path(file_okay=False), required=True, help="The suite's folder.")
    @click.option(
        "--scale",
        default=None,
        metavar="F|KEY=N,...",
        help="Cut the budget: a factor in (0, 1] for generations and seeds, or caps such as "
        "generations=100,repeats=1,seeds=3 (also population).",
    )
    @click.option("--dry-run", is_flag=True, help="List the cells with their env-steps and time; run nothing.")
    @int_option("--threads", 0, "Threads per cell for physics and kernels (0: all cores).", minimum=0)
    @click.option(
        "--backend",
        "backend_name",
        type=click.Choice(["local", "ray"]),
        default="local",
        show_default=True,
        help="local: the cells one after the other here; ray: cells run concurrently on Ray workers.",
    )
    @click.option("--ray-address", metavar="auto|HOST:PORT", help="Ray cluster (default: a private instance here).")
    @click.option("--quiet", is_flag=True, help="No per-generation progress lines.")
    def suite(spec, out, scale, dry_run, threads, backend_name, ray_address, quiet):
        """Run (or resume) the experiment suite SPEC.toml: every cell an ordinary run folder under --out;
        finished cells are skipped, a started one resumes from its checkpoint."""
        from engine import suite as st

        out = Path(out)
        try:
            parsed = st.load_spec(spec)
            scaled = st.Scale.parse(scale)
            cells = st.plan(parsed, out, scaled, threads=threads or None)
            states = [st.cell_state(c) for c in cells]
            for cell, state in zip(cells, states):
                if state != "new":
                    st.check_cell_folder(cell)
        except st.SuiteError as error:
            fail(str(error))
        if dry_run:
            _dry_run(cells, states, st.measured_rates(cells))
            return
        if backend_name == "ray":
            isolate_private_ray(ray_address)
        st.write_index(out, parsed, cells, scaled, Path(spec))
        todo = [c for c, s in zip(cells, states) if s != "done"]
        click.echo(
            f"suite {parsed.name}: {len(cells)} cells in {out} ({len(cells) - len(todo)} done), scale "
            f"{scaled.describe()}"
        )
        if backend_name == "ray":
            from engine.backends import BackendError

            try:
                summaries = st.run_suite_ray(
                    todo,
                    ray_address,
                    threads or 1,
                    on_done=lambda cell, summary: click.echo(
                        f"done {cell.label}: best fitness {summary['best_fitness']}"
                    ),
                )
            except BackendError as error:
                fail(f"{error}; finished cells are kept: run the same command again to go on", code=1)
            click.echo(f"{len(summaries)} cells run on Ray; suite index: {out / 'suite.json'}")
            return
        remaining = {id(c): c.env_steps for c in todo}
        started = time.perf_counter()

        def on_cell(index, cell, state):
            word = {"done": "skip (done)", "started": "resume", "new": "start"}[state]
            click.echo(f"[{index + 1}/{len(cells)}] {cell.label}: {word} -> {cell.path}")

        def on_generation(cell, progress):
            row = progress.row
            remaining[id(cell)] = (progress.generations - progress.generation) * (
                cell.config.strategy.population * cell.config.repeats * cell.config.task.steps
            )
            if quiet:
                return
            rate = max(row["env_steps_per_s"], 1e-9)
            best = "n/a" if row["best_fitness"] is None else f"{row['best_fitness']:.2f}"
            click.echo(
                f"  {cell.label} gen {progress.generation}/{progress.generations}  best {best}  "
                f"{rate:,.0f} env-steps/s  left: cell {_hms(row['eta_s'])}, suite "
                f"~{_hms(sum(remaining.values()) / rate)}"
            )

        try:
            st.run_suite(cells, on_cell=on_cell, on_generation=on_generation)
        except st.SuiteError as error:
            fail(str(error))
        click.echo(f"suite done in {_hms(time.perf_counter() - started)}; index: {out / 'suite.json'}")
