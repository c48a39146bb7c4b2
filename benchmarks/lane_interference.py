"""Does one lane's physics get slower because of what the other lane does? Physics alone, two lanes.

    python -m benchmarks.lane_interference [--task han/Go1Walk-v0] [--sims 256] [--steps 200]
                                           [--rounds 5] [--work-us 1000]

The engine's lanes each step their own `mujoco.batch.Batch` (their own compiled model; single-
threaded here, as the evaluator's lanes below `engine.evaluate.HELPER_MIN_SIMS` simulations), while
the replay floor steps one batch with a thread per core. Both start from the same states
and apply the same random actions here, with nothing else running, so any difference in
their CPU per env-step is the split's own. Then lane A steps physics only while lane B, after each
of its physics steps, does `--work-us` of thread CPU of another kind: a Python loop (the
interpreter, almost no memory), sums over a 4 MB array (memory beyond L2) and small numpy calls (a
task's obs and reward terms): lane A's physics CPU per env-step tells how much the other core's
kind of work slows it (through the shared L3 and memory, or the host). Thread CPU
(`time.thread_time`), medians of the rounds, each round running every variant once.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time

import numpy as np

from .throughput.ways import quiet_native_output

#: Lane B's kinds of work between its physics steps ("two lanes, own models" is the one without).
WORK_KINDS = ("Python loop", "sums over 4 MB", "small numpy calls")


def _work(kind: str, seconds: float, big: np.ndarray, small: list[np.ndarray]) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        if kind == "Python loop":
            x = 0
            for i in range(200):
                x += i
        elif kind == "sums over 4 MB":
            big.sum()
        else:
            for a in small:
                np.exp(a * 2.0 + 1.0)


class _Setup:
    """The task's model, start states and actions, shared by every variant."""

    def __init__(self, task: str, sims: int, steps: int, seed: int):
        import envs
        from envs.task import task_class

        self.task = task_class(task)()
        self.sims, self.steps = sims, steps
        with quiet_native_output():
            self.model = self._compile()
            with envs.make_pool(task, sims, threads=1, info=False) as pool:
                pool.reset(list(range(sims)))
                self.qpos, self.qvel = pool.sims.qpos.copy(), pool.sims.qvel.copy()
        self.actions = np.random.default_rng(seed).uniform(-1, 1, (steps, sims, self.model.nu))

    def _compile(self):
        return self.task.build_models(1, np.zeros(1, int))[0]

    def batch(self, rows: slice, threads: int, model=None):
        import mujoco.batch

        batch = mujoco.batch.Batch(model or self.model, rows.stop - rows.start, threads)
        batch.bind("qpos")[...] = self.qpos[rows]
        batch.bind("qvel")[...] = self.qvel[rows]
        batch.forward(None)
        return batch


def _step_all(setup: _Setup, batch, rows: slice, step: int) -> None:
    batch.bind("ctrl")[...] = setup.actions[step % setup.steps, rows]
    batch.step(None, nstep=setup.task.frame_skip)


def one_batch(setup: _Setup, threads: int = 2) -> float:
    """Process CPU per env-step (us) of one batch with `threads` native threads (the replay's way)."""
    batch = setup.batch(slice(0, setup.sims), threads)
    start = time.process_time()
    for step in range(setup.steps):
        _step_all(setup, batch, slice(0, setup.sims), step)
    return (time.process_time() - start) * 1e6 / (setup.sims * setup.steps)


def two_lanes(setup: _Setup, own_models: bool, kind: str | None = None, work_us: float = 0.0) -> float:
    """Lane A's physics CPU per env-step (us) while lane B steps its half and then does `kind`
    of work (None: none) for work_us after each step; own_models: each lane its own compiled model."""
    half = setup.sims // 2
    rows = (slice(0, half), slice(half, setup.sims))
    with quiet_native_output():
        models = (setup.model, setup._compile() if own_models else setup.model)
    batches = [setup.batch(r, 1, m) for r, m in zip(rows, models)]
    big, small = np.ones(1 << 19), [np.ones(128) for _ in range(40)]
    physics = [0.0, 0.0]
    done = threading.Event()

    def lane(k: int) -> None:
        step = 0
        while (step < setup.steps) if k == 0 else not done.is_set():
            start = time.thread_time()
            _step_all(setup, batches[k], rows[k], step)
            physics[k] += time.thread_time() - start
            if k == 1 and kind is not None:
                _work(kind, work_us * 1e-6, big, small)
            step += 1
        if k == 0:
            done.set()

    other = threading.Thread(target=lane, args=(1,))
    other.start()
    lane(0)
    other.join()
    return physics[0] * 1e6 / (half * setup.steps)


def measure(task: str, sims: int, steps: int, rounds: int, work_us: float, seed: int = 0) -> dict:
    """Medians over rounds (us per env-step): the one-batch way's process CPU, lane A's physics with
    own and with one shared model, and lane A's physics beside each kind of lane-B work."""
    setup = _Setup(task, sims, steps, seed)
    results: dict[str, list[float]] = {}
    for _ in range(rounds):
        runs = {
            "one batch, 2 threads (process CPU)": lambda: one_batch(setup),
            "two lanes, own models": lambda: two_lanes(setup, True),
            "two lanes, one model": lambda: two_lanes(setup, False),
        }
        for kind in WORK_KINDS:
            runs[f"lane B: {kind}"] = lambda kind=kind: two_lanes(setup, True, kind, work_us)
        for name, run in runs.items():
            results.setdefault(name, []).append(run())
    return {name: statistics.median(values) for name, values in results.items()} | {
        "ranges": {name: (min(values), max(values)) for name, values in results.items()}
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="han/Go1Walk-v0")
    parser.add_argument("--sims", type=int, default=256, help="simulations of both lanes together")
    parser.add_argument("--steps", type=int, default=200, help="control steps per measurement")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--work-us", type=float, default=1000.0, help="lane B's other work after each step, us")
    args = parser.parse_args(argv)
    if args.sims < 2 or args.steps < 1 or args.rounds < 1 or args.work_us < 0:
        parser.error("need --sims >= 2, --steps >= 1, --rounds >= 1, --work-us >= 0")
    result = measure(args.task, args.sims, args.steps, args.rounds, args.work_us)
    print(
        f"{args.task}: {args.sims} simulations, {args.steps} steps, physics CPU per env-step (us, median of "
        f"{args.rounds} rounds; lane B's work {args.work_us:.0f} us after each of its steps)"
    )
    for name, (low, high) in result["ranges"].items():
        print(f"  {name:38s} {result[name]:8.1f}   ({low:.1f}-{high:.1f})")


if __name__ == "__main__":
    main()
