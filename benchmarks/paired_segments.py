"""The engine against its own replayed physics, segment by segment: ratios a drifting machine barely moves.

    python run.py bench paired [--task HalfCheetah-v5] [--population 512] [--threads 2]
        [--steps 1000] [--segment 20] [--rollouts 2] [--genomes-from RUN] [--json FILE]
    (or python -m benchmarks.paired_segments with the same options)

`run.py bench` and `run.py bench evolve` compare runs seconds to minutes apart, and on a shared VM
the same physics costs up to twice as much from one second to the next, so their ratios move by
more than the 6 % the engine's overhead is judged by. Here the two alternate every `segment`
control steps inside one rollout. The evaluator's lanes (`Evaluator.simulate_in_segments`) stop
after each segment while the (a*) floor (`run.py bench`'s replay: the same reset states, the
engine's own recorded actions, physics alone, chunks from a queue) steps the same steps of the same
simulations, in the order E0 R0 R1 E1 E2 R2 R3 E3 ... so that a steady drift cancels over pairs.
Each pair gives the process CPU (all threads) per env-step of the engine's segment over the
replay's, the same for wall time, and, from the lanes' threads' clocks around their work and around
MuJoCo's step, the physics and the rest over the replay's: the physics is the lanes' share of
MuJoCo's step, plus, where the lanes' batches have helper threads (`Evaluator`'s physics_threads > 1),
all the process's CPU outside the lanes' threads; the rest is the lanes' other work (their threads'
CPU outside MuJoCo's step), plus the other threads' CPU where there are no helpers.
The rollouts' starts (resets, genomes, W0) are timed apart, not paired.

The segmented rollout gives bit-identical returns to a plain evaluation (checked every rollout),
so the replay's trajectories are the engine's. Short segments pin the ratio down best while the
machine drifts; every segment stop costs the lanes one barrier (a few us) and both sides their
caches' refill on switching, which longer segments dilute.
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time

import numpy as np

from .throughput.measure import evolved_population, median_interval, priming_norm
from .throughput.report import interval_basis, interval_text
from .throughput.ways import Replay, engine_config, has_helper_threads, quiet_native_output, record_evaluation

GENERATION = 1


def _clock_lanes(evaluator) -> tuple[dict, list]:
    """Thread CPU seconds, summed over the lanes, in MuJoCo's step (the pool's sims.step), in the
    whole of `Pool.step` and in the policy's step; returns (clock, undo)."""
    from envs.pool import parts_of

    clock = {"physics": 0.0, "pool": 0.0, "kernel": 0.0, "lanes": 0.0}
    lock = threading.Lock()
    undo = []

    def timed(owner, name: str, key: str) -> None:
        method = getattr(owner, name)

        def timed_call(*args, **kwargs):
            start = time.thread_time()
            try:
                return method(*args, **kwargs)
            finally:
                spent = time.thread_time() - start
                with lock:
                    clock[key] += spent

        setattr(owner, name, timed_call)  # an instance attribute over the method, removed by undo
        undo.append((owner, name))

    for lane in evaluator.lanes:
        for part in parts_of(lane.pool):  # a SplitPool's parts (any thread may step one)
            timed(part.sims, "step", "physics")
        timed(lane.pool, "step", "pool")
        timed(lane.policy, "step", "kernel")
    idle = getattr(evaluator, "_idle", None)
    if idle is not None:
        # a lane that has finished its segment stepping the others' parts: lane work, in the pool
        method = idle.finish_and_help

        def helping():
            start = time.thread_time()
            try:
                method()
            finally:
                spent = time.thread_time() - start
                with lock:
                    clock["pool"] += spent
                    clock["lanes"] += spent

        idle.finish_and_help = helping
        undo.append((idle, "finish_and_help"))
    return clock, undo


def _span_lanes(evaluator, undo: list, clock: dict) -> list[list[float]]:
    """Per lane, [start, end] (perf_counter seconds) of its last `advance`: when its thread began
    and stopped working on a segment; its thread's CPU in it is added to clock["lanes"]. Appends
    its removal to `undo`."""
    spans = [[0.0, 0.0] for _ in evaluator.lanes]
    lock = threading.Lock()
    for lane, span in zip(evaluator.lanes, spans):
        method = lane.advance

        def spanned(*args, _method=method, _span=span, **kwargs):
            _span[0], cpu = time.perf_counter(), time.thread_time()
            try:
                return _method(*args, **kwargs)
            finally:
                _span[1] = time.perf_counter()
                with lock:
                    clock["lanes"] += time.thread_time() - cpu

        lane.advance = spanned
        undo.append((lane, "advance"))
    return spans


def measure(
    task: str,
    population: int,
    threads: int,
    steps: int,
    segment: int,
    rollouts: int,
    seed: int = 0,
    genomes_from: str | None = None,
    progress=None,
) -> dict:
    from engine.evaluate import Evaluator

    config = engine_config(task, population, threads, steps, seed)
    if genomes_from:
        genomes, obs_norm = evolved_population(genomes_from, task)
        if len(genomes) != population:
            raise ValueError(f"its population has {len(genomes)} individuals, not --population {population}")
    else:
        obs_norm, _ = priming_norm(task, steps, seed)
        genomes = None
    with quiet_native_output():
        evaluator = Evaluator(config, population, threads=threads)
    replay = None
    try:
        if genomes is None:
            rng = np.random.default_rng([seed, population, 0xB])
            genomes = rng.uniform(-1.0, 1.0, (population, evaluator.genome_size))
        evaluations = []  # the recorded one: what every segmented rollout must give again

        def evaluate() -> int:
            evaluations.append(evaluator.simulate(genomes, GENERATION, obs_norm))
            return evaluations[-1].env_steps

        seeds, recorded, _ = record_evaluation(evaluator, evaluate, seed, GENERATION)
        plain = evaluations[0]
        with quiet_native_output():
            replay = Replay(task, population, threads, seeds, recorded, config.task.kwargs)
        pairs: list[dict] = []
        starts: list[float] = []
        for r in range(rollouts):
            pairs_before = len(pairs)
            result = _paired_rollout(evaluator, replay, genomes, obs_norm, segment, steps, pairs, starts)
            if not np.array_equal(result.returns, plain.returns, equal_nan=True):
                raise RuntimeError("the segmented rollout's returns differ from a plain evaluation's")
            if progress:
                mine = pairs[pairs_before:]
                progress(
                    f"  rollout {r + 1}/{rollouts}: {len(mine)} pairs, CPU ratio median "
                    f"{statistics.median(p['cpu_ratio'] for p in mine):.3f}"
                )
    finally:
        evaluator.close()
        if replay is not None:
            replay.close()
    keys = (
        "cpu_ratio",
        "b_over_a_same",
        "physics_in_lanes_over_replay",
        "lanes_rest_over_replay",
        "pool_over_replay",
        "kernel_over_replay",
        "rest_over_replay",
        "engine_busy",
        "engine_outside_lanes",
        "replay_busy",
    )
    return dict(
        task=task,
        population=population,
        threads=threads,
        steps=steps,
        segment=segment,
        rollouts=rollouts,
        seed=seed,
        genomes_from=genomes_from,
        pairs=pairs,
        median={key: statistics.median(p[key] for p in pairs) for key in keys},
        intervals={key: median_interval(p[key] for p in pairs) for key in keys},
        totals={
            "engine_cpu_us": 1e6 * sum(p["engine_cpu"] for p in pairs) / sum(p["engine_steps"] for p in pairs),
            "replay_cpu_us": 1e6 * sum(p["replay_cpu"] for p in pairs) / sum(p["replay_steps"] for p in pairs),
        },
        setup_cpu_us_per_simulation=1e6 * statistics.median(starts) / population,
    )


def _paired_rollout(evaluator, replay, genomes, obs_norm, segment, steps, pairs, starts):
    """One segmented rollout of the engine interleaved with the replay's same segments; appends a
    dict per segment to `pairs` and the rollout start's process CPU seconds to `starts`."""
    clock, undo = _clock_lanes(evaluator)
    spans = _span_lanes(evaluator, undo, clock)
    helpers = has_helper_threads(evaluator.lanes)
    marks = {"cpu": time.process_time(), "wall": time.perf_counter(), "clock": dict(clock), "steps": 0}
    replayed: dict[int, tuple] = {}  # segment -> (env-steps, process CPU, wall)

    def replay_segment(k: int) -> None:
        first = k * segment
        if first >= steps:
            return
        cpu = time.process_time()
        env_steps, wall = replay.run_steps(first, min(first + segment, steps))
        replayed[k] = (env_steps, time.process_time() - cpu, wall)

    def pair(k: int, cpu: float, wall: float, spent: dict, taken: int, outside: float) -> None:
        env_steps, replay_cpu, replay_wall = replayed.pop(k)
        if not (taken and env_steps):
            return
        per_engine, per_replay = cpu / taken, replay_cpu / env_steps
        # where the batches have helper threads (Evaluator's physics_threads > 1), everything the
        # process spent in the segment beyond the lanes' threads' work outside MuJoCo's step is
        # physics (the lanes' own share of MuJoCo's step, the helpers, and the few us of starting
        # and collecting the lanes); else the physics is the lanes' own share and the other
        # threads' CPU joins the rest
        physics = cpu - (spent["lanes"] - spent["physics"]) if helpers else spent["physics"]
        other = cpu - physics

        def share(seconds: float) -> float:  # per env-step, over the replay's CPU per env-step
            return seconds / taken / per_replay

        pairs.append(
            dict(
                segment=k,
                engine_steps=taken,
                replay_steps=env_steps,
                engine_cpu=cpu,
                replay_cpu=replay_cpu,
                cpu_ratio=per_engine / per_replay,
                b_over_a_same=(replay_wall / env_steps) / (wall / taken),
                # the share of the threads' wall time that was CPU: what the wall ratio loses beyond
                # the CPU (a lane waiting for the GIL or for the other lane at the segment's end)
                engine_busy=cpu / (evaluator.threads * wall),
                replay_busy=replay_cpu / (replay.split.threads * replay_wall),
                # of the threads' wall time, what each lane's thread spent before its segment began
                # and after it ended (waking up, then the other lanes' tail: the segment's barrier,
                # which a plain evaluation meets once per rollout; the batches' helper threads may
                # fill it with the other lanes' physics)
                engine_outside_lanes=outside / (evaluator.threads * wall),
                physics_in_lanes_over_replay=(physics / taken) / per_replay - 1.0,
                lanes_rest_over_replay=share(other),
                # the lanes' other work in parts: Pool.step less MuJoCo's step (observations,
                # rewards), the policy kernel, and the rest (normalization, statistics, the loop)
                pool_over_replay=share(spent["pool"] - spent["physics"]),
                kernel_over_replay=share(spent["kernel"]),
                rest_over_replay=share(other - (spent["pool"] - spent["physics"]) - spent["kernel"]),
            )
        )

    def between(done: int) -> None:
        """After the lanes' start (done 0) and after each engine segment: E0 R0 R1 E1 E2 R2 R3 E3 ..."""
        now = time.perf_counter()
        cpu, wall = time.process_time() - marks["cpu"], now - marks["wall"]
        # each lane's thread outside its segment: from the engine segment's start to the lane's, and
        # from the lane's end to the segment's (the last lane's end, and the futures collected)
        outside = sum((start - marks["wall"]) + (now - end) for start, end in spans)
        spent = {key: clock[key] - marks["clock"][key] for key in clock}
        taken = sum(lane.env_steps for lane in evaluator.lanes) - marks["steps"]
        if done == 0:  # the lanes' starts: timed, not paired; the replay back to the same states
            starts.append(cpu)
            replay.reset()
        else:
            k = (done - 1) // segment
            if k % 2 == 0:
                replay_segment(k)  # after its engine segment
            pair(k, cpu, wall, spent, taken, outside)
            if k % 2 == 0:
                replay_segment(k + 1)  # before its engine segment
        marks.update(
            cpu=time.process_time(),
            wall=time.perf_counter(),
            clock=dict(clock),
            steps=sum(lane.env_steps for lane in evaluator.lanes),
        )

    try:
        return evaluator.simulate_in_segments(genomes, GENERATION, obs_norm, segment, between)
    finally:
        for owner, name in undo:
            delattr(owner, name)


def _shares(interval: dict) -> str:
    """An interval of shares of the replay's CPU as "+lo to +hi %"."""
    return f"{100 * interval['low']:+.1f} to {100 * interval['high']:+.1f} %"


def format_report(report: dict) -> str:
    median, intervals, totals = report["median"], report["intervals"], report["totals"]
    basis = interval_basis(intervals["cpu_ratio"])
    source = f"the population of {report['genomes_from']}" if report["genomes_from"] else "U(-1, 1) genomes"
    lines = [
        f"{report['task']}, condition E, P = {report['population']}, {report['threads']} threads, "
        f"{report['steps']}-step rollouts of {source}, {report['rollouts']} rollouts in segments of "
        f"{report['segment']} steps, each followed or preceded by the replay of the same steps "
        f"({len(report['pairs'])} pairs)",
        f"  process CPU per env-step, engine over replay: median {median['cpu_ratio']:.3f} "
        f"(interval {interval_text(intervals['cpu_ratio'])}; {basis}); summed over the pairs "
        f"{totals['engine_cpu_us']:.2f} against {totals['replay_cpu_us']:.2f} us",
        f"  of which the physics (the lanes' threads in MuJoCo's step, their batches' helper threads) over the "
        f"replay's: {100 * median['physics_in_lanes_over_replay']:+.1f} % "
        f"({_shares(intervals['physics_in_lanes_over_replay'])}), "
        f"the lanes' other work: {100 * median['lanes_rest_over_replay']:+.1f} % "
        f"({_shares(intervals['lanes_rest_over_replay'])}): the rest of Pool.step (observations, "
        f"rewards) {100 * median['pool_over_replay']:.1f} %, the policy kernel "
        f"{100 * median['kernel_over_replay']:.1f} %, the rest (normalization, statistics, the loop, other threads) "
        f"{100 * median['rest_over_replay']:.1f} %",
        f"  env-steps/s, engine over replay (b/a*): median {median['b_over_a_same']:.3f} "
        f"(interval {interval_text(intervals['b_over_a_same'])}); the threads busy {100 * median['engine_busy']:.1f} % "
        f"of the engine's segments' wall time, {100 * median['replay_busy']:.1f} % of the replay's; the "
        f"lanes' threads outside their segments' work (waking up, waiting for the other lanes at the "
        f"segment's end, while their batches' helper threads may step the others' physics) "
        f"{100 * median['engine_outside_lanes']:.1f} % of it",
        f"  the rollouts' starts (resets, genomes, W0; not paired): {report['setup_cpu_us_per_simulation']:.1f} us "
        "of process CPU per simulation",
    ]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HalfCheetah-v5")
    parser.add_argument("--population", type=int, default=512, help="simulations (one repeat each)")
    parser.add_argument("--threads", type=int, default=2, help="the engine's lanes and the replay's threads")
    parser.add_argument("--steps", type=int, default=1000, help="steps per rollout")
    parser.add_argument("--segment", type=int, default=20, help="control steps per segment")
    parser.add_argument("--rollouts", type=int, default=2, help="segmented rollouts measured")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--genomes-from", default=None, help="a run folder of --task, condition E: its population")
    parser.add_argument("--json", default=None, help="also write the report as JSON")
    args = parser.parse_args(argv)
    for name in ("population", "threads", "steps", "segment", "rollouts"):
        if getattr(args, name) < (2 if name == "population" else 1):
            parser.error(f"--{name} must be at least {2 if name == 'population' else 1}")
    report = measure(
        args.task,
        args.population,
        args.threads,
        args.steps,
        args.segment,
        args.rollouts,
        args.seed,
        args.genomes_from,
        progress=lambda line: print(line, flush=True),
    )
    print(format_report(report))
    if args.json:
        with open(args.json, "w") as out:
            json.dump(report, out, indent=1)


if __name__ == "__main__":
    main()
