"""The lanes' physics layouts against each other: the same evaluations, interleaved, paired.

    python -m benchmarks.physics_threads [--task HalfCheetah-v5] [--population 512] [--repeats 1]
                                         [--steps 1000] [--evaluations 9] [--threads 2]

Three evaluators of the same config (condition E, the task's file), each with its own lanes'
layout: the default (`Evaluator(physics_threads=None)`: lanes of at least
`engine.evaluate.HELPER_MIN_SIMS` simulations split into `LANE_PARTS` pools on one native thread
each, whose parts a lane that has finished helps step), one pool per lane on one native thread
(`physics_threads=1`), and one pool per lane whose `mujoco.batch.Batch` steps on two native
threads, the lane's own and a helper (`physics_threads=2`: the default until 2026-12-24, which
pays for the batch's hand-off between its threads every step). The same U(-1, 1) genomes go through
each in turn, the order rotating from one evaluation to the next so that a steady drift cancels;
printed: the medians of each one's wall and process CPU seconds per evaluation and of the paired
ratios over the default, with their ranges. The first evaluation of each is a warm-up and left
out. The returns are compared too: they must be the same bit for bit.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .throughput.measure import priming_norm
from .throughput.ways import engine_config, quiet_native_output

#: (key, Evaluator's physics_threads, label) of the layouts compared; the first is the baseline.
LAYOUTS = (
    ("parts", None, "the default (pool parts, one thread each)"),
    ("one", 1, "one pool per lane, one physics thread"),
    ("two", 2, "one pool per lane, two physics threads"),
)


def measure(
    task: str, population: int, repeats: int, steps: int, evaluations: int, threads: int, seed: int = 0
) -> dict:
    """Per evaluation (warm-up included) and per layout key, (wall, process CPU) seconds; the lanes'
    sizes and each evaluator's lanes' pools as (parts, native threads per part)."""
    from engine import config as cfg
    from engine.evaluate import Evaluator
    from envs.pool import parts_of

    norm, _ = priming_norm(task, steps, seed)
    config = cfg.validate(cfg.merge(engine_config(task, population, threads, steps, seed), {"repeats": repeats}))
    evaluators = {}
    try:
        with quiet_native_output():
            for key, physics_threads, _ in LAYOUTS:
                evaluators[key] = Evaluator(config, population, threads=threads, physics_threads=physics_threads)
        keys = [key for key, _, _ in LAYOUTS]
        rng = np.random.default_rng([seed, 0x2B7])
        times: dict[str, list[tuple[float, float]]] = {key: [] for key in keys}
        for generation in range(evaluations):
            genomes = rng.uniform(-1.0, 1.0, (population, evaluators[keys[0]].genome_size))
            returns = []
            shift = generation % len(keys)
            for key in keys[shift:] + keys[:shift]:
                wall, cpu = time.perf_counter(), time.process_time()
                returns.append(evaluators[key].evaluate(genomes, generation, norm).returns)
                times[key].append((time.perf_counter() - wall, time.process_time() - cpu))
            if not all(np.array_equal(returns[0], other) for other in returns[1:]):
                raise AssertionError("the returns differ between the lanes' layouts")
        return dict(
            times=times,
            lanes=[lane.n for lane in evaluators[keys[0]].lanes],
            pools={
                key: [(len(parts_of(lane.pool)), lane.pool.threads) for lane in e.lanes]
                for key, e in evaluators.items()
            },
        )
    finally:
        for evaluator in evaluators.values():
            evaluator.close()


def summary(times: dict) -> dict:
    """Per layout key: medians of (wall, CPU), and of the paired ratios over the first layout with
    their ranges; warm-up left out."""
    keys = list(times)
    base = np.array(times[keys[0]][1:])
    out = {"pairs": len(base)}
    for key in keys:
        values = np.array(times[key][1:])
        ratio = values / base
        out[key] = dict(median=np.median(values, axis=0), ratio=np.median(ratio, axis=0))
        out[key].update(low=ratio.min(axis=0), high=ratio.max(axis=0))
    return out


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
        f"{result['lanes']} simulations; per lane (pools, native threads per pool): "
        + "; ".join(f"{key} {result['pools'][key]}" for key, _, _ in LAYOUTS)
    )
    pairs = f"{s['pairs']} pair{'s' if s['pairs'] != 1 else ''}"
    for key, _, label in LAYOUTS:
        line = s[key]
        text = f"{label}: wall {line['median'][0]:.3f} s, process CPU {line['median'][1]:.3f} s (medians)"
        if key != LAYOUTS[0][0]:
            wall, cpu = (f"{line['ratio'][i]:.3f} ({line['low'][i]:.3f}-{line['high'][i]:.3f})" for i in (0, 1))
            text += f"; over the default, {pairs}: wall {wall}, process CPU {cpu}"
        print(text)
    print("returns identical")


if __name__ == "__main__":
    main()
