"""Env-steps/s of N HalfCheetahs: physics alone vs the pool (obs + reward) vs make_vec.

    python benchmarks/bench_envs.py [--num-envs 512] [--threads 1 2] [--steps 200] [--repeats 5]

For each thread count the three variants run interleaved, `repeats` times, `steps` control steps
each (after a warm-up); the table gives the median env-steps/s and the range over the repeats.
"Physics alone" is mujoco.batch.Batch.step(nstep=frame_skip) after writing random controls, the
floor that the pool's observation and reward must stay close to.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import mujoco.batch
import numpy as np

import envs


def _rate(fn, actions, num_envs) -> float:
    start = time.perf_counter()
    for a in actions:
        fn(a)
    return len(actions) * num_envs / (time.perf_counter() - start)


def bench(task_id: str, num_envs: int, threads: int, steps: int, repeats: int, seed: int = 0) -> dict:
    pool = envs.make_pool(task_id, num_envs, threads=threads)
    vec = envs.make_vec(task_id, num_envs, threads=threads)
    batch = mujoco.batch.Batch(pool.models[0], num_envs, threads)
    ctrl = batch.bind("ctrl")
    frame_skip = pool.task.frame_skip
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, num_envs, pool.act_dim)).astype(np.float32)

    def physics(a):
        ctrl[...] = a
        batch.step(nstep=frame_skip)

    variants = {"physics alone": physics, "pool.step": pool.step, "make_vec step": vec.step}
    batch.reset()
    pool.reset(np.arange(num_envs) + seed)
    vec.reset(seed=seed)
    for fn in variants.values():  # warm-up: caches, lazily bound fields, thread start
        _rate(fn, actions[:5], num_envs)
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name, fn in variants.items():
            rates[name].append(_rate(fn, actions, num_envs))
    pool.close()
    vec.close()
    return rates


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HalfCheetah-v5")
    parser.add_argument("--num-envs", type=int, default=512)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"{args.task}, {args.num_envs} envs, {args.steps} steps x {args.repeats} interleaved repeats")
    print(f"{'threads':>7}  {'variant':<14} {'median env-steps/s':>19}  {'range':>17}  {'vs physics':>10}")
    for threads in args.threads:
        rates = bench(args.task, args.num_envs, threads, args.steps, args.repeats)
        floor = statistics.median(rates["physics alone"])
        for name, values in rates.items():
            med = statistics.median(values)
            spread = f"{min(values):>8,.0f}-{max(values):<8,.0f}"
            print(f"{threads:>7}  {name:<14} {med:>19,.0f}  {spread}  {med / floor:>9.0%}")
