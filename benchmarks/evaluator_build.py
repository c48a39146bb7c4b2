"""What building an evaluator costs by its number of lanes: pools, the policy and its kernels.

    python -m benchmarks.evaluator_build --task HalfCheetah-v5 --lanes 1,2,3,2

Builds (and closes) one `Evaluator` per entry of --lanes, in this order and in one process, and
prints the seconds each took. A step kernel is compiled per policy (Taichi transforms its source
again, and compiles it with LLVM unless its offline cache holds that kernel for that field tree);
since 2026-12-22 the lanes step rows of one policy, so the lane count no longer multiplies that.
Run it twice: the first run in a process fills the cache for later ones.
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> list[float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HalfCheetah-v5", help="task id")
    parser.add_argument("--condition", default="E", help="condition preset")
    parser.add_argument("--individuals", type=int, default=7, help="individuals per evaluator")
    parser.add_argument("--repeats", type=int, default=2, help="rollouts per individual")
    parser.add_argument("--lanes", default="1,2,3,2", help="comma-separated lane counts, built in this order")
    args = parser.parse_args(argv)

    from engine import config as cfg
    from engine.evaluate import Evaluator

    config = cfg.resolve(
        task=args.task, condition=args.condition, options={"repeats": args.repeats, "task": {"steps": 20}}
    )
    seconds = []
    for lanes in (int(x) for x in args.lanes.split(",")):
        start = time.perf_counter()
        evaluator = Evaluator(config, args.individuals, threads=lanes)
        seconds.append(time.perf_counter() - start)
        built = len(evaluator.lanes)
        evaluator.close()
        print(f"{args.task} {args.condition}, {args.individuals} x {args.repeats}: {built} lanes {seconds[-1]:.2f} s")
    return seconds


if __name__ == "__main__":
    main()
