"""Where one lane's CPU goes per control step, section by section, and what cold caches cost it.

    python -m benchmarks.lane_profile [--task HalfCheetah-v5] [--sims 256] [--steps 300] [--rounds 3]
        [--kernel-steps 400]

One lane (one thread, as each of the evaluator's lanes) evaluates `sims` U(-1, 1) genomes of
condition E with a primed normalizer, `rounds` times after a warm-up evaluation; each section's
thread CPU is summed over the evaluation and printed in us per lane-step (median over the rounds)
and as a share of the physics: MuJoCo's step; the task's `_get_obs` and `_get_reward`; the rest of
`Pool.step` (action checks, warning counters, flags, extras); the policy kernel; the rest of
`Rollout.act` (normalization, clipping); the observation statistics; `Rollout.end_episodes`; and
the rest of the lane (resets, genomes, W0 once per rollout, the loop itself). A task with a fused
step (`Task._fused_step`: every Gymnasium task and Go1) calls its hooks only for the steps of some
of its simulations, so its observation and reward land in the rest of `Pool.step`.

`bench` splits a lane's time in four coarser parts; this is for finding what a task or a kernel
costs inside a lane. The last lines step the same kernel on the lane's last observations (whole
cycles of `update_every`): back to back (warm caches), and after idle gaps (the thread spinning
on the clock, touching almost no memory). In a lane it runs once per lane-step, milliseconds of
physics after its last call, and pays for whatever of its state (genomes, weights, averaging
buffers) the caches lost meanwhile; the gaps show how much of that is time alone (caches shared
with other cores or tenants) rather than the physics' own memory. The task's `_get_obs` is timed
the same way, right after a physics step of every simulation and then again at once on the same
state: the difference is what its code and data (the interpreter's and numpy's included) cost
coming back into the caches.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from .throughput.measure import priming_norm
from .throughput.ways import engine_config, quiet_native_output

#: Idle gaps (ms) before each kernel step in the cache-decay measurement.
GAPS_MS = (0.25, 1.0, 2.0, 8.0)

#: (key, label) of the printed sections, in order; "all" is the lane's whole run.
SECTIONS = (
    ("physics", "physics (MuJoCo's step)"),
    ("observation", "task _get_obs"),
    ("reward", "task _get_reward"),
    ("pool", "rest of Pool.step"),
    ("kernel", "policy kernel"),
    ("act", "normalization, clipping"),
    ("statistics", "observation statistics"),
    ("episodes", "end_episodes"),
    ("lane", "rest of the lane"),
)


def _clock(owner, name: str, totals: dict, key: str, calls: str | None = None) -> None:
    """Replace owner.name by a wrapper adding its thread CPU to totals[key] (an instance attribute),
    and counting its calls in totals[calls]."""
    inner = getattr(owner, name)

    def clocked(*args, **kwargs):
        if calls is not None:
            totals[calls] += 1
        start = time.thread_time_ns()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[key] += time.thread_time_ns() - start

    setattr(owner, name, clocked)


def _spin(ns: int) -> None:
    """Keep the thread busy for ns without touching memory beyond the interpreter's own."""
    end = time.perf_counter_ns() + ns
    while time.perf_counter_ns() < end:
        pass


def _observation_after_physics(pool, steps: int, seed: int) -> tuple[float, float]:
    """Median us of the task's `_get_obs` over every simulation right after each of `steps` physics
    steps (random controls), and of the same call repeated at once."""
    from envs.task import Frame

    rng = np.random.default_rng([seed, 0x0B5])
    task, sims = pool.task, pool.sims
    out = np.empty((pool.num_envs, pool.obs_dim))
    after, again = [], []
    for _ in range(steps):
        sims.ctrl[...] = rng.uniform(-1.0, 1.0, sims.ctrl.shape)
        sims.step(None, task.frame_skip)
        for times in (after, again):
            start = time.perf_counter_ns()
            task._get_obs(Frame(sims, None), out)
            times.append(time.perf_counter_ns() - start)
    return statistics.median(after) / 1e3, statistics.median(again) / 1e3


def measure(task: str, sims: int, steps: int, rounds: int, seed: int = 0, kernel_steps: int = 400) -> dict:
    """{"sections": {key: us per lane-step}, "lane_steps", "kernel_warm": us per step warm,
    "kernel_after_gap": {gap in ms: us per step after that idle gap}, "observation_after_physics"
    and "observation_again": us of `_get_obs` right after a physics step and repeated at once}."""
    from engine.evaluate import Evaluator

    norm, _ = priming_norm(task, steps, seed)
    with quiet_native_output():
        evaluator = Evaluator(engine_config(task, sims, 1, steps, seed), sims, threads=1)
    try:
        (lane,) = evaluator.lanes
        pool, policy, rollout = lane.pool, lane.policy, lane.rollout
        clocks = ("physics", "observation", "reward", "pool_all", "kernel", "act_all", "statistics", "episodes", "all")
        totals = dict.fromkeys((*clocks, "lane_steps"), 0)
        _clock(pool.sims, "step", totals, "physics")
        _clock(pool.task, "_get_obs", totals, "observation")
        _clock(pool.task, "_get_reward", totals, "reward")
        _clock(pool, "step", totals, "pool_all", calls="lane_steps")
        _clock(policy, "step", totals, "kernel")
        _clock(rollout, "act", totals, "act_all")
        _clock(lane.seen, "add", totals, "statistics")
        _clock(lane.seen, "add_live", totals, "statistics")
        _clock(rollout, "end_episodes", totals, "episodes")
        _clock(lane, "run", totals, "all")
        genomes = np.random.default_rng([seed, 0x1A9E]).uniform(-1.0, 1.0, (sims, evaluator.genome_size))
        per_round: list[dict] = []
        lane_steps = 0
        for k in range(rounds + 1):  # the first evaluation warms up (allocations, caches of the run)
            for key in totals:
                totals[key] = 0
            evaluator.evaluate(genomes, 1, norm)
            if k == 0:
                continue
            lane_steps = max(1, totals["lane_steps"])
            t = {key: totals[key] / 1e3 / lane_steps for key in clocks}
            per_round.append(
                {
                    "physics": t["physics"],
                    "observation": t["observation"],
                    "reward": t["reward"],
                    "pool": t["pool_all"] - t["physics"] - t["observation"] - t["reward"],
                    "kernel": t["kernel"],
                    "act": t["act_all"] - t["kernel"],
                    "statistics": t["statistics"],
                    "episodes": t["episodes"],
                    "lane": t["all"] - t["pool_all"] - t["act_all"] - t["statistics"] - t["episodes"],
                    "all": t["all"],
                }
            )
        sections = {key: statistics.median(r[key] for r in per_round) for key in per_round[0]}
        # the same kernel back to back (its state runs on; the next evaluation resets it)
        cycle = max(1, int(getattr(policy, "update_every", 1)))
        repeats = max(cycle, kernel_steps // cycle * cycle)
        obs, actions = rollout.policy_obs, rollout.actions
        totals["kernel"] = 0
        for _ in range(repeats):
            policy.step(obs, out=actions)
        warm = totals["kernel"] / 1e3 / repeats
        after_gap = {}
        for gap in GAPS_MS:
            totals["kernel"] = 0
            for _ in range(repeats):
                _spin(int(gap * 1e6))
                policy.step(obs, out=actions)
            after_gap[gap] = totals["kernel"] / 1e3 / repeats
        # the lane's simulations, stepped on from where the last evaluation left them
        observation_after, observation_again = _observation_after_physics(pool, max(1, kernel_steps // 4), seed)
        return {
            "sections": sections,
            "lane_steps": lane_steps,
            "kernel_warm": warm,
            "kernel_after_gap": after_gap,
            "observation_after_physics": observation_after,
            "observation_again": observation_again,
        }
    finally:
        evaluator.close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="HalfCheetah-v5")
    parser.add_argument("--sims", type=int, default=256, help="simulations of the lane (one repeat each)")
    parser.add_argument("--steps", type=int, default=300, help="steps per rollout")
    parser.add_argument("--rounds", type=int, default=3, help="measured evaluations (after one warm-up)")
    parser.add_argument("--kernel-steps", type=int, default=400, help="kernel steps per warm or gap measurement")
    args = parser.parse_args(argv)
    result = measure(args.task, args.sims, args.steps, args.rounds, kernel_steps=args.kernel_steps)
    s = result["sections"]
    physics = s["physics"]
    print(
        f"{args.task}: one lane of {args.sims} simulations, {args.steps} steps, thread CPU per lane-step "
        f"(us, median of {args.rounds} evaluations) and as % of the physics"
    )
    for key, label in SECTIONS:
        share = "" if key == "physics" else f"  {100 * s[key] / physics:6.2f} %"
        print(f"  {label:26s} {s[key]:9.1f}{share}")
    rest = s["all"] - physics
    print(f"  {'all but physics':26s} {rest:9.1f}  {100 * rest / physics:6.2f} %")
    warm = result["kernel_warm"]
    print(f"  the kernel back to back on warm caches: {warm:.1f} us per step ({s['kernel'] / warm:.1f}x in the lane)")
    gaps = result["kernel_after_gap"]
    print(
        "  the kernel after idle gaps of "
        + " / ".join(f"{gap:g}" for gap in gaps)
        + " ms: "
        + " / ".join(f"{us:.1f}" for us in gaps.values())
        + f" us per step (the lane's step: {physics / 1e3:.1f} ms of physics)"
    )
    print(
        f"  task _get_obs right after a physics step / repeated at once: {result['observation_after_physics']:.1f}"
        f" / {result['observation_again']:.1f} us"
    )


if __name__ == "__main__":
    main()
