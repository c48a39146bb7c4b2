"""What drawing a generation's rollout seeds costs: `engine.evaluate.rollout_seeds` (SeedSequence's
hash for every rollout at once) against one numpy SeedSequence per rollout, the same seeds.

    python -m benchmarks.seed_cost [--rate 90000] [--steps 1000]

Prints the median of 7 draws of both streams (environment and initial weights) for P = 512 and
8192, with 1 and 4 repeats, each way, and the engine's time as a share of a generation of `--steps`
steps at the engine's rate (`--rate`, env-steps/s; `python run.py bench` gives it). The seeds are
drawn on the main thread while the lanes wait for them.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from engine.evaluate import rollout_seeds


def one_seedsequence_each(run_seed: int, generation: int, individuals: np.ndarray, repeats: int, stream: int):
    """The same seeds, one numpy SeedSequence per rollout (what rollout_seeds computes)."""
    head = [run_seed, stream, generation + 1]
    return np.array(
        [
            np.random.SeedSequence(head + [int(i), r]).generate_state(1)[0]
            for i in individuals.tolist()
            for r in range(repeats)
        ],
        np.uint32,
    )


def _median_seconds(draw, individuals: np.ndarray, repeats: int) -> float:
    times = []
    for _ in range(7):
        start = time.perf_counter()
        draw(3, 7, individuals, repeats, 0)
        draw(3, 7, individuals, repeats, 1)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=90_000.0, help="engine env-steps/s for the share")
    parser.add_argument("--steps", type=int, default=1000, help="steps per rollout for the share")
    args = parser.parse_args(argv)
    for population, repeats in ((512, 1), (512, 4), (8192, 1), (8192, 4)):
        individuals = np.arange(population)
        assert np.array_equal(
            rollout_seeds(3, 7, individuals, repeats, 0), one_seedsequence_each(3, 7, individuals, repeats, 0)
        )
        engine = _median_seconds(rollout_seeds, individuals, repeats)
        numpy_way = _median_seconds(one_seedsequence_each, individuals, repeats)
        generation = population * repeats * args.steps / args.rate
        print(
            f"P={population:5d} repeats={repeats}: {engine * 1e3:6.2f} ms per generation "
            f"({100 * engine / generation:.3f} % of a {generation:.1f} s generation); "
            f"one SeedSequence each {numpy_way * 1e3:7.1f} ms (x{numpy_way / engine:.0f})"
        )


if __name__ == "__main__":
    main()
