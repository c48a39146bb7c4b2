"""What MuJoCo's per-stage timers cost: physics CPU per env-step with the bindings' timer callback
and without it (what `import envs` leaves: `envs.simulators.stop_mujoco_timers`).

    python -m benchmarks.mujoco_timers [--tasks HalfCheetah-v5,Ant-v5] [--population 128] [--rounds 12]

One pool per task (the engine's backend for it, one thread), stepped with fixed random actions
through the task's own `apply_actions` (physics alone), in rounds that switch the callback on and
off, the order reversed every other round; prints the medians of process CPU per env-step and the
median of the per-round ratios (off / on). The trajectories are the same either way (the timers
feed nothing back; `tests/envs/test_mujoco_hygiene.py` checks it).
"""

from __future__ import annotations

import argparse
import ctypes
import glob
import os
import statistics
import time

import mujoco
import numpy as np

STEPS_PER_BLOCK = 200


def _timer_slot() -> ctypes.c_void_p:
    path = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))[0]
    return ctypes.c_void_p.in_dll(ctypes.CDLL(path), "mjcb_time")


def measure(task: str, population: int, rounds: int, bindings_timer: int) -> dict:
    import envs
    from engine import config as cfg

    slot = _timer_slot()
    pool = envs.make_pool(task, population, threads=1, **cfg.resolve(task=task).task.kwargs)
    try:
        pool.reset(np.arange(population))
        act_dim = pool.sims.ctrl.shape[1]
        actions = np.random.default_rng(0).uniform(-1, 1, (50, population, act_dim)).astype(np.float32)
        cpu: dict[str, list[float]] = {"on": [], "off": []}
        for r in range(rounds):
            for mode in ("on", "off") if r % 2 == 0 else ("off", "on"):
                slot.value = bindings_timer if mode == "on" else None
                start = time.process_time()
                for k in range(STEPS_PER_BLOCK):
                    pool.task.apply_actions(pool.sims, actions[k % len(actions)], None)
                cpu[mode].append((time.process_time() - start) * 1e6 / (STEPS_PER_BLOCK * population))
    finally:
        slot.value = None
        pool.close()
    return dict(
        task=task,
        on_us=statistics.median(cpu["on"]),
        off_us=statistics.median(cpu["off"]),
        off_over_on=statistics.median(off / on for on, off in zip(cpu["on"], cpu["off"])),
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="HalfCheetah-v5,Ant-v5,han/Go1Walk-v0")
    parser.add_argument("--population", type=int, default=128)
    parser.add_argument("--rounds", type=int, default=12)
    args = parser.parse_args(argv)
    bindings_timer = _timer_slot().value  # what `import mujoco` installed, before envs clears it
    if bindings_timer is None:
        raise SystemExit("error: MuJoCo's timer callback is not set in this process: nothing to compare")
    print(f"physics CPU per env-step, {args.population} simulations, 1 thread, {args.rounds} rounds")
    print("| task | timers on (us) | off (us) | off / on (median of rounds) |")
    print("|---|--:|--:|--:|")
    for task in args.tasks.split(","):
        row = measure(task, args.population, args.rounds, bindings_timer)
        print(f"| {row['task']} | {row['on_us']:.1f} | {row['off_us']:.1f} | {row['off_over_on']:.3f} |")


if __name__ == "__main__":
    main()
