"""`python run.py bench evolve`: a real `evolve` against its own replayed physics, generation by
generation.

The run is an ordinary `engine.evolve.evolve` (ask, the engine's evaluation, tell, the statistics'
merge, both checkpoints with fsync, the log) into a temporary folder, with the bench's config
(the task's file, condition E, one repeat). After each generation's evaluation, before the loop
goes on, the same evaluation is run again untimed to record the actions the engine applied (its
fitness must equal the real one's, or the bench stops: the replay would not be the same
trajectories), and those trajectories are replayed on the (a*) floor (`ways.Replay`: the reset
seeds and actions written to the controls and stepped, nothing else), timed. A generation's own
time is the time between the ends of consecutive generations less what was inserted, so it is the
whole loop's, not only the rollouts'. Each generation and its replay are minutes apart at most, so
the per-generation ratios cancel most of a shared machine's drift, which the ratio of two runs
made one after the other does not. Medians over generations 2.. (the first also starts the
evaluator and compiles the kernels). Where the kernel counts it (Linux's /proc/stat), each
generation and each replay also report the share of the vCPUs' time the host took (steal), which
the threads' CPU times leave out and the wall-clock rates pay.
"""

from __future__ import annotations

import contextlib
import dataclasses
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .measure import median_interval, steal_share, stolen_seconds
from .report import interval_basis, interval_text
from .ways import Replay, engine_config, quiet_native_output, record_evaluation

_NOT_MEASURES = ("generation", "env_steps")


def _paired_backend(task: str, population: int, threads: int, seed: int, kwargs: dict):
    from engine.backends.local import LocalBackend

    class PairedBackend(LocalBackend):
        """The local backend in one process, each evaluation followed by its recorded replay."""

        def __init__(self):
            super().__init__(threads=threads, processes=1)
            self.inserted: list[tuple[float, float, float | None]] = []  # (wall, process CPU, steal)
            self.replays: list[dict] = []

        def start(self, config) -> None:
            with quiet_native_output():  # the models' compiler warnings, once per simulation
                super().start(config)

        def evaluate(self, genomes, generation, obs_norm):
            result = super().evaluate(genomes, generation, obs_norm)
            wall_start, cpu_start, steal_start = time.perf_counter(), time.process_time(), stolen_seconds()
            evaluator = self._evaluators[population]
            again = []

            def evaluate_again() -> int:
                again.append(evaluator.evaluate(genomes, generation, obs_norm))
                return again[-1].env_steps

            record_cpu = time.process_time()
            seeds, steps, split = record_evaluation(evaluator, evaluate_again, seed, generation)
            record_cpu_us = (time.process_time() - record_cpu) * 1e6 / max(again[0].env_steps, 1)
            if not np.array_equal(again[0].fitness, result.fitness, equal_nan=True):
                raise RuntimeError(f"generation {generation + 1}: the recorded evaluation differs from the real one")
            with quiet_native_output():
                replay = Replay(task, population, threads, seeds, steps, kwargs)
            try:
                replay_cpu, replay_steal = time.process_time(), stolen_seconds()
                env_steps, seconds = replay.run()
                replay_cpu = time.process_time() - replay_cpu
                replay_steal = _since(replay_steal)
            finally:
                replay.close()
            rest = split["pool_obs_reward"] + split["kernel"] + split["setup"] + split["engine_rest"]
            self.replays.append(
                dict(
                    env_steps=env_steps,
                    seconds=seconds,
                    cpu=replay_cpu,
                    lanes_physics_us=split["physics"],
                    lanes_rest_us=rest,
                    # the recorded evaluation's process CPU that no lane thread spent (main thread,
                    # Taichi's and MuJoCo's threads)
                    outside_lanes_us=record_cpu_us - split["physics"] - rest,
                    stolen=replay_steal,
                )
            )
            self.inserted.append(
                (time.perf_counter() - wall_start, time.process_time() - cpu_start, _since(steal_start))
            )
            return result

    return PairedBackend()


def _since(stolen_before: float | None) -> float | None:
    now = stolen_seconds()
    return None if now is None or stolen_before is None else now - stolen_before


def measure(
    task: str,
    population: int,
    threads: int,
    steps: int,
    generations: int,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    out: Path | None = None,
) -> dict:
    """Per generation: the real run's env-steps/s and process CPU per env-step (us), its replay's,
    and their ratios; and the medians over generations 2.. (all of them with one generation).
    The run goes to a temporary folder, or to `out` (a new folder) to keep it."""
    from engine import config as cfg
    from engine.evolve import evolve

    config = dataclasses.replace(engine_config(task, population, threads, steps, seed), generations=generations)
    config = cfg.validate(config)
    backend = _paired_backend(task, population, threads, seed, config.task.kwargs)
    ends: list[tuple[float, float]] = []
    rows: list[dict] = []

    def on_generation(progress_row) -> None:
        ends.append((time.perf_counter(), time.process_time(), stolen_seconds()))
        k = len(ends) - 2  # this generation's index: ends[0] is the run's start
        wall = ends[k + 1][0] - ends[k][0] - backend.inserted[k][0]
        cpu = ends[k + 1][1] - ends[k][1] - backend.inserted[k][1]
        env_steps = progress_row.row["env_steps"]
        replay = backend.replays[k]
        row = dict(
            generation=k + 1,
            env_steps=env_steps,
            engine=env_steps / max(wall, 1e-12),
            replay=replay["env_steps"] / max(replay["seconds"], 1e-12),
            engine_cpu_us=cpu * 1e6 / env_steps,
            replay_cpu_us=replay["cpu"] * 1e6 / replay["env_steps"],
        )
        row["lanes_rest_share"] = replay["lanes_rest_us"] / replay["lanes_physics_us"]
        # where the engine's CPU over the replay's goes, each part per us of the replay's CPU: the same
        # physics stepped in the lanes, the lanes' other work, the threads outside the lanes (these
        # three from the recorded evaluation) and the remainder (the loop's own work, drift)
        replay_us = row["replay_cpu_us"]
        row["physics_in_lanes_over_replay"] = replay["lanes_physics_us"] / replay_us - 1.0
        row["lanes_rest_over_replay"] = replay["lanes_rest_us"] / replay_us
        row["outside_lanes_over_replay"] = replay["outside_lanes_us"] / replay_us
        row["ratio"] = row["engine"] / row["replay"]
        row["cpu_ratio"] = row["engine_cpu_us"] / row["replay_cpu_us"]
        inserted_steal = backend.inserted[k][2]
        if None not in (ends[k][2], ends[k + 1][2], inserted_steal, replay["stolen"]):
            row["engine_steal"] = steal_share(ends[k + 1][2] - ends[k][2] - inserted_steal, wall)
            row["replay_steal"] = steal_share(replay["stolen"], replay["seconds"])
        rows.append(row)
        if progress:
            progress(
                f"  generation {k + 1}/{generations}: engine {row['engine']:,.0f}, replay {row['replay']:,.0f} "
                f"env-steps/s ({row['ratio']:.3f}); CPU {row['engine_cpu_us']:.1f} -> replay "
                f"{row['replay_cpu_us']:.1f} us/env-step"
            )

    with contextlib.ExitStack() as stack:
        if out is not None:  # a kept run needs no temporary folder
            folder = Path(out)
        else:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="han-bench-evolve-"))) / "run"
        ends.append((time.perf_counter(), time.process_time(), stolen_seconds()))
        evolve(config, folder, on_generation=on_generation, backend=backend)
    counted = rows[1:] if len(rows) > 1 else rows
    return dict(
        task=task,
        condition=config.condition,
        population=population,
        threads=threads,
        steps=steps,
        generations=generations,
        seed=seed,
        rows=rows,
        medians_from_generation=counted[0]["generation"],
        # every per-generation measure but the generation's number and size
        median={
            key: statistics.median(row[key] for row in counted)
            for key in rows[0]
            if key not in _NOT_MEASURES and all(key in row for row in counted)
        },
        # how well the generations pin the two target ratios down
        intervals={key: median_interval(row[key] for row in counted) for key in ("ratio", "cpu_ratio")},
    )


def _steal_cell(row: dict) -> str:
    if "engine_steal" not in row:
        return "-"
    return f"{100 * row['engine_steal']:.1f} / {100 * row['replay_steal']:.1f} %"


def format_report(report: dict) -> str:
    lines = [
        f"A real evolve against its own replayed physics: {report['task']}, condition {report['condition']}, "
        f"P = {report['population']}, {report['steps']} steps, 1 repeat, {report['threads']} threads, "
        f"{report['generations']} generations (seed {report['seed']})",
        "",
        "| generation | evolve env-steps/s | its replay (a*) | ratio | CPU us/env-step: evolve | replay | CPU ratio "
        "| lanes: all but physics | host steal: evolve / replay |",
        "|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for row in report["rows"]:
        lines.append(
            f"| {row['generation']} | {row['engine']:,.0f} | {row['replay']:,.0f} | {row['ratio']:.3f} | "
            f"{row['engine_cpu_us']:.1f} | {row['replay_cpu_us']:.1f} | {row['cpu_ratio']:.3f} | "
            f"{100 * row['lanes_rest_share']:.1f} % | {_steal_cell(row)} |"
        )
    median, first = report["median"], report["medians_from_generation"]
    lines += [
        f"| median ({first}-{report['generations']}) | {median['engine']:,.0f} | {median['replay']:,.0f} | "
        f"{median['ratio']:.3f} | {median['engine_cpu_us']:.1f} | {median['replay_cpu_us']:.1f} | "
        f"{median['cpu_ratio']:.3f} | {100 * median['lanes_rest_share']:.1f} % | {_steal_cell(median)} |",
        "",
    ]
    intervals = report.get("intervals") or {}
    if intervals.get("ratio") and intervals.get("cpu_ratio"):
        lines += [
            f"The medians' distribution-free intervals over generations {first}-{report['generations']} "
            f"({interval_basis(intervals['ratio'])}): ratio {interval_text(intervals['ratio'])}, CPU ratio "
            f"{interval_text(intervals['cpu_ratio'])}.",
            "",
        ]
    lines += [
        "evolve: the whole loop per generation (ask, evaluation, tell, statistics, checkpoints, log), "
        "less the inserted recording and replay; replay: the same generation's trajectories, physics "
        "alone, right after it. Ratios are medians of the per-generation ratios. Lanes, all but physics: "
        "the lanes' CPU outside MuJoCo's step as a share of the CPU in it, from the recorded evaluation "
        "(one run, so no drift between two runs in it). Host steal: the share of the vCPUs' time the "
        "hypervisor took during the generation and during its replay (/proc/stat; the CPU times leave it "
        "out, the rates pay it).",
        "",
        "Where the evolve's CPU over its replay's goes (medians, % of the replay's CPU; the first three from "
        "the recorded evaluation, which ran right before the replay): the same physics stepped in the lanes "
        f"{100 * median['physics_in_lanes_over_replay']:+.1f} %, the lanes' other work "
        f"{100 * median['lanes_rest_over_replay']:+.1f} %, threads outside the lanes "
        f"{100 * median['outside_lanes_over_replay']:+.1f} %; the evolve's total "
        f"{100 * (median['cpu_ratio'] - 1):+.1f} % (the rest: the loop's own work and the minutes between).",
    ]
    return "\n".join(lines)
