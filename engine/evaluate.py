"""Population x repeats rollouts in one batched pass through the policy kernels and the env pool.

Simulation s = i * repeats + r runs repeat r of individual i. Every random number of a rollout (the
environment's reset noise and the initial weights) derives from (run seed, generation, individual
index, repeat), never from which worker or shard evaluates it, so a population split across
machines gives the same numbers.

How it is fast (README "Throughput", docs/throughput.md): the simulations are split into one *lane* per thread,
each lane a contiguous block of simulations with its own env pool and its own policy object. Each
lane runs the whole rollout loop (the `engine.rollout.Rollout` step that deployments use too) in its
own Python thread (the caller's thread runs lane 0). The policy kernels, the observation
normalization and the bookkeeping hold the GIL, MuJoCo's stepping releases it, so one lane's policy
work overlaps the other lanes' physics; a lane never waits for another until the rollouts end.
With several lanes of at least `HELPER_MIN_SIMS` simulations, each lane's pool is an
`envs.SplitPool` of `LANE_PARTS` pools on one native physics thread each: the lane's thread steps
them in turn, and a lane's thread that has finished its rollout steps parts of the others'
(`envs.simulators.IdleThreads`) instead of leaving its core idle; where episodes stop, each
lane's batch steps on `STOP_PHYSICS_THREADS` native threads instead, the lane's own and a helper.
A task that needs `mj_rnePostConstraint` steps from Python threads
(`envs.simulators.DataSimulations`): there each lane steps its own simulations, and a lane's
thread that has finished steps chunks of the others' likewise. Lanes finish unevenly where
episodes end early ("stop") and where one core runs slower than another (a shared host). Per
step a lane does a fixed handful of numpy calls on preallocated buffers (no per-step allocation
of population-sized arrays).

Every number of a simulation depends only on that simulation (the batch and the kernels compute
each simulation and individual alone), so returns and fitness are bit-identical at any thread
count and in any shard. The observation statistics are accumulated per simulation and reduced once
at the end (`_ObsAccumulator`), also independently of the thread count.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

import envs
import kernels
from engine import compiled
from engine import config as cfg
from engine.normalization import RunningNorm
from engine.policies import build_policy
from engine.rollout import Rollout, StepSettings
from envs import seeding
from envs.simulators import IdleThreads

_ENV_STREAM, _WEIGHT_STREAM = 0, 1

#: Pools (`envs.SplitPool` parts, one native physics thread each) a lane of at least
#: HELPER_MIN_SIMS simulations on the batch path is split into when there are several lanes, so
#: that a lane that has finished can step parts of the others'. It replaced a batch on two native
#: threads (the lane's and a helper), whose hand-off every step cost HalfCheetah's lanes ~2 % of
#: their physics' CPU on a quiet hour (`python run.py bench paired`: physics +1.7 % over the replay
#: against -0.3 % with one thread, b/a* 0.956 against 0.974; docs/throughput.md, 2026-12-24).
LANE_PARTS = 2
#: Native threads of each lane's batch instead, where episodes stop (task.episode "stop"): the
#: steps of the live simulations only take the task's hooks, whose fixed cost a split pool pays
#: once per part (Hopper's early falls, P = 512: wall 0.93 of the split pools' with two threads,
#: 0.95 with one).
STOP_PHYSICS_THREADS = 2
#: Simulations per lane from which it gets LANE_PARTS parts (or STOP_PHYSICS_THREADS threads) by
#: default; smaller lanes: one pool on one thread (a part's step, and a batch's hand-off between its
#: threads, have fixed costs that a few dozen simulations do not carry).
HELPER_MIN_SIMS = 128


# -- seeds -------------------------------------------------------------------------------------
def rollout_seeds(
    run_seed: int, generation: int | None, individuals: np.ndarray, repeats: int, stream: int
) -> np.ndarray:
    """One uint32 seed per (individual, repeat), individual-major; generation None: fixed per slot:
    ``SeedSequence([run_seed, stream, (generation + 1,) individual, repeat]).generate_state(1)[0]``.

    SeedSequence's hash for every rollout at once (`envs.seeding.sequence_words`; one SeedSequence
    per rollout cost ~4 ms per stream and generation for P = 512, on the main thread while the
    lanes wait: `python -m benchmarks.seed_cost`).
    """
    head = [run_seed, stream] + ([] if generation is None else [generation + 1])
    individuals = np.asarray(individuals, np.int64).reshape(-1)
    if len(individuals) and (individuals.min() < 0 or individuals.max() > 0xFFFFFFFF):
        raise ValueError("individuals must be non-negative and below 2**32")
    if not 0 < repeats <= 0xFFFFFFFF:
        raise ValueError(f"repeats must be in [1, 2**32); got {repeats}")
    n = len(individuals) * repeats
    head_words = [w for value in head for w in seeding.int_words(value)]
    entropy = np.empty((len(head_words) + 2, n), np.uint32)
    entropy[: len(head_words)] = np.array(head_words, np.uint32)[:, None]
    entropy[-2] = np.repeat(individuals, repeats)
    entropy[-1] = np.tile(np.arange(repeats), len(individuals))
    return seeding.sequence_words(entropy, 1)[0]


# -- observation statistics ------------------------------------------------------------------------
class _ObsAccumulator:
    """(count, mean, M2) of the observations of n simulations, a few elementwise adds per step.

    Per simulation i it keeps n_i, S1_i = sum(x - c_i) and S2_i = sum((x - c_i)^2) with a fixed
    shift c_i (the simulation's first observation), so a step costs a subtraction, two additions
    and a multiplication over (n, obs_dim) float64 buffers instead of a reduction over the
    population plus a Chan merge. `finish` turns them into each simulation's mean_i = c_i + S1_i/n_i
    and m2_i = S2_i - S1_i^2/n_i (the shift keeps the cancellation in that difference at a few ulps
    of S2_i, as the deviations from c_i are of the size of the spread) and combines the simulations
    with the exact multi-group formula mean = sum(n_i mean_i)/N, M2 = sum(m2_i) + sum(n_i (mean_i -
    mean)^2). Algebraically this is the count, mean and sum of squared deviations of all rows that
    `RunningNorm.update` would have merged step by step; in floating point the two agree to ~1e-12
    relative (tests/test_throughput.py). Rows with a non-finite entry are dropped, as
    `batch_statistics` does: a step with a non-finite deviation takes the exact per-row path. The
    result does not depend on how the simulations are split into lanes.
    """

    def __init__(self, n: int, dim: int):
        self.shift = np.zeros((n, dim))
        self.s1 = np.zeros((n, dim))
        self.s2 = np.zeros((n, dim))
        self.counts = np.zeros(n, np.int64)

    def start(self, obs: np.ndarray) -> None:
        np.copyto(self.shift, obs)
        self.shift[~np.isfinite(self.shift)] = 0.0
        self.s1.fill(0.0)
        self.s2.fill(0.0)
        self.counts.fill(0)

    def add(self, obs: np.ndarray) -> None:
        """Fold in one observation of every simulation (in one compiled pass; the rows one by one
        where some deviation is not finite)."""
        if not compiled.accumulate_deviations(obs, self.shift, self.s1, self.s2, self.counts):
            self._add_rows(obs, np.arange(len(obs)))

    def add_live(self, obs: np.ndarray, live: np.ndarray) -> None:
        """Fold in the observations of the simulations `live` (int ids); `obs` has all n rows."""
        self._add_rows(obs, live)

    def _add_rows(self, obs: np.ndarray, ids: np.ndarray) -> None:
        rows = obs[ids]
        ids = ids[np.isfinite(rows).all(axis=1)] if not np.isfinite(rows.sum()) else ids
        if len(ids) != len(rows):
            rows = obs[ids]
        dev = rows - self.shift[ids]
        self.s1[ids] += dev
        self.s2[ids] += dev * dev
        self.counts[ids] += 1

    @staticmethod
    def finish(parts: list[_ObsAccumulator], dim: int) -> tuple[int, np.ndarray, np.ndarray]:
        counts = np.concatenate([p.counts for p in parts])
        total = int(counts.sum())
        if total == 0:
            return 0, np.zeros(dim), np.zeros(dim)
        shift = np.concatenate([p.shift for p in parts])
        s1 = np.concatenate([p.s1 for p in parts])
        s2 = np.concatenate([p.s2 for p in parts])
        used = counts > 0
        n = counts[used].astype(np.float64)[:, None]
        sim_mean = shift[used] + s1[used] / n
        sim_m2 = np.maximum(s2[used] - s1[used] * s1[used] / n, 0.0)
        mean = (n * sim_mean).sum(axis=0) / total
        m2 = sim_m2.sum(axis=0) + (n * (sim_mean - mean) ** 2).sum(axis=0)
        return total, mean, m2


# -- evaluation --------------------------------------------------------------------------------
@dataclass
class EvalResult:
    returns: np.ndarray
    """(n, repeats) summed rewards of each rollout."""
    fitness: np.ndarray
    """(n,) mean return over repeats; -inf where the individual diverged (ranked last)."""
    nonfinite: np.ndarray
    """(n,) bool: weights or actions became NaN/inf in some repeat."""
    obs_delta: tuple[int, np.ndarray, np.ndarray]
    """(count, mean, M2) of the raw observations the rollouts saw, for Chan's merge."""
    env_steps: int
    """Environment steps simulated (live simulations only)."""


def resolve_threads(threads: int) -> int:
    return threads or os.cpu_count() or 1


def lane_bounds(num_sims: int, threads: int) -> list[tuple[int, int]]:
    """The lanes' [start, stop) blocks of simulations: one per thread, as even as can be, at least
    two simulations each (the kernels compiled for a population of one round 1 ulp differently from
    those for several, which would tie the results to the lane split)."""
    lanes = max(1, min(threads, num_sims // 2))
    bounds = np.linspace(0, num_sims, lanes + 1).round().astype(int)
    return [(int(start), int(stop)) for start, stop in zip(bounds[:-1], bounds[1:])]


class _Lane:
    """Simulations [start, stop): an env pool stepped on `physics_threads` native threads (one on
    DataSimulations), or `parts` > 1 pools on one thread each (`envs.SplitPool`), and the
    evaluator's policy's rows of them (`attach`)."""

    def __init__(self, config: cfg.EvolveConfig, start: int, stop: int, physics_threads: int = 1, parts: int = 1):
        self.start, self.stop = start, stop
        n = self.n = stop - start
        # a simulation's variant (AntMutilated's leg) is its repeat: the same whatever the lane or shard;
        # no info: returns and observations are all an evaluation reads
        repeat_of_sim = np.arange(start, stop) % config.repeats
        task_class = envs.task_class(config.task.id)
        task = task_class(**config.task.kwargs)
        if task.needs_rne_post_constraint:  # Python threads: IdleThreads take chunks of its calls
            self.pool = envs.Pool(task, n, threads=1, variants=repeat_of_sim, info=False)
        elif parts > 1:
            edges = np.linspace(0, n, parts + 1).round().astype(int)
            tasks = [task] + [task_class(**config.task.kwargs) for _ in range(parts - 1)]
            self.pool = envs.SplitPool(
                [
                    envs.Pool(part_task, hi - lo, threads=1, variants=repeat_of_sim[lo:hi], info=False)
                    for part_task, lo, hi in zip(tasks, edges[:-1], edges[1:])
                ]
            )
        else:
            self.pool = envs.Pool(task, n, threads=physics_threads, variants=repeat_of_sim, info=False)
        self.obs_dim, self.act_dim = self.pool.obs_dim, self.pool.act_dim
        self.policy = None
        self.returns = np.zeros(n)
        self.seen = _ObsAccumulator(n, self.obs_dim)
        self.env_steps = 0
        self.finished = False

    def attach(self, policy) -> None:
        """Drive the lane's simulations with `policy` (population n: the lane's rows of the evaluator's)."""
        self.policy = policy
        self.rollout = Rollout(self.pool, policy)
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from Taichi's cache) every kernel `run` launches, in the building thread.

        Taichi's compiler keeps global state (the kernel being compiled), so two lanes must never
        compile at the same time; launching compiled kernels from several threads is safe, as each
        launch holds the GIL. The policy's state is left to `run`'s reset.
        """
        policy = self.policy
        policy.set_genomes(np.zeros((self.n, policy.genome_size)))
        policy.reset(seed=0)
        policy.step(self.rollout.policy_obs, out=self.rollout.actions)
        policy.nonfinite()

    def close(self) -> None:
        """Close the pool; the policy is the evaluator's (closing it stops the lanes' rows)."""
        self.pool.close()

    def run(
        self, genomes: np.ndarray, env_seeds: np.ndarray, weight_seeds: np.ndarray, settings: StepSettings, steps: int
    ) -> None:
        """One rollout of every simulation of the lane; results stay in the lane's buffers."""
        self.begin(genomes, env_seeds, weight_seeds, settings)
        self.advance(steps)

    def begin(
        self, genomes: np.ndarray, env_seeds: np.ndarray, weight_seeds: np.ndarray, settings: StepSettings
    ) -> None:
        """Begin a rollout: the genomes, the initial weights, the environments' resets."""
        self.policy.set_genomes(genomes)
        self.policy.reset(seed=weight_seeds)
        self.seen.start(self.rollout.start(env_seeds, settings))
        self.returns.fill(0.0)
        self.env_steps = 0
        self.finished = False

    def advance(self, steps: int) -> bool:
        """Up to `steps` more control steps of the rollout `begin` began; True once every
        simulation has stopped."""
        rollout, seen, returns = self.rollout, self.seen, self.returns
        obs = rollout.obs  # updated in place by every step
        for _ in range(0 if self.finished else steps):
            live = rollout.live
            if live is None:
                seen.add(obs)
            else:
                seen.add_live(obs, live)
            ids, reward, terminated = rollout.step()
            if ids is None:
                returns += reward
            else:
                returns[ids] += reward
            if rollout.end_episodes(terminated):
                self.finished = True
                break
        self.env_steps = rollout.env_steps
        return self.finished


class Evaluator:
    """Holds env pools and one policy for `num_individuals` x repeats simulations across generations.

    threads: lanes (one Python thread each, the caller's included) over which the simulations are
    split, at most one per two simulations; None: config.threads (0: all cores). Each lane has a
    pool of its own and steps its rows of the policy (`policy.rows`): one step kernel to compile
    whatever the number of lanes. physics_threads: None, the default: with several lanes of at
    least `HELPER_MIN_SIMS` simulations each on the batch path, each lane's pool is `LANE_PARTS`
    pools on one native thread each, whose parts a finished lane's thread helps step (where
    episodes stop: one pool on `STOP_PHYSICS_THREADS` native threads); else one pool on one
    thread. An int k: one pool per lane whose batch steps on k native threads (the lane's and
    k - 1 helpers; `benchmarks.physics_threads` compares the layouts). The results are the same
    bit for bit at any thread counts and layouts.
    """

    def __init__(
        self,
        config: cfg.EvolveConfig,
        num_individuals: int,
        threads: int | None = None,
        physics_threads: int | None = None,
    ):
        self.config = config
        self.repeats = config.repeats
        self.num_individuals = num_individuals
        self.num_sims = num_individuals * self.repeats
        threads = resolve_threads(threads if threads is not None else config.threads)
        if not kernels.is_initialized():  # Taichi starts once per process; later evaluators share it
            kernels.init(threads=threads)
        bounds = lane_bounds(self.num_sims, threads)
        self.threads = len(bounds)
        parts = 1
        if physics_threads is None:
            smallest = min(stop - start for start, stop in bounds)
            physics_threads = 1
            if len(bounds) > 1 and smallest >= HELPER_MIN_SIMS:
                if config.task.episode == "stop":
                    physics_threads = STOP_PHYSICS_THREADS
                else:
                    parts = LANE_PARTS
        if isinstance(physics_threads, bool) or not isinstance(physics_threads, int) or physics_threads < 1:
            raise ValueError(f"physics_threads must be a positive int or None; got {physics_threads!r}")
        self.lanes: list[_Lane] = []
        self.policy = None
        try:
            for start, stop in bounds:
                self.lanes.append(_Lane(config, start, stop, physics_threads, parts))
            first = self.lanes[0]
            self.obs_dim, self.act_dim = first.obs_dim, first.act_dim
            self.update_every = cfg.update_every(config.policy, first.pool.dt)
            # one policy for every simulation, each lane stepping its rows: one step kernel to
            # compile, where a policy per lane would compile one per lane
            self.policy = build_policy(
                config.policy, self.obs_dim, self.act_dim, self.num_sims, threads=1, update_every=self.update_every
            )
            for lane in self.lanes:
                lane.attach(self.policy if len(self.lanes) == 1 else self.policy.rows(lane.start, lane.stop))
        except BaseException:
            self.close()
            raise
        self.genome_size = self.policy.genome_size
        self._weight_seeds: tuple = (None, None)  # (generation and individuals, their W0 seeds)
        self._executor = (
            ThreadPoolExecutor(len(self.lanes) - 1, thread_name_prefix="han-lane") if len(self.lanes) > 1 else None
        )
        # a lane that has finished steps the others' simulations (DataSimulations) or parts of their
        # pools (SplitPool); a batch's own native threads balance its work instead
        idle = IdleThreads()
        shared = [lane.pool.share_idle_threads(idle) for lane in self.lanes] if len(self.lanes) > 1 else []
        self._idle = idle if any(shared) else None

    def close(self) -> None:
        executor = getattr(self, "_executor", None)
        if executor is not None:
            executor.shutdown(wait=True)
            self._executor = None
        for lane in self.lanes:
            lane.close()
        self.lanes = []
        if getattr(self, "policy", None) is not None:
            self.policy.close()
            self.policy = None

    def evaluate(
        self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm, individuals: np.ndarray | None = None
    ) -> EvalResult:
        """Roll out `genomes` (n, d), n = num_individuals; `individuals` are their population indices."""
        return SimulationResults.finish([self.simulate(genomes, generation, obs_norm, individuals)], self)

    def simulate(
        self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm, individuals: np.ndarray | None = None
    ) -> SimulationResults:
        """`evaluate`'s rollouts, per simulation and not yet reduced: the blocks of several evaluators
        (processes) over consecutive individuals reduce to exactly what one evaluator gives."""
        lane_args = self._lane_args(genomes, generation, obs_norm, individuals)
        steps = self.config.task.steps
        self._in_lanes(lambda lane, args: lane.run(*args, steps), lane_args)
        return self._results()

    def simulate_in_segments(
        self,
        genomes: np.ndarray,
        generation: int,
        obs_norm: RunningNorm,
        every: int,
        between: Callable[[int], None],
        individuals: np.ndarray | None = None,
    ) -> SimulationResults:
        """`simulate`, with every lane stopped after its start (resets, genomes, initial weights)
        and after each `every` control steps, while `between(steps so far)` runs in the caller's
        thread: for measurements that interleave other work at fixed points of the rollouts
        (`benchmarks.paired_segments`). The same numbers as `simulate`."""
        if not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be a positive integer; got {every!r}")
        lane_args = self._lane_args(genomes, generation, obs_norm, individuals)
        self._in_lanes(lambda lane, args: lane.begin(*args), lane_args)
        between(0)
        done, steps = 0, self.config.task.steps
        while done < steps:
            count = min(every, steps - done)
            finished = self._in_lanes(lambda lane, _, count=count: lane.advance(count), lane_args)
            done += count
            between(done)
            if all(finished):
                break
        return self._results()

    def _in_lanes(self, work: Callable, lane_args: list) -> list:
        """work(lane, its args) in every lane at once (lane 0 in the caller's thread); their results.
        With `IdleThreads`, a lane's thread that has finished steps chunks of the others' physics."""
        idle = self._idle
        if idle is not None:
            idle.start(len(self.lanes))

            def work(lane, args, _work=work):
                try:
                    return _work(lane, args)
                finally:
                    idle.finish_and_help()

        futures = [self._executor.submit(work, lane, args) for lane, args in zip(self.lanes[1:], lane_args[1:])]
        try:
            first = work(self.lanes[0], lane_args[0])
        finally:
            for future in futures:  # every lane finishes before its buffers are read or reused
                future.exception()
        return [first] + [future.result() for future in futures]

    def _results(self) -> SimulationResults:
        lanes = self.lanes
        return SimulationResults(
            returns=np.concatenate([lane.returns for lane in lanes]),
            nonfinite=np.concatenate([lane.policy.nonfinite() for lane in lanes]),
            counts=np.concatenate([lane.seen.counts for lane in lanes]),
            shift=np.concatenate([lane.seen.shift for lane in lanes]),
            s1=np.concatenate([lane.seen.s1 for lane in lanes]),
            s2=np.concatenate([lane.seen.s2 for lane in lanes]),
            env_steps=sum(lane.env_steps for lane in lanes),
        )

    def _lane_args(
        self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm, individuals: np.ndarray | None
    ) -> list[tuple]:
        """Per lane: its rows of the genomes, its env and W0 seeds and the step settings."""
        config, repeats = self.config, self.repeats
        genomes = np.asarray(genomes, np.float64)
        if genomes.shape != (self.num_individuals, self.genome_size):
            raise ValueError(
                f"genomes must have shape ({self.num_individuals}, {self.genome_size}); got {genomes.shape}"
            )
        individuals = np.arange(self.num_individuals) if individuals is None else np.asarray(individuals, np.int64)
        weight_generation = generation if config.init_weights == "per-rollout" else None
        env_seeds = rollout_seeds(config.seed, generation, individuals, repeats, _ENV_STREAM)
        weight_key = (weight_generation, individuals.tobytes())
        if self._weight_seeds[0] != weight_key:  # W0 fixed per slot: the same seeds every generation
            self._weight_seeds = (
                weight_key,
                rollout_seeds(config.seed, weight_generation, individuals, repeats, _WEIGHT_STREAM),
            )
        weight_seeds = self._weight_seeds[1]
        settings = StepSettings.frozen(
            obs_norm if config.obs_norm else None,
            action_clip=config.task.action_clip,
            episode=config.task.episode,
            obs_clip=config.obs_clip,
        )

        def lane_args(lane: _Lane):
            sims = slice(lane.start, lane.stop)
            rows = genomes[sims] if repeats == 1 else genomes[np.arange(lane.start, lane.stop) // repeats]
            return rows, env_seeds[sims], weight_seeds[sims], settings

        return [lane_args(lane) for lane in self.lanes]


@dataclass
class SimulationResults:
    """Per simulation (individual-major): what the rollouts left before the reduction to an
    `EvalResult`; the observation sums are `_ObsAccumulator`'s."""

    returns: np.ndarray
    nonfinite: np.ndarray
    counts: np.ndarray
    shift: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    env_steps: int

    @staticmethod
    def finish(blocks: list[SimulationResults], shape) -> EvalResult:
        """Consecutive blocks of simulations (in order) -> the result of all of them. `shape` gives
        `repeats` and `obs_dim` (an Evaluator)."""
        repeats, obs_dim = shape.repeats, shape.obs_dim
        returns = np.concatenate([b.returns for b in blocks])
        nonfinite_sims = np.concatenate([b.nonfinite for b in blocks]) | ~np.isfinite(returns)
        num_individuals = len(returns) // repeats
        returns = np.where(np.isfinite(returns), returns, 0.0).reshape(num_individuals, repeats)
        nonfinite = nonfinite_sims.reshape(num_individuals, repeats).any(axis=1)
        fitness = np.where(nonfinite, -np.inf, returns.mean(axis=1))
        obs_delta = _ObsAccumulator.finish(blocks, obs_dim)
        return EvalResult(
            returns=returns,
            fitness=fitness,
            nonfinite=nonfinite,
            obs_delta=obs_delta,
            env_steps=int(sum(b.env_steps for b in blocks)),
        )
