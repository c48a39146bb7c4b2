"""`python run.py bench`: env-steps/s of the engine against physics alone and against the peers' ways.

For each population size P, in one process, interleaved and repeated (medians; each ratio is the
median over rounds of the ratio within a round, the engine run next to its physics floors, since a
shared machine's speed drifts between rounds far more than between neighbouring runs):

(a) physics   the same simulations (the task's env pools, their raw backend; at T threads split
              as the engine's lanes: T single-threaded pools stepped by T threads, faster than one
              pool with T native threads) stepped with i.i.d. random actions, nothing else.
(a*) same     physics alone on exactly (b)'s simulations: the engine's reset seeds and the actions
              it applied (recorded in one untimed evaluation) written to the controls and stepped,
              nothing else; bit for bit the same trajectories. Smooth policy actions make the
              cheetah run and touch the ground more than i.i.d. noise does (HalfCheetah: twice
              the contacts and constraint rows, ~15 % more physics CPU per step; the report
              prints MuJoCo's counters), so b/a* is the honest "everything but the
              physics" ratio, b/a the one with random actions.
(b) engine    `Evaluator.evaluate` with HAN condition E (window 10, update_every 4, max
              normalization, float32), observation normalization and statistics, rewards and
              termination handling: a generation's rollouts as `run.py evolve` runs them. The whole
              call is timed, genome loading, seeding and resets included.
(c) reference the reference code's way: `gymnasium.make_vec(task, P, vectorization_mode="sync")`
              and the same math batched in numpy (`kernels.reference.ReferenceHebbianMLP`, float32,
              `RunningNorm` for the normalization and statistics). Single-threaded by nature.
(d) older     the older Hebbian codes' way: one `gymnasium.make` env and one numpy network
              (ReferenceHebbianMLP with population 1) per individual, the individuals' episodes run
              one after the other. Single-threaded by nature.

(a), (a*), (c) and (d) time their stepping only (resets excluded), (b) its whole call, so the
ratios lean against the engine. (c) and (d) are slow: they run fewer steps per rollout
(`slow_steps`) and only up to `slow_max_population` unless forced; rates are per env-step, so they
stay comparable. Genomes are U(-1, 1) (the initial distribution) everywhere. Besides wall-clock
rates the report gives the process CPU time per env-step of each way: on a machine that other jobs
load, the rates move with the scheduling, the CPU time much less.

Peak memory: the resident-set peak (VmHWM, see `peak_rss_since_exec_mib`) of a fresh
process that builds the engine's evaluator for P simulations and runs a short evaluation, one
process per P, so each figure is that population's alone; plus the peak of the benchmark process
itself. Start-up: wall time of `python run.py evolve --generations 1 --steps 1`, with the default
config and with the task's condition E config, each run twice, the second with a warm Taichi
cache; it bounds the time to the first generation's rollouts from above (it also includes the
1-step rollout, the checkpoint and the exit).
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TASK = "HalfCheetah-v5"
DEFAULT_POPULATIONS = (128, 512, 2048, 8192)
DEFAULT_THREADS = (1, 2)
DEFAULT_STEPS = 100
DEFAULT_SLOW_STEPS = 20
DEFAULT_REPEATS = 3
DEFAULT_SLOW_MAX_POPULATION = 512
ACTION_BATCHES = 16  # distinct random action batches cycled through by (a), drawn before timing
CONDITION = "E"
MEMORY_PROBE_STEPS = 20
RSS_METHOD = (
    "peak resident set: VmHWM of /proc/self/status for the fresh per-P processes (ru_maxrss would "
    "count the forked parent's pages), resource.getrusage(RUSAGE_SELF).ru_maxrss for this process"
)


@dataclass
class Settings:
    task: str = DEFAULT_TASK
    populations: tuple[int, ...] = DEFAULT_POPULATIONS
    threads: tuple[int, ...] = DEFAULT_THREADS
    steps: int = DEFAULT_STEPS
    """Steps per rollout of (a) and (b)."""
    slow_steps: int = DEFAULT_SLOW_STEPS
    """Steps per rollout of (c) and (d)."""
    repeats: int = DEFAULT_REPEATS
    slow_max_population: int = DEFAULT_SLOW_MAX_POPULATION
    """(c) and (d) run only for P up to this, unless force_slow."""
    force_slow: bool = False
    memory: bool = True
    """Measure each P's peak memory in a fresh process."""
    startup: bool = True
    """Measure the start-up time of `run.py evolve`."""
    seed: int = 0


# -- helpers ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def quiet_native_output():
    """Silence stdout and stderr at the file-descriptor level (MuJoCo's C warnings, e.g. Gymnasium's
    HalfCheetah XML compiling with the deprecated settotalmass once per env)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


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


def engine_config(task: str, population: int, threads: int, steps: int, seed: int = 0):
    """The benchmark's run config: the task's file, condition E, one rollout per individual."""
    from engine import config as cfg

    return cfg.resolve(
        task=task,
        condition=CONDITION,
        options={
            "repeats": 1,
            "threads": threads,
            "seed": seed,
            "task": {"steps": steps},
            "strategy": {"population": max(2, population)},
        },
    )


def network_settings(config, dt: float) -> dict:
    from engine import config as cfg

    policy = config.policy
    return dict(
        window=policy.window,
        update_every=cfg.update_every(policy, dt),
        normalization=policy.normalization,
        clip=policy.clip,
        rule=policy.rule,
        eta=policy.eta,
    )


# -- the four ways ---------------------------------------------------------------------------------
class _SplitPools:
    """P simulations as the engine's lanes hold them (`engine.evaluate.lane_bounds`): one
    single-threaded pool per thread, each stepped by its own Python thread (the caller's runs the
    first). Measured faster than one pool with `threads` native threads, which meet at a barrier on
    every step (and burn CPU waiting there on a loaded machine), so it is the stricter floor."""

    def __init__(self, task: str, population: int, threads: int, kwargs: dict):
        import envs
        from engine.evaluate import lane_bounds

        self.bounds = lane_bounds(population, threads)
        self.pools = []
        try:
            for start, stop in self.bounds:
                self.pools.append(envs.make_pool(task, stop - start, threads=1, **kwargs))
        except BaseException:
            self.close()
            raise
        self.executor = ThreadPoolExecutor(len(self.pools) - 1) if len(self.pools) > 1 else None

    def timed(self, work: Callable[[int], int]) -> tuple[int, float]:
        """Run work(k) for every pool k in parallel; (total env-steps, seconds)."""
        start = time.perf_counter()
        futures = [self.executor.submit(work, k) for k in range(1, len(self.pools))]
        env_steps = work(0)
        env_steps += sum(future.result() for future in futures)
        return env_steps, time.perf_counter() - start

    def close(self) -> None:
        if getattr(self, "executor", None) is not None:
            self.executor.shutdown(wait=True)
            self.executor = None
        for pool in self.pools:
            pool.close()
        self.pools = []


#: MuJoCo's per-simulation counters that set the cost of a step: active contacts, constraint rows
#: and the main island's solver iterations (read after each env-step, i.e. its last mj_step).
PHYSICS_COUNTERS = ("ncon", "nefc", "solver_niter")


class _Counters:
    """Sums of PHYSICS_COUNTERS over the simulations and steps of one untimed pass."""

    def __init__(self):
        self.sums = dict.fromkeys(PHYSICS_COUNTERS, 0.0)
        self.samples = 0

    def add(self, sims, ids) -> None:
        for name in PHYSICS_COUNTERS:
            values = sims.array(name)
            values = values[:, 0] if values.ndim == 2 else values
            self.sums[name] += float(values.sum() if ids is None else values[ids].sum())
        self.samples += sims.num_envs if ids is None else len(ids)

    def means(self) -> dict:
        return {name: total / max(self.samples, 1) for name, total in self.sums.items()}


def count_physics(candidate) -> dict:
    """One untimed pass of a Physics or Replay candidate with the counters read after every step."""
    counters = [_Counters() for _ in candidate.split.pools]
    candidate.run(counters)
    merged = _Counters()
    for c in counters:
        for name in PHYSICS_COUNTERS:
            merged.sums[name] += c.sums[name]
        merged.samples += c.samples
    return merged.means()


class Physics:
    """(a) the pools' raw backend: random controls in, task.apply_actions (frame_skip mj_steps) out."""

    def __init__(self, task: str, population: int, threads: int, steps: int, seed: int, kwargs: dict):
        self.split = _SplitPools(task, population, threads, kwargs)
        self.steps, self.population, self.seed = steps, population, seed
        rng = np.random.default_rng([seed, population, 0xA])
        pool = self.split.pools[0]
        low, high = pool.action_low.astype(np.float64), pool.action_high.astype(np.float64)
        batches = [rng.uniform(low, high, (population, pool.act_dim)) for _ in range(ACTION_BATCHES)]
        self.actions = [[np.ascontiguousarray(b[start:stop]) for b in batches] for start, stop in self.split.bounds]

    def run(self, counters: list | None = None) -> tuple[int, float]:
        for (start, stop), pool in zip(self.split.bounds, self.split.pools):
            pool.reset(np.arange(start, stop) + self.seed)

        def work(k: int) -> int:
            pool, actions = self.split.pools[k], self.actions[k]
            task, sims = pool.task, pool.sims
            counter = None if counters is None else counters[k]
            for t in range(self.steps):
                task.apply_actions(sims, actions[t % ACTION_BATCHES], None)
                if counter is not None:
                    counter.add(sims, None)
            return pool.num_envs * self.steps

        return self.split.timed(work)

    def close(self) -> None:
        self.split.close()


class Engine:
    """(b) the engine's full evaluation of one generation."""

    GENERATION = 1

    def __init__(self, task: str, population: int, threads: int, steps: int, seed: int, obs_norm):
        from engine.evaluate import Evaluator

        self.config = engine_config(task, population, threads, steps, seed)
        self.evaluator = Evaluator(self.config, population, threads=threads)
        rng = np.random.default_rng([seed, population, 0xB])
        self.genomes = rng.uniform(-1.0, 1.0, (population, self.evaluator.genome_size))
        self.obs_norm = obs_norm

    def run(self) -> tuple[int, float]:
        start = time.perf_counter()
        result = self.evaluator.evaluate(self.genomes, self.GENERATION, self.obs_norm)
        return result.env_steps, time.perf_counter() - start

    def record(self) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray | None]], dict]:
        """Run the evaluation once (untimed) and return its env seeds, per step the actions it
        stepped the simulations with ((float32 (n, act_dim), global ids or None for all)), and where
        its CPU time went: us per env-step of each lane thread's time (`time.thread_time`) in the
        physics (the backend's step), in the rest of `Pool.step` (observations, rewards, flags), in
        the policy kernel, in the once-per-rollout setup (env resets with Gymnasium's seeding,
        genome loading, W0 draws; it shrinks with the rollout length) and in everything else
        (normalization, statistics, bookkeeping), summed over the lanes."""
        from engine.evaluate import _ENV_STREAM, rollout_seeds

        lanes = self.evaluator.lanes
        records: list[list] = [[] for _ in lanes]
        clocks = [dict(physics=0.0, pool=0.0, kernel=0.0, setup=0.0, lane=0.0) for _ in lanes]

        def clocked(fn, clock, key):
            def timed(*args, **kwargs):
                start = time.thread_time()
                try:
                    return fn(*args, **kwargs)
                finally:
                    clock[key] += time.thread_time() - start

            return timed

        for lane, record, clock in zip(lanes, records, clocks):
            pool_step = clocked(lane.pool.step, clock, "pool")

            def step(actions, ids=None, _step=pool_step, _record=record):
                _record.append((np.array(actions, np.float32), None if ids is None else np.array(ids)))
                return _step(actions, ids)

            # instance attributes shadowing the methods, removed below
            lane.pool.step = step
            lane.pool.sims.step = clocked(lane.pool.sims.step, clock, "physics")
            lane.policy.step = clocked(lane.policy.step, clock, "kernel")
            lane.pool.reset = clocked(lane.pool.reset, clock, "setup")
            lane.policy.reset = clocked(lane.policy.reset, clock, "setup")
            lane.policy.set_genomes = clocked(lane.policy.set_genomes, clock, "setup")
            lane.run = clocked(lane.run, clock, "lane")
        try:
            result_steps, _ = self.run()
        finally:
            for lane in lanes:
                del lane.pool.step, lane.pool.sims.step, lane.policy.step, lane.run
                del lane.pool.reset, lane.policy.reset, lane.policy.set_genomes
        per = 1e6 / max(result_steps, 1)
        physics = sum(c["physics"] for c in clocks)
        pool_rest = sum(c["pool"] for c in clocks) - physics
        kernel = sum(c["kernel"] for c in clocks)
        setup = sum(c["setup"] for c in clocks)
        other = sum(c["lane"] for c in clocks) - physics - pool_rest - kernel - setup
        cpu_split = {
            "physics": physics * per,
            "pool_obs_reward": pool_rest * per,
            "kernel": kernel * per,
            "setup": setup * per,
            "engine_rest": other * per,
        }
        steps = []
        for t in range(max(len(record) for record in records)):
            parts = [(lane, record[t]) for lane, record in zip(lanes, records) if t < len(record)]
            if len(parts) == len(lanes) and all(ids is None for _, (_, ids) in parts):
                steps.append((np.concatenate([a for _, (a, _) in parts]), None))
                continue
            ids = np.concatenate([lane.start + (np.arange(lane.n) if i is None else i) for lane, (_, i) in parts])
            steps.append((np.concatenate([a for _, (a, _) in parts]), ids))
        seeds = rollout_seeds(
            self.config.seed, self.GENERATION, np.arange(self.evaluator.num_individuals), 1, _ENV_STREAM
        )
        return seeds, steps, cpu_split

    def close(self) -> None:
        self.evaluator.close()


class Replay:
    """(a*) physics alone on exactly (b)'s simulations: the engine's reset seeds and the actions it
    applied (recorded from one evaluation) written to the controls and stepped, nothing else; bit
    for bit the same trajectories, so b/a* is the cost of everything but the physics."""

    def __init__(self, task: str, population: int, threads: int, seeds: np.ndarray, steps: list, kwargs: dict):
        self.split = _SplitPools(task, population, threads, kwargs)
        self.seeds = seeds
        self.steps = [[] for _ in self.split.pools]  # per pool: (actions, local ids or None)
        for actions, ids in steps:
            for k, (start, stop) in enumerate(self.split.bounds):
                if ids is None:
                    self.steps[k].append((actions[start:stop], None))
                    continue
                lo, hi = np.searchsorted(ids, [start, stop])
                if hi > lo:
                    local = ids[lo:hi] - start
                    self.steps[k].append((actions[lo:hi], None if len(local) == stop - start else local))

    def run(self, counters: list | None = None) -> tuple[int, float]:
        for (start, stop), pool in zip(self.split.bounds, self.split.pools):
            pool.reset(self.seeds[start:stop])

        def work(k: int) -> int:
            pool = self.split.pools[k]
            task, sims, env_steps = pool.task, pool.sims, 0
            counter = None if counters is None else counters[k]
            for actions, ids in self.steps[k]:
                task.apply_actions(sims, actions, ids)
                env_steps += len(actions)
                if counter is not None:
                    counter.add(sims, ids)
            return env_steps

        return self.split.timed(work)

    def close(self) -> None:
        self.split.close()


def _numpy_network(config, obs_dim: int, act_dim: int, dt: float, population: int):
    """The engine's HAN (same sizes and condition) as the numpy twin, float32."""
    from engine.policies import resolved_hidden
    from kernels.reference import ReferenceHebbianMLP

    sizes = (obs_dim, resolved_hidden(config.policy, obs_dim, act_dim), act_dim)
    return ReferenceHebbianMLP(sizes, population, dtype="float32", **network_settings(config, dt))


class Reference:
    """(c) gymnasium.make_vec(sync) + the HAN batched in numpy, normalization and statistics included."""

    def __init__(self, task: str, population: int, steps: int, seed: int, obs_norm, dt: float):
        import gymnasium

        import envs  # noqa: F401  (registers the han/ tasks with Gymnasium)

        self.config = config = engine_config(task, population, 1, steps, seed)
        with quiet_native_output():
            self.vec = gymnasium.make_vec(task, num_envs=population, vectorization_mode="sync", **config.task.kwargs)
        obs_dim = self.vec.single_observation_space.shape[0]
        act_dim = self.vec.single_action_space.shape[0]
        self.net = _numpy_network(config, obs_dim, act_dim, dt, population)
        self.net.set_genomes(
            np.random.default_rng([seed, population, 0xC]).uniform(-1.0, 1.0, (population, self.net.genome_size))
        )
        self.steps, self.population, self.seed, self.obs_norm = steps, population, seed, obs_norm

    def run(self) -> tuple[int, float]:
        from engine.normalization import RunningNorm

        config, net, vec, norm = self.config, self.net, self.vec, self.obs_norm
        clip, obs_clip = config.task.action_clip, config.obs_clip or None
        net.reset(seed=self.seed)
        obs, _ = vec.reset(seed=self.seed)
        start = time.perf_counter()
        seen = RunningNorm(obs.shape[1])
        returns = np.zeros(self.population)
        alive = np.ones(self.population, bool)
        env_steps = 0
        for _ in range(self.steps):
            seen.update(obs if alive.all() else obs[alive])
            actions = np.clip(net.step(norm.normalize(obs, clip=obs_clip)), -clip, clip)
            obs, reward, terminated, truncated, _ = vec.step(actions)
            env_steps += int(alive.sum())
            returns += np.where(alive, reward, 0.0)
            alive &= ~terminated
            if not alive.any():
                break
        return env_steps, time.perf_counter() - start

    def close(self) -> None:
        self.vec.close()


class Older:
    """(d) one gymnasium.make env and one numpy network per individual, the episodes in turn."""

    def __init__(self, task: str, population: int, steps: int, seed: int, obs_norm, dt: float):
        import gymnasium

        import envs  # noqa: F401

        self.config = config = engine_config(task, population, 1, steps, seed)
        with quiet_native_output():
            self.envs = [gymnasium.make(task, **config.task.kwargs) for _ in range(population)]
        obs_dim = self.envs[0].observation_space.shape[0]
        act_dim = self.envs[0].action_space.shape[0]
        rng = np.random.default_rng([seed, population, 0xD])
        self.nets = [_numpy_network(config, obs_dim, act_dim, dt, 1) for _ in range(population)]
        for net in self.nets:
            net.set_genomes(rng.uniform(-1.0, 1.0, (1, net.genome_size)))
        self.steps, self.seed, self.obs_norm = steps, seed, obs_norm

    def run(self) -> tuple[int, float]:
        from engine.normalization import RunningNorm

        config, norm = self.config, self.obs_norm
        clip, obs_clip = config.task.action_clip, config.obs_clip or None
        env_steps, seconds = 0, 0.0
        for i, (env, net) in enumerate(zip(self.envs, self.nets)):
            net.reset(seed=self.seed + i)
            obs, _ = env.reset(seed=self.seed + i)
            start = time.perf_counter()
            seen = RunningNorm(obs.shape[0])
            episode_return = 0.0
            for _ in range(self.steps):
                seen.update(obs[None])
                action = np.clip(net.step(norm.normalize(obs[None], clip=obs_clip))[0], -clip, clip)
                obs, reward, terminated, truncated, _ = env.step(action)
                env_steps += 1
                episode_return += reward
                if terminated:
                    break
            seconds += time.perf_counter() - start
        return env_steps, seconds

    def close(self) -> None:
        for env in self.envs:
            env.close()


# -- measuring -------------------------------------------------------------------------------------
def _cpu_seconds() -> float:
    return time.process_time()  # user + system time of the process, all its threads


def interleaved(
    candidates: dict[str, object], repeats: int, progress: Callable[[str], None] | None = None
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """env-steps/s of each candidate and the process CPU time (all threads) per env-step in us, each
    over `repeats` rounds, the order reversed every other round. The CPU time counts the work, not
    the scheduling: on a machine that other jobs load it moves much less than the rates do."""
    names = list(candidates)
    rates: dict[str, list[float]] = {name: [] for name in names}
    cpu: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            cpu_start = _cpu_seconds()
            steps, seconds = candidates[name].run()
            cpu[name].append((_cpu_seconds() - cpu_start) / max(steps, 1) * 1e6)
            rates[name].append(steps / max(seconds, 1e-12))
        if progress:
            progress(f"  round {r + 1}/{repeats}: " + ", ".join(f"{n} {rates[n][-1]:,.0f}" for n in names))
    return rates, cpu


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


def measure_population(
    settings: Settings, population: int, obs_norm, dt: float, progress: Callable[[str], None] | None = None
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
                settings.task, population, threads, settings.steps, settings.seed, obs_norm
            )
        # the trajectories are the same at every thread count: record them once
        seeds, steps, cpu_split = candidates[f"engine/{settings.threads[-1]}"].record()
        for threads in settings.threads:
            candidates[f"replay/{threads}"] = Replay(settings.task, population, threads, seeds, steps, kwargs)
        last = settings.threads[-1]
        counts = {
            "random": count_physics(candidates[f"physics/{last}"]),
            "engine": count_physics(candidates[f"replay/{last}"]),
        }
        if run_slow:
            candidates["reference"] = Reference(
                settings.task, population, settings.slow_steps, settings.seed, obs_norm, dt
            )
            candidates["older"] = Older(settings.task, population, settings.slow_steps, settings.seed, obs_norm, dt)
        # each engine between its two physics floors, so that a pair's runs are close in time
        order = [f"{kind}/{t}" for t in settings.threads for kind in ("physics", "engine", "replay")]
        candidates = {name: candidates[name] for name in order + [n for n in candidates if n not in order]}
        rates, cpu = interleaved(candidates, settings.repeats, progress)
    finally:
        for candidate in candidates.values():
            candidate.close()
    med = {name: statistics.median(values) for name, values in rates.items()}
    cpu_med = {name: statistics.median(values) for name, values in cpu.items()}

    def paired(x: str, y: str) -> float | None:
        """Median over rounds of the ratio within each round: the machine's speed drifts between
        rounds far more than between two neighbouring runs, and the pairs cancel that drift."""
        if x not in rates or y not in rates:
            return None
        return statistics.median(bx / by for bx, by in zip(rates[x], rates[y]))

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
                engine_cpu_split=cpu_split,
                engine_cpu_split_threads=settings.threads[-1],
                physics_counters=counts,
                ranges={
                    name: _range(values)
                    for name, values in rates.items()
                    if name in (f"physics/{threads}", f"replay/{threads}", f"engine/{threads}", "reference", "older")
                },
            )
        )
    return rows


def _range(values: list[float]) -> list[float]:
    return [min(values), max(values)]


_PROBE = """
import json, resource, sys, numpy as np
from engine.throughput import engine_config, peak_rss_since_exec_mib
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
    if not kernels.is_initialized():
        kernels.init(threads=max(settings.threads))
    obs_norm, dt = priming_norm(settings.task, settings.steps, settings.seed)
    rows = []
    for population in settings.populations:
        if progress:
            progress(f"P = {population}")
        rows.extend(measure_population(settings, population, obs_norm, dt, progress))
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
        "wall_s": time.perf_counter() - started,
    }


def command_line(settings: Settings) -> str:
    default = Settings()
    parts = ["python run.py bench"]
    if settings.task != default.task:
        parts.append(f"--task {settings.task}")
    for name in ("populations", "threads"):
        value = getattr(settings, name)
        if tuple(value) != tuple(getattr(default, name)):
            parts.append(f"--{name} {','.join(map(str, value))}")
    for name in ("steps", "slow_steps", "repeats", "slow_max_population"):
        if getattr(settings, name) != getattr(default, name):
            parts.append(f"--{name.replace('_', '-')} {getattr(settings, name)}")
    for flag, on in (
        ("--force-slow", settings.force_slow),
        ("--no-memory", not settings.memory),
        ("--no-startup", not settings.startup),
    ):
        if on:
            parts.append(flag)
    return " ".join(parts)


def _rate(value) -> str:
    return "-" if value is None else f"{value:,.0f}"


def _share(value, base) -> str:
    return f"{value / base:.1%}" if base else "-"


def _over(value, base) -> str:
    return f"{value / base - 1:+.1%}" if base else "-"


def _cpu(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def _ratio(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def format_report(report: dict) -> str:
    s = report["settings"]
    lines = [
        f"{s['task']}, HAN condition {CONDITION} (window 10, update_every 4, max-norm, float32), "
        f"env-steps/s, median of {s['repeats']} interleaved repeats (ratios: median of the "
        f"per-round ratios); {report['cpus']} CPUs",
        f"(a) physics alone and (b) engine: {s['steps']}-step rollouts; (c) make_vec + numpy and (d) per-individual "
        f"gymnasium + numpy: {s['slow_steps']}-step rollouts"
        + ("" if s["force_slow"] else f", P <= {s['slow_max_population']} only"),
        "(a) random actions; (a*) the engine's own actions replayed on the same reset states, i.e. exactly "
        "(b)'s simulations",
        f"{'P':>6} {'thr':>3} {'(a) physics':>11} {'(a*) same':>10} {'(b) engine':>10} {'(c) ref':>8} "
        f"{'(d) older':>9} {'b/a':>5} {'b/a*':>5} {'b/c':>5} {'b/d':>6} {'us/indiv-step':>13}",
    ]
    for row in report["rows"]:
        lines.append(
            f"{row['P']:>6} {row['threads']:>3} {_rate(row['physics']):>11} "
            f"{_rate(row['physics_same_actions']):>10} {_rate(row['engine']):>10} "
            f"{_rate(row['reference']):>8} {_rate(row['older']):>9} {_ratio(row['b_over_a']):>5} "
            f"{_ratio(row['b_over_a_same']):>5} {_ratio(row['b_over_c']):>5} {_ratio(row['b_over_d']):>6} "
            f"{row['engine_us_per_individual_step']:>13.2f}"
        )
    lines.append("CPU time per env-step (us, process total over all threads; the work, whatever the load):")
    for row in report["rows"]:
        c = row["cpu_us_per_env_step"]
        lines.append(
            f"{row['P']:>6} {row['threads']:>3}  (a) {c['physics']:.2f}  (a*) {c['physics_same_actions']:.2f}  "
            f"(b) {c['engine']:.2f}  (c) {_cpu(c['reference'])}  (d) {_cpu(c['older'])}  "
            f"engine work over its physics: {_over(c['engine'], c['physics_same_actions'])}"
        )
    lines.append(
        "where (b)'s CPU goes (one untimed evaluation, each lane thread's CPU time, us per env-step): "
        "physics | rest of Pool.step (obs, reward, flags) | policy kernel | per-rollout setup (resets, "
        "genomes, W0) | rest of the engine"
    )
    for row in report["rows"]:
        if row["threads"] != row["engine_cpu_split_threads"]:
            continue
        split = row["engine_cpu_split"]
        physics = split["physics"]
        parts = ("pool_obs_reward", "kernel", "setup", "engine_rest")
        lines.append(
            f"{row['P']:>6} {row['threads']:>3}  {physics:.2f} | "
            + " | ".join(f"{split[k]:.2f} ({_share(split[k], physics)})" for k in parts)
            + f"; all but physics {_share(sum(split[k] for k in parts), physics)} of physics"
        )
    lines.append(
        "why (a*) costs more than (a): MuJoCo's counters after each env-step (one untimed pass each), "
        "random actions -> the engine's actions"
    )
    for row in report["rows"]:
        if row["threads"] != row["engine_cpu_split_threads"] or "physics_counters" not in row:
            continue
        r, e = row["physics_counters"]["random"], row["physics_counters"]["engine"]
        lines.append(
            f"{row['P']:>6}      contacts {r['ncon']:.2f} -> {e['ncon']:.2f}, constraint rows "
            f"{r['nefc']:.1f} -> {e['nefc']:.1f}, solver iterations {r['solver_niter']:.2f} -> "
            f"{e['solver_niter']:.2f}"
        )
    load = report.get("load_average")
    if load:
        lines.append(f"load average (1 min) at start {load['start']:.2f}, at end {load['end']:.2f}")
    if report["memory"]:
        lines.append(
            "peak memory of the engine, P simulations with their networks, a fresh process each "
            "(VmHWM): " + ", ".join(f"P={m['P']}: {m['peak_rss_mib']:.0f} MiB" for m in report["memory"])
        )
    lines.append(
        f"peak memory of this benchmark process (ru_maxrss; (c) and (d) hold ~1 MiB per gymnasium env): "
        f"{report['process_peak_rss_mib']:.0f} MiB"
    )
    for entry in report["startup"] or []:
        lines.append(
            f"start-up to the end of generation 1 (1 step), `{entry['command']} --generations 1 --steps 1`:"
            f" {entry['first_s']:.1f} s first run, {entry['second_s']:.1f} s second run (warm cache)"
        )
    lines.append(f"command: {report['command']}   ({report['wall_s']:.0f} s)")
    return "\n".join(lines)
