"""One native physics thread per lane against two: the same evaluations, interleaved, paired.

    python -m benchmarks.physics_threads [--task HalfCheetah-v5] [--population 512] [--repeats 1]
                                         [--steps 1000] [--evaluations 9] [--threads 2]

`Evaluator(physics_threads=k)` steps each lane's `mujoco.batch.Batch` on k native threads: with
k = 2 the lane's own and a helper, which can step one lane's physics on a core that another lane
leaves idle (waiting for the GIL, or done with its rollout while the other still runs), at the
price of the batch's hand-off between its threads every step. This builds both evaluators side by
side (condition E, the task's file) and runs the same U(-1, 1) genomes through each in turn, the
order alternating from one evaluation to the next so that a steady drift cancels, and prints the
medians of each one's wall and process CPU seconds per evaluation and of the paired ratios (two
threads over one) with their ranges. The first evaluation of each is a warm-up and left out.
The returns are compared too: they must be the same bit for bit.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .throughput.measure import priming_norm
from .throughput.ways import engine_config, quiet_native_output


def measure(
    task: str, population: int, repeats: int, steps: int, evaluations: int, threads: int, seed: int = 0
) -> dict:
    """Per evaluation (warm-up included) and per physics thread count, (wall, process CPU) seconds;
    the lanes' sizes and each evaluator's pools' thread counts."""
    from engine import config as cfg
    from engine.evaluate import Evaluator

    norm, _ = priming_norm(task, steps, seed)
    config = cfg.validate(cfg.merge(engine_config(task, population, threads, steps, seed), {"repeats": repeats}))
    evaluators = {}
    try:
        with quiet_native_output():
            for k in (1, 2):
                evaluators[k] = Evaluator(config, population, threads=threads, physics_threads=k)
        rng = np.random.default_rng([seed, 0x2B7])
        times: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
        for generation in range(evaluations):
            genomes = rng.uniform(-1.0, 1.0, (population, evaluators[1].genome_size))
            returns = []
            for k in (1, 2) if generation % 2 == 0 else (2, 1):
                wall, cpu = time.perf_counter(), time.process_time()
                returns.append(evaluators[k].evaluate(genomes, generation, norm).returns)
                times[k].append((time.perf_counter() - wall, time.process_time() - cpu))
            if not np.array_equal(returns[0], returns[1]):
                raise AssertionError("the returns differ between one and two physics threads per lane")
        return dict(
            times=times,
            lanes=[lane.n for lane in evaluators[1].lanes],
            pool_threads={k: [lane.pool.threads for lane in e.lanes] for k, e in evaluators.items()},
        )
    finally:
        for evaluator in evaluators.values():
            evaluator.close()


def summary(times: dict) -> dict:
    """Medians per thread count and of the paired ratios (two over one), warm-up left out."""
    one, two = np.array(times[1][1:]), np.array(times[2][1:])
    ratio = two / one
    return dict(
        one=np.median(one, axis=0),
        two=np.median(two, axis=0),
        ratio=np.median(ratio, axis=0),
        low=ratio.min(axis=0),
        high=ratio.max(axis=0),
        pairs=len(ratio),
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HalfCheetah-v5")
    parser.add_argument("--population", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=1, help="rollouts per individual")
    parser.add_argument("--steps", type=int, default=1000, help="steps per rollout")
    parser.add_argument("--evaluations", type=int, default=9, help="per evaluator, the first a warm-up")
    parser.add_argument("--threads", type=int, default=2, help="lanes")
    args = parser.parse_args(argv)
    if args.evaluations < 2:
        parser.error("--evaluations must be at least 2 (the first is a warm-up)")
    result = measure(args.task, args.population, args.repeats, args.steps, args.evaluations, args.threads)
    s = summary(result["times"])
    print(
        f"{args.task}, P = {args.population} x {args.repeats} repeats, {args.steps} steps, lanes of "
        f"{result['lanes']} simulations; pools' threads {result['pool_threads'][1]} and {result['pool_threads'][2]}"
    )
    for k, key in ((1, "one"), (2, "two")):
        print(f"{k} physics thread(s) per lane: wall {s[key][0]:.3f} s, process CPU {s[key][1]:.3f} s (medians)")
    pairs = f"{s['pairs']} pair{'s' if s['pairs'] != 1 else ''}"
    wall, cpu = (f"{s['ratio'][i]:.3f} ({s['low'][i]:.3f}-{s['high'][i]:.3f})" for i in (0, 1))
    print(f"two over one, {pairs}: wall {wall}, process CPU {cpu}; returns identical")


if __name__ == "__main__":
    main()
