"""What a rollout's start costs the pool: seeding and reset draws, batched against one per simulation.

    python -m benchmarks.reset_cost [--tasks HalfCheetah-v5,han/Go1Walk-v0,Ant-v5] [--sims 256]

For each task, a pool of `sims` simulations (one thread, no info: the evaluator's) and, in the same
run, alternating, medians of 15 rounds of each (thread CPU, fresh seeds every round):

- seeding: `envs.seeding.reseed` of the pool's kept generators, against Gymnasium's
  `np_random(seed)` per simulation (a new `Generator(PCG64(seed))` each, what the pool did before);
- draws: `Task.reset_states` for the batch, against `Task.reset_state` per simulation with the
  rows written one by one;
- the whole `Pool.reset(seeds)` (MuJoCo's reset and forward, the observations) for scale.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from gymnasium.utils import seeding

import envs
from envs.seeding import reseed

ROUNDS = 15


def _thread_ms(fn) -> float:
    start = time.thread_time()
    fn()
    return (time.thread_time() - start) * 1e3


def measure(task_id: str, sims: int) -> dict:
    pool = envs.make_pool(task_id, sims, threads=1, info=False)
    try:
        pool.reset(np.arange(sims))
        task, qpos, qvel = pool.task, pool.sims.qpos, pool.sims.qvel
        generators = [np.random.default_rng() for _ in range(sims)]
        models = [pool.models[i % len(pool.models)] for i in range(sims)]
        init_qpos, init_qvel = (np.stack(part) for part in zip(*(task.initial_state(m) for m in models)))
        times: dict[str, list[float]] = {key: [] for key in ("reseed", "np_random", "rows", "per_sim", "reset")}

        def per_simulation_draws():
            for i, (rng, model) in enumerate(zip(generators, models)):
                qpos[i], qvel[i] = task.reset_state(rng, model, init_qpos[i], init_qvel[i])

        def batched_draws():
            q, v = task.reset_states(generators, models, init_qpos, init_qvel)
            qpos[...], qvel[...] = q, v

        for r in range(ROUNDS):
            seeds = (np.arange(sims) + sims * (r + 1)).tolist()
            pairs = [
                ("reseed", lambda seeds=seeds: reseed(generators, seeds)),
                ("np_random", lambda seeds=seeds: [seeding.np_random(s) for s in seeds]),
                ("rows", batched_draws),
                ("per_sim", per_simulation_draws),
            ]
            for key, fn in pairs if r % 2 == 0 else pairs[::-1]:
                times[key].append(_thread_ms(fn))
            times["reset"].append(_thread_ms(lambda seeds=seeds: pool.reset(seeds)))
        return {key: statistics.median(values) for key, values in times.items()}
    finally:
        pool.close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="HalfCheetah-v5,han/Go1Walk-v0,Ant-v5", help="comma-separated task ids")
    parser.add_argument("--sims", type=int, default=256, help="simulations in the pool")
    args = parser.parse_args(argv)
    print(f"thread CPU per reset of {args.sims} simulations, ms (median of {ROUNDS}); batched / per simulation")
    for task_id in args.tasks.split(","):
        m = measure(task_id, args.sims)
        print(
            f"  {task_id:16s} seeding {m['reseed']:6.2f} / {m['np_random']:6.2f} ({m['reseed'] / m['np_random']:.2f}x)"
            f"   draws {m['rows']:6.2f} / {m['per_sim']:6.2f} ({m['rows'] / m['per_sim']:.2f}x)"
            f"   whole Pool.reset {m['reset']:6.2f}"
        )


if __name__ == "__main__":
    main()
