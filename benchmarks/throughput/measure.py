"""Measuring: interleaved rounds of the ways, per population; peak memory; start-up time."""

from __future__ import annotations

import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import loop_work
from .report import command_line
from .settings import CONDITION, MEMORY_PROBE_STEPS, ROOT, RSS_METHOD, Settings
from .threads import split_by_thread, thread_cpu
from .ways import Engine, Older, Physics, Reference, Replay, count_physics, engine_config


def peak_rss_mib() -> float:
    """This process's peak resident set so far, MiB: ru_maxrss (KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024) if sys.platform == "darwin" else peak / 1024


def peak_rss_since_exec_mib() -> float:
    """Peak resident set of this process image, MiB: VmHWM of /proc/self/status on Linux, which
    starts afresh at exec; ru_maxrss there also keeps the peak of the forked copy of the parent
    that the process was before exec (the benchmark's own, up to GBs of gymnasium envs)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return peak_rss_mib()


def _cpu_seconds() -> float:
    return time.process_time()  # user + system time of the process, all its threads


def stolen_seconds() -> float | None:
    """CPU-seconds the hypervisor has taken from this machine's vCPUs since boot, all vCPUs summed
    (the steal column of /proc/stat's first line); None where there is no such count.

    A guest kernel with paravirtual time accounting leaves stolen time out of its threads' CPU
    times, so it shows up in wall-clock rates only: the difference of two readings tells how much
    of an interval's wall the host's other work took."""
    try:
        with open("/proc/stat") as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


def steal_share(stolen: float | None, wall: float) -> float | None:
    """The share of the machine's vCPU-seconds in `wall` seconds that the host took (`stolen`
    CPU-seconds, the difference of two `stolen_seconds` readings)."""
    return None if stolen is None else stolen / (max(wall, 1e-12) * (os.cpu_count() or 1))


def median_interval(values, coverage: float = 0.9) -> dict | None:
    """A distribution-free interval for the median of what the values are draws of (rounds' or
    generations' ratios on a machine whose speed drifts): the order statistics x_(k) and
    x_(n+1-k) of the n values with the largest k whose coverage, 1 - 2 P(Bin(n, 1/2) <= k - 1), is
    at least `coverage`; k = 1 (the range) where even that falls short. Valid for independent draws
    of any continuous distribution, so it says whether n rounds pin a ratio down, e.g. to one side
    of a target. {"low", "high", "coverage", "n", "k"}; None for no values."""
    xs = sorted(float(v) for v in values)
    n = len(xs)
    if n == 0:
        return None

    def covered(k: int) -> float:
        return 1.0 - 2.0 * sum(math.comb(n, j) for j in range(k)) / 2.0**n

    k = 1
    while 2 * (k + 1) <= n + 1 and covered(k + 1) >= coverage:
        k += 1
    return {"low": xs[k - 1], "high": xs[n - k], "coverage": max(covered(k), 0.0), "n": n, "k": k}


def interleaved(
    candidates: dict[str, object], repeats: int, progress: Callable[[str], None] | None = None
) -> tuple[dict[str, list[float]], dict[str, list[float]], dict[str, list[dict]]]:
    """env-steps/s of each candidate, the process CPU time (all threads) per env-step in us and its
    split by thread (`split_by_thread`: the candidate's work threads, the rest, ended threads; us per
    env-step), each over `repeats` rounds, the order reversed every other round. The CPU time counts
    the work, not the scheduling: on a machine that other jobs load it moves much less than the
    rates do."""
    names = list(candidates)
    rates: dict[str, list[float]] = {name: [] for name in names}
    cpu: dict[str, list[float]] = {name: [] for name in names}
    by_thread: dict[str, list[dict]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            candidate = candidates[name]
            before = thread_cpu()
            cpu_start = _cpu_seconds()
            steps, seconds = candidate.run()
            total = _cpu_seconds() - cpu_start
            per = 1e6 / max(steps, 1)
            cpu[name].append(total * per)
            rates[name].append(steps / max(seconds, 1e-12))
            parts = split_by_thread(before, thread_cpu(), total, getattr(candidate, "work_threads", set()))
            if parts is not None:
                by_thread[name].append({key: value * per for key, value in parts.items()})
        if progress:
            progress(f"  round {r + 1}/{repeats}: " + ", ".join(f"{n} {rates[n][-1]:,.0f}" for n in names))
    return rates, cpu, by_thread


def priming_norm(task: str, steps: int, seed: int):
    """An observation normalizer primed by one short evaluation (as after the first generation)."""
    from engine.evaluate import Evaluator
    from engine.normalization import RunningNorm

    config = engine_config(task, 32, 1, steps, seed)
    evaluator = Evaluator(config, 32, threads=1)
    try:
        norm = RunningNorm(evaluator.obs_dim)
        genomes = np.random.default_rng([seed, 0xF]).uniform(-1, 1, (32, evaluator.genome_size))
        norm.merge(*evaluator.evaluate(genomes, 0, norm).obs_delta)
        return norm, evaluator.lanes[0].pool.dt
    finally:
        evaluator.close()


def evolved_population(run_dir: str, task: str):
    """(genomes, observation statistics) of a run folder's latest checkpoint; ValueError (one line)
    where the run is not of `task` or of condition E's genome."""
    from engine import runs
    from engine.checkpoint import load_checkpoint

    folder = Path(run_dir)
    config = runs.read_config(folder)
    if config.task.id != task:
        raise ValueError(f"a run of {config.task.id}, not of --task {task}")
    arrays, _ = load_checkpoint(folder / runs.LATEST)
    genomes = np.asarray(arrays["population"], np.float64)
    return genomes, runs.obs_norm_from(arrays, len(arrays["obs_norm/mean"]))


def measure_population(
    settings: Settings,
    population: int,
    obs_norm,
    dt: float,
    progress: Callable[[str], None] | None = None,
    genomes: np.ndarray | None = None,
) -> list[dict]:
    """One row per thread count: medians of (a)-(d) and their paired ratios."""
    from engine import config as cfg

    kwargs = cfg.resolve(task=settings.task).task.kwargs
    run_slow = settings.force_slow or population <= settings.slow_max_population
    candidates: dict[str, object] = {}
    try:
        for threads in settings.threads:
            candidates[f"physics/{threads}"] = Physics(
                settings.task, population, threads, settings.steps, settings.seed, kwargs
            )
            candidates[f"engine/{threads}"] = Engine(
                settings.task, population, threads, settings.steps, settings.seed, obs_norm, genomes
            )
        evaluator = candidates[f"engine/{settings.threads[-1]}"].evaluator
        shape = (evaluator.genome_size, evaluator.obs_dim)
        # the trajectories are the same at every thread count: record them once
        seeds, steps, cpu_split = candidates[f"engine/{settings.threads[-1]}"].record()
        for threads in settings.threads:
            candidates[f"replay/{threads}"] = Replay(settings.task, population, threads, seeds, steps, kwargs)
        if cpu_split["data_path"]:
            last = settings.threads[-1]
            candidates[f"replay-batch/{last}"] = Replay(
                settings.task, population, last, seeds, steps, kwargs, batch_path=True
            )
        last = settings.threads[-1]
        # counted on pools of their own: a counter binds outputs that every later call copies out
        counting = {
            "random": Physics(settings.task, population, last, settings.steps, settings.seed, kwargs),
            "engine": Replay(settings.task, population, last, seeds, steps, kwargs),
        }
        try:
            counts = {name: count_physics(candidate) for name, candidate in counting.items()}
        finally:
            for candidate in counting.values():
                candidate.close()
        if run_slow:
            candidates["reference"] = Reference(
                settings.task, population, settings.slow_steps, settings.seed, obs_norm, dt
            )
            candidates["older"] = Older(settings.task, population, settings.slow_steps, settings.seed, obs_norm, dt)
        # each engine between its two physics floors, so that a pair's runs are close in time
        order = [f"{kind}/{t}" for t in settings.threads for kind in ("physics", "engine", "replay", "replay-batch")]
        order = [name for name in order if name in candidates]
        candidates = {name: candidates[name] for name in order + [n for n in candidates if n not in order]}
        rates, cpu, by_thread = interleaved(candidates, settings.repeats, progress)
    finally:
        for candidate in candidates.values():
            candidate.close()
    med = {name: statistics.median(values) for name, values in rates.items()}
    cpu_med = {name: statistics.median(values) for name, values in cpu.items()}
    thread_med = {
        name: {key: statistics.median(p[key] for p in parts) for key in parts[0]}
        for name, parts in by_thread.items()
        if parts
    }

    def cpu_paired(x: str, y: str) -> float | None:
        if x not in cpu or y not in cpu:
            return None
        return statistics.median(cx / cy for cx, cy in zip(cpu[x], cpu[y]))

    def paired_interval(x: str, y: str, values: dict) -> dict | None:
        if x not in values or y not in values:
            return None
        return median_interval([vx / vy for vx, vy in zip(values[x], values[y])])

    def paired(x: str, y: str) -> float | None:
        """Median over rounds of the ratio within each round: the machine's speed drifts between
        rounds far more than between two neighbouring runs, and the pairs cancel that drift."""
        if x not in rates or y not in rates:
            return None
        return statistics.median(bx / by for bx, by in zip(rates[x], rates[y]))

    loop = loop_work.measure(settings.task, population, *shape, steps=LOOP_STEPS, seed=settings.seed)
    rows = []
    for threads in settings.threads:
        a, a_same, b = med[f"physics/{threads}"], med[f"replay/{threads}"], med[f"engine/{threads}"]
        c, d = med.get("reference"), med.get("older")
        engine = f"engine/{threads}"
        rows.append(
            dict(
                P=population,
                threads=threads,
                physics=a,
                physics_same_actions=a_same,
                engine=b,
                reference=c,
                older=d,
                b_over_a=paired(engine, f"physics/{threads}"),
                b_over_a_same=paired(engine, f"replay/{threads}"),
                b_over_c=paired(engine, "reference"),
                b_over_d=paired(engine, "older"),
                engine_us_per_individual_step=1e6 / b,
                cpu_us_per_env_step={
                    "physics": cpu_med[f"physics/{threads}"],
                    "physics_same_actions": cpu_med[f"replay/{threads}"],
                    "engine": cpu_med[f"engine/{threads}"],
                    "reference": cpu_med.get("reference"),
                    "older": cpu_med.get("older"),
                },
                cpu_engine_over_replay=cpu_paired(engine, f"replay/{threads}"),
                # how well the rounds pin the two target ratios down
                intervals={
                    "b_over_a_same": paired_interval(engine, f"replay/{threads}", rates),
                    "cpu_engine_over_replay": paired_interval(engine, f"replay/{threads}", cpu),
                },
                cpu_by_thread={
                    kind: thread_med.get(f"{kind}/{threads}")
                    for kind in ("physics", "replay", "engine", "replay-batch")
                    if f"{kind}/{threads}" in thread_med
                },
                batch_path=None
                if f"replay-batch/{threads}" not in med
                else {
                    "rate": med[f"replay-batch/{threads}"],
                    "cpu_us_per_env_step": cpu_med[f"replay-batch/{threads}"],
                    "replay_over_batch_rate": paired(f"replay/{threads}", f"replay-batch/{threads}"),
                },
                loop_work={
                    **loop,
                    "generation_steps": LOOP_STEPS,
                    # the loop's share of a generation of LOOP_STEPS-step rollouts at this engine rate
                    "share_first": loop["seconds_first"] / (population * LOOP_STEPS / b),
                    "share_late": loop["seconds_late"] / (population * LOOP_STEPS / b),
                },
                engine_cpu_split=cpu_split,
                engine_cpu_split_threads=settings.threads[-1],
                physics_counters=counts,
                ranges={
                    name: _range(values)
                    for name, values in rates.items()
                    if name
                    in (
                        f"physics/{threads}",
                        f"replay/{threads}",
                        f"engine/{threads}",
                        f"replay-batch/{threads}",
                        "reference",
                        "older",
                    )
                },
            )
        )
    return rows


#: Rollout length of the generation the loop's own work is compared with (the paper's).
LOOP_STEPS = 1000


def _range(values: list[float]) -> list[float]:
    return [min(values), max(values)]


_PROBE = """
import json, resource, sys, numpy as np
from benchmarks.throughput.measure import peak_rss_since_exec_mib
from benchmarks.throughput.ways import engine_config
from engine.evaluate import Evaluator
from engine.normalization import RunningNorm
task, population, threads, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
config = engine_config(task, population, threads, steps)
evaluator = Evaluator(config, population, threads=threads)
genomes = np.random.default_rng(0).uniform(-1, 1, (population, evaluator.genome_size))
result = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim))
print(json.dumps({"peak_rss_mib": peak_rss_since_exec_mib(), "env_steps": result.env_steps}))
"""


def memory_probe(task: str, population: int, threads: int, steps: int = MEMORY_PROBE_STEPS) -> float:
    """Peak RSS (MiB) of a fresh process that evaluates P simulations of the engine."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, task, str(population), str(threads), str(steps)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(json.loads(out.stdout.strip().splitlines()[-1])["peak_rss_mib"])


def startup_seconds(task: str) -> list[dict]:
    """Wall time of `python run.py evolve [--task T --condition E] --generations 1 --steps 1`, run
    twice each (the second run finds every kernel in Taichi's cache)."""
    commands = [[], ["--task", task, "--condition", CONDITION]]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, extra in enumerate(commands):
            times = []
            for attempt in range(2):
                start = time.perf_counter()
                subprocess.run(
                    [
                        sys.executable,
                        "run.py",
                        "evolve",
                        *extra,
                        "--generations",
                        "1",
                        "--steps",
                        "1",
                        "--quiet",
                        "--out",
                        str(Path(tmp) / f"run{k}-{attempt}"),
                    ],
                    cwd=ROOT,
                    check=True,
                    capture_output=True,
                )
                times.append(time.perf_counter() - start)
            results.append(
                {"command": " ".join(["python run.py evolve", *extra]), "first_s": times[0], "second_s": times[1]}
            )
    return results


def run(settings: Settings, progress: Callable[[str], None] | None = None) -> dict:
    """The whole benchmark; returns the report (see `format_report` and the JSON keys)."""
    import kernels

    started = time.perf_counter()
    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    stolen_start = stolen_seconds()
    if not kernels.is_initialized():
        kernels.init(threads=max(settings.threads))
    obs_norm, dt = priming_norm(settings.task, settings.steps, settings.seed)
    genomes = None
    if settings.genomes_from:
        genomes, obs_norm = evolved_population(settings.genomes_from, settings.task)
        if any(population != len(genomes) for population in settings.populations):
            raise ValueError(f"it holds {len(genomes)} genomes; use --populations {len(genomes)}")
    rows = []
    for population in settings.populations:
        if progress:
            progress(f"P = {population}")
        rows.extend(measure_population(settings, population, obs_norm, dt, progress, genomes))
    memory = []
    if settings.memory:
        for population in settings.populations:
            memory.append(
                {
                    "P": population,
                    "threads": max(settings.threads),
                    "peak_rss_mib": memory_probe(settings.task, population, max(settings.threads)),
                }
            )
    startup = startup_seconds(settings.task) if settings.startup else None
    wall = time.perf_counter() - started
    stolen_end = stolen_seconds()
    return {
        "settings": asdict(settings),
        "command": command_line(settings),
        "rows": rows,
        "memory": memory,
        "memory_method": RSS_METHOD + "; one fresh process per P building the engine's evaluator and "
        f"evaluating {MEMORY_PROBE_STEPS} steps",
        "process_peak_rss_mib": peak_rss_mib(),
        "startup": startup,
        "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "load_average": None if load_start is None else {"start": load_start, "end": os.getloadavg()[0]},
        # the share of the machine's vCPU-seconds the host took over the whole benchmark
        "host_steal": None if None in (stolen_start, stolen_end) else steal_share(stolen_end - stolen_start, wall),
        "wall_s": wall,
    }
