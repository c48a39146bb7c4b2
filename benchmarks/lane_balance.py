"""How evenly the engine's lanes finish: each lane's wall and CPU time per evaluation.

    python -m benchmarks.lane_balance [--task HalfCheetah-v5] [--population 512] [--steps 1000]
                                      [--evaluations 4] [--threads 2]

The evaluator splits the simulations into one lane per thread, fixed for the run (the results do
not depend on the split, so it could be anything). A lane that finishes early leaves its core idle
until the slowest one is done. Per evaluation (condition E, U(-1, 1) genomes, one repeat) this
prints each lane's wall and thread CPU seconds and two shares of the evaluation's thread-seconds
(threads x its wall): `at the end`, the time lanes spent done while another still ran, and `in the
lanes`, a lane's wall beyond its CPU (waiting for the GIL, or its vCPU taken away by the host).
On a machine whose cores run at one speed both stay near 0; on this VM the two vCPUs at times do
not: the same HalfCheetah evaluations (this script's defaults, seeded) cost one lane 8-34 % more
CPU than the other in one run, and under 1 % more when the command was repeated minutes later.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .throughput.measure import priming_norm
from .throughput.ways import engine_config, quiet_native_output


def measure(task: str, population: int, steps: int, evaluations: int, threads: int, seed: int = 0) -> list[dict]:
    """One row per evaluation: its wall seconds, each lane's wall and CPU seconds, and the shares."""
    from engine.evaluate import Evaluator

    norm, _ = priming_norm(task, steps, seed)
    config = engine_config(task, population, threads, steps, seed)
    with quiet_native_output():
        evaluator = Evaluator(config, population, threads=threads)
    try:
        clocks: dict[int, tuple[float, float]] = {}
        for k, lane in enumerate(evaluator.lanes):

            def timed(*args, _run=lane.run, _k=k, **kwargs):
                wall, cpu = time.perf_counter(), time.thread_time()
                _run(*args, **kwargs)
                clocks[_k] = (time.perf_counter() - wall, time.thread_time() - cpu)

            lane.run = timed  # an instance attribute over the method, for this evaluator only
        rng = np.random.default_rng([seed, 0x1A7E])
        rows = []
        for generation in range(evaluations):
            genomes = rng.uniform(-1.0, 1.0, (population, evaluator.genome_size))
            start = time.perf_counter()
            evaluator.evaluate(genomes, generation, norm)
            wall = time.perf_counter() - start
            lanes = [clocks[k] for k in range(len(evaluator.lanes))]
            thread_seconds = len(lanes) * wall
            slowest = max(lane_wall for lane_wall, _ in lanes)
            rows.append(
                dict(
                    wall=wall,
                    lanes=[dict(wall=lane_wall, cpu=lane_cpu) for lane_wall, lane_cpu in lanes],
                    idle_at_end=sum(slowest - lane_wall for lane_wall, _ in lanes) / thread_seconds,
                    waiting_in_lanes=sum(max(lane_wall - lane_cpu, 0.0) for lane_wall, lane_cpu in lanes)
                    / thread_seconds,
                )
            )
        return rows
    finally:
        evaluator.close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HalfCheetah-v5")
    parser.add_argument("--population", type=int, default=512, help="simulations (one repeat each)")
    parser.add_argument("--steps", type=int, default=1000, help="steps per rollout")
    parser.add_argument("--evaluations", type=int, default=4)
    parser.add_argument("--threads", type=int, default=2, help="lanes")
    args = parser.parse_args(argv)
    rows = measure(args.task, args.population, args.steps, args.evaluations, args.threads)
    print(f"{args.task}, P = {args.population}, {args.steps} steps, {args.threads} lanes (s; shares of threads x wall)")
    for k, row in enumerate(rows):
        lanes = "  ".join(
            f"lane {i}: {lane['wall']:.2f} wall {lane['cpu']:.2f} CPU" for i, lane in enumerate(row["lanes"])
        )
        print(
            f"evaluation {k + 1}: {row['wall']:.2f} s  {lanes}  idle at the end {100 * row['idle_at_end']:.1f} %, "
            f"in the lanes {100 * row['waiting_in_lanes']:.1f} %"
        )


if __name__ == "__main__":
    main()
