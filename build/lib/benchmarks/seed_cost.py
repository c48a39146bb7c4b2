"""What drawing a generation's rollout seeds costs: one numpy SeedSequence per rollout and stream.

    python -m benchmarks.seed_cost

Prints the median of 7 draws of both streams (environment and initial weights) for P = 512 and
8192, with 1 and 4 repeats, and that time as a share of a 1000-step generation at the engine's
measured rate (`--rate`, env-steps/s; `python run.py bench` gives it: ~44k for HalfCheetah on 2
cores). The engine used a vectorized copy of SeedSequence's hash until it was measured under 1 %.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from engine.evaluate import rollout_seeds


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=44_000.0, help="engine env-steps/s for the share")
    parser.add_argument("--steps", type=int, default=1000, help="steps per rollout for the share")
    args = parser.parse_args(argv)
    for population, repeats in ((512, 1), (512, 4), (8192, 1), (8192, 4)):
        individuals = np.arange(population)
        times = []
        for _ in range(7):
            start = time.perf_counter()
            rollout_seeds(3, 7, individuals, repeats, 0)
            rollout_seeds(3, 7, individuals, repeats, 1)
            times.append(time.perf_counter() - start)
        seconds = statistics.median(times)
        generation = population * repeats * args.steps / args.rate
        print(
            f"P={population:5d} repeats={repeats}: seeds {seconds * 1e3:7.1f} ms per generation, "
            f"{100 * seconds / generation:.3f} % of a {generation:.0f} s generation"
        )


if __name__ == "__main__":
    main()
