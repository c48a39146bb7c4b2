"""The ways (a) physics, (a*) replay, (b) engine, (c) reference and (d) older of evaluating a
population, each a candidate with `run()` -> (env-steps, seconds); see `benchmarks.throughput`."""

from __future__ import annotations

import bisect
import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .settings import ACTION_BATCHES, CONDITION
from .threads import split_by_thread, thread_cpu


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
def chunk_bounds(population: int, threads: int, per_thread: int = 4, smallest: int = 32) -> list[tuple[int, int]]:
    """The floors' [start, stop) chunks of simulations: about `per_thread` chunks per thread, none
    smaller than `smallest` simulations (fewer chunks where P is small), as even as can be. Not
    finer: every pool step has a fixed cost, larger on the one-MjData path (Ant: with 16-simulation
    chunks the floor's CPU per env-step came out 0.6 % above the engine's own)."""
    chunks = max(1, min(threads * per_thread, population // smallest))
    bounds = np.linspace(0, population, chunks + 1).round().astype(int)
    return [(int(start), int(stop)) for start, stop in zip(bounds[:-1], bounds[1:]) if stop > start]


class _SplitPools:
    """P simulations as chunks of a few dozen, one single-threaded pool each, that `threads` Python
    threads (the caller's among them) take from a shared queue, each chunk's whole rollout at a time.

    Why not the engine's split (one pool per thread): a thread that never blocks stays on its CPU,
    and when the CPUs do not run at the same speed (a VM whose host shares a core, frequency
    steps) the slowest one sets the wall time of a static split. Measured here: the same 256
    HalfCheetah simulations stepped alone took 51-71 us of CPU per env-step from one second to the
    next, and in a static two-thread replay one thread needed 40 % more CPU than the other, while the
    engine's lanes, which hand the GIL back and forth and so migrate between CPUs, stayed even;
    that is how the engine could beat its own replay (b/a* 1.28). Taking chunks from a queue, the
    faster CPU does more of them: the floor no schedule of the same simulations can beat (but for the
    last chunk's tail, 1/(4 x threads) of the work at most), whatever the CPUs do."""

    def __init__(self, task: str, population: int, threads: int, kwargs: dict):
        import envs

        self.threads = max(1, min(threads, population))
        self.bounds = chunk_bounds(population, self.threads)
        self.pools = []
        try:
            for start, stop in self.bounds:
                # the engine's variants: the repeat index, and the benchmark runs one repeat
                variants = np.zeros(stop - start, int)
                self.pools.append(envs.make_pool(task, stop - start, threads=1, variants=variants, **kwargs))
        except BaseException:
            self.close()
            raise
        self.executor = ThreadPoolExecutor(self.threads - 1) if self.threads > 1 else None
        self.work_threads: set[int] = set()

    def timed(self, work: Callable[[int], int]) -> tuple[int, float]:
        """Run work(k) for every chunk k, the threads taking chunks in turn; (env-steps, seconds)."""
        chunks = iter(range(len(self.pools)))
        lock = threading.Lock()

        def drain() -> int:
            self.work_threads.add(threading.get_native_id())
            env_steps = 0
            while True:
                with lock:
                    k = next(chunks, None)
                if k is None:
                    return env_steps
                env_steps += work(k)

        start = time.perf_counter()
        futures = [self.executor.submit(drain) for _ in range(self.threads - 1)] if self.executor else []
        env_steps = drain()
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

    def bind(self, sims) -> None:
        """Register the counters as outputs before the pass: both backends copy an output out
        after the calls that follow its binding."""
        for name in PHYSICS_COUNTERS:
            sims.array(name)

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
    for counter, pool in zip(counters, candidate.split.pools):
        counter.bind(pool.sims)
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

    @property
    def work_threads(self) -> set[int]:
        return self.split.work_threads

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

    def __init__(
        self,
        task: str,
        population: int,
        threads: int,
        steps: int,
        seed: int,
        obs_norm,
        genomes: np.ndarray | None = None,
    ):
        from engine.evaluate import Evaluator

        self.config = engine_config(task, population, threads, steps, seed)
        self.evaluator = Evaluator(self.config, population, threads=threads)
        if genomes is None:
            rng = np.random.default_rng([seed, population, 0xB])
            genomes = rng.uniform(-1.0, 1.0, (population, self.evaluator.genome_size))
        self.genomes = genomes
        self.obs_norm = obs_norm
        self.work_threads: set[int] = set()
        for lane in self.evaluator.lanes:
            lane.run = self._noting_thread(lane.run)

    def _noting_thread(self, run):
        def noted(*args, **kwargs):
            self.work_threads.add(threading.get_native_id())
            return run(*args, **kwargs)

        return noted

    def run(self) -> tuple[int, float]:
        start = time.perf_counter()
        result = self.evaluator.evaluate(self.genomes, self.GENERATION, self.obs_norm)
        return result.env_steps, time.perf_counter() - start

    def record(self) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray | None]], dict]:
        """Run the evaluation twice (untimed) and return what `record_evaluation` gives of the second:
        the first draws what the timed rounds reuse (W0, fixed per slot or per generation), so the
        split is of the evaluation the rounds time (the same trajectories)."""
        self.run()
        return record_evaluation(self.evaluator, lambda: self.run()[0], self.config.seed, self.GENERATION)

    def close(self) -> None:
        self.evaluator.close()


def has_helper_threads(lanes) -> bool:
    """Whether the evaluator's lanes step their batches on helper threads too (`Evaluator`'s
    physics_threads > 1): then the CPU outside the lanes' threads is their physics."""
    return any(lane.pool.threads > 1 for lane in lanes)


def record_evaluation(
    evaluator, evaluate: Callable[[], int], seed: int, generation: int
) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray | None]], dict]:
    """Run `evaluate` once (one evaluation by `evaluator`, returning its env-steps; untimed) and
    return the evaluation's env seeds, per step the actions it stepped the simulations with
    ((float32 (n, act_dim), global ids or None for all)), and where its CPU time went: us per
    env-step of each lane thread's time (`time.thread_time`) in the physics (the backend's step),
    in the rest of `Pool.step` (observations, rewards, flags), in the policy kernel, in the
    once-per-rollout setup (env resets with Gymnasium's seeding, genome loading, W0 draws; it
    shrinks with the rollout length) and in everything else (normalization, statistics,
    bookkeeping), summed over the lanes; and the part of the lanes' time that holds the GIL (all but
    MuJoCo's own stepping, which releases it: `mj_step` and `mj_rnePostConstraint` on the
    one-MjData-per-simulation path, the batch's step otherwise), in all and per lane as a share of
    the lane's time. The CPU of the threads other than the lanes' (/proc's counters where there
    are, else the process's CPU less the lanes') is physics where the lanes' batches have helper
    threads (`Evaluator`'s physics_threads > 1), reported apart as `physics_helpers`, a lane's GIL
    share counting an even part of it; else it is the rest of the engine's. One repeat per
    individual (the benchmark's configs)."""
    import mujoco

    from engine.evaluate import _ENV_STREAM, rollout_seeds
    from envs.pool import parts_of
    from envs.simulators import DataSimulations

    lanes = evaluator.lanes
    records: list[list] = [[] for _ in lanes]
    clocks = [dict(physics=0.0, pool=0.0, kernel=0.0, setup=0.0, lane=0.0, native=0.0) for _ in lanes]
    by_thread: dict[int, dict] = {}

    def clocked(fn, clock, key):
        def timed(*args, **kwargs):
            start = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                clock[key] += time.thread_time() - start

        return timed

    def thread_clocked(fn, key):
        """fn timed into clock[key] of the lane whose thread calls it: MuJoCo's calls ("native"),
        and a pool part's physics ("physics"; a lane that has finished steps parts of the others'
        `SplitPool`s)."""

        def timed(*args, **kwargs):
            start = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                clock = by_thread.get(threading.get_ident())
                if clock is not None:
                    clock[key] += time.thread_time() - start

        return timed

    data_path = any(isinstance(part.sims, DataSimulations) for lane in lanes for part in parts_of(lane.pool))

    def helping(fn):
        """A finished lane's thread stepping the others' pool parts or simulations
        (`IdleThreads.finish_and_help`): its CPU there counts as that lane's and as pool work (a
        part's physics is timed as physics inside; on the one-MjData path its MuJoCo calls are)."""

        def timed(*args, **kwargs):
            clock = by_thread.get(threading.get_ident())
            start, native = time.thread_time(), clock["native"] if clock is not None else 0.0
            try:
                return fn(*args, **kwargs)
            finally:
                if clock is not None:
                    spent = time.thread_time() - start
                    clock["lane"] += spent
                    clock["pool"] += spent
                    if data_path:
                        clock["physics"] += clock["native"] - native

        return timed

    lane_threads: set[int] = set()
    saved = []
    for lane, record, clock in zip(lanes, records, clocks):
        pool_step = clocked(lane.pool.step, clock, "pool")

        def step(actions, ids=None, out=None, _step=pool_step, _record=record):
            _record.append((np.array(actions, np.float32), None if ids is None else np.array(ids)))
            return _step(actions, ids, out)

        def run(*args, _run=lane.run, _clock=clock, **kwargs):
            by_thread[threading.get_ident()] = _clock
            lane_threads.add(threading.get_native_id())
            return _run(*args, **kwargs)

        saved.append(lane.run)
        # instance attributes shadowing the methods, removed below
        lane.pool.step = step
        for part in parts_of(lane.pool):
            part.sims.step = thread_clocked(part.sims.step, "physics")
        lane.policy.step = clocked(lane.policy.step, clock, "kernel")
        lane.pool.reset = clocked(lane.pool.reset, clock, "setup")
        lane.policy.reset = clocked(lane.policy.reset, clock, "setup")
        lane.policy.set_genomes = clocked(lane.policy.set_genomes, clock, "setup")
        lane.run = clocked(run, clock, "lane")
    idle = getattr(evaluator, "_idle", None)
    if idle is not None:
        idle.finish_and_help = helping(idle.finish_and_help)
    mj_step, mj_rne = mujoco.mj_step, mujoco.mj_rnePostConstraint
    if data_path:  # looked up on the module at each call by envs.simulators
        mujoco.mj_step, mujoco.mj_rnePostConstraint = (
            thread_clocked(mj_step, "native"),
            thread_clocked(mj_rne, "native"),
        )
    try:
        threads_before, cpu_start = thread_cpu(), time.process_time()
        wall_start = time.perf_counter()
        result_steps = evaluate()
        wall = time.perf_counter() - wall_start
        total_cpu, threads_after = time.process_time() - cpu_start, thread_cpu()
    finally:
        mujoco.mj_step, mujoco.mj_rnePostConstraint = mj_step, mj_rne
        if idle is not None:
            del idle.finish_and_help
        for lane, run in zip(lanes, saved):
            del lane.pool.step, lane.policy.step
            for part in parts_of(lane.pool):
                del part.sims.step
            del lane.pool.reset, lane.policy.reset, lane.policy.set_genomes
            lane.run = run
    per = 1e6 / max(result_steps, 1)
    in_lanes = sum(c["physics"] for c in clocks)
    pool_rest = sum(c["pool"] for c in clocks) - in_lanes
    kernel = sum(c["kernel"] for c in clocks)
    setup = sum(c["setup"] for c in clocks)
    other = sum(c["lane"] for c in clocks) - in_lanes - pool_rest - kernel - setup
    # the CPU outside the lanes' threads: the batches' helper threads stepping the lanes' physics
    # where the pools have them, else the rest of the engine (Taichi's and the interpreter's threads)
    by_threads = split_by_thread(threads_before, threads_after, total_cpu, lane_threads)
    if by_threads is None:
        outside = max(0.0, total_cpu - sum(c["lane"] for c in clocks))
    else:
        outside = by_threads["outside_lanes"] + by_threads["ended_threads"]
    helpers = outside if has_helper_threads(lanes) else 0.0
    other += outside - helpers
    physics = in_lanes + helpers
    # the batch's step releases the GIL for all of sims.step but a few Python lines; each lane's
    # time counts an even part of the helpers' (which never hold the GIL)
    helpers_per_lane = helpers / len(lanes)
    gil = [c["lane"] - (c["native"] if data_path else c["physics"]) for c in clocks]
    released = [c["lane"] + helpers_per_lane - g for c, g in zip(clocks, gil)]
    cpu_split = {
        "physics": physics * per,
        "physics_helpers": helpers * per,
        "pool_obs_reward": pool_rest * per,
        "kernel": kernel * per,
        "setup": setup * per,
        "engine_rest": other * per,
        "gil_held": sum(gil) * per,
        "gil_released": sum(released) * per,
        "gil_share_per_lane": [g / max(c["lane"] + helpers_per_lane, 1e-12) for g, c in zip(gil, clocks)],
        "lane_wall_share": [c["lane"] / max(wall, 1e-12) for c in clocks],
        "data_path": data_path,
    }
    steps = []
    for t in range(max(len(record) for record in records)):
        parts = [(lane, record[t]) for lane, record in zip(lanes, records) if t < len(record)]
        if len(parts) == len(lanes) and all(ids is None for _, (_, ids) in parts):
            steps.append((np.concatenate([a for _, (a, _) in parts]), None))
            continue
        ids = np.concatenate([lane.start + (np.arange(lane.n) if i is None else i) for lane, (_, i) in parts])
        steps.append((np.concatenate([a for _, (a, _) in parts]), ids))
    seeds = rollout_seeds(seed, generation, np.arange(evaluator.num_individuals), 1, _ENV_STREAM)
    return seeds, steps, cpu_split


class Replay:
    """(a*) physics alone on exactly (b)'s simulations: the engine's reset seeds and the actions it
    applied (recorded from one evaluation) written to the controls and stepped, nothing else; bit
    for bit the same trajectories, so b/a* is the cost of everything but the physics."""

    def __init__(
        self,
        task: str,
        population: int,
        threads: int,
        seeds: np.ndarray,
        steps: list,
        kwargs: dict,
        batch_path: bool = False,
    ):
        self.split = _SplitPools(task, population, threads, kwargs)
        if batch_path:
            # the same trajectories on mujoco.batch, without the mj_rnePostConstraint that makes a
            # task (Ant) take the one-MjData path: what that path costs, exactly (cfrc_ext, which
            # feeds nothing back into the physics, is left uncomputed here)
            from envs.simulators import BatchSimulations

            for pool in self.split.pools:
                pool.sims.close()
                pool.sims = BatchSimulations(pool.models, pool.num_envs, 1)
        self.seeds = seeds
        self.steps = [[] for _ in self.split.pools]  # per pool: (actions, local ids or None)
        self.step_numbers = [[] for _ in self.split.pools]  # per pool: the rollout step of each entry
        for t, (actions, ids) in enumerate(steps):
            for k, (start, stop) in enumerate(self.split.bounds):
                if ids is None:
                    self.steps[k].append((actions[start:stop], None))
                    self.step_numbers[k].append(t)
                    continue
                lo, hi = np.searchsorted(ids, [start, stop])
                if hi > lo:
                    local = ids[lo:hi] - start
                    self.steps[k].append((actions[lo:hi], None if len(local) == stop - start else local))
                    self.step_numbers[k].append(t)

    @property
    def work_threads(self) -> set[int]:
        return self.split.work_threads

    def reset(self) -> None:
        """Every simulation back to the recorded rollout's start (untimed)."""
        for (start, stop), pool in zip(self.split.bounds, self.split.pools):
            pool.reset(self.seeds[start:stop])

    def run(self, counters: list | None = None) -> tuple[int, float]:
        self.reset()
        return self.run_steps(0, None, counters)

    def run_steps(self, first: int, stop: int | None, counters: list | None = None) -> tuple[int, float]:
        """The recorded rollout's steps [first, stop) (None: to its end), from where `reset` and the
        calls before left the simulations; (env-steps, seconds)."""

        def work(k: int) -> int:
            pool = self.split.pools[k]
            task, sims, env_steps = pool.task, pool.sims, 0
            counter = None if counters is None else counters[k]
            numbers = self.step_numbers[k]
            lo = bisect.bisect_left(numbers, first)
            hi = len(numbers) if stop is None else bisect.bisect_left(numbers, stop)
            for actions, ids in self.steps[k][lo:hi]:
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
    from engine.policies import policy_sizes
    from kernels.reference import ReferenceHebbianMLP

    sizes = policy_sizes(config.policy, obs_dim, act_dim)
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
