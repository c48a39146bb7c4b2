"""Simulator backends: what runs N MuJoCo simulations of one task, and MuJoCo's process settings.

Backends: `mujoco.batch.Batch` (native threads; bit-identical to one MjData per simulation) unless a
task needs `mj_rnePostConstraint` after the step (Ant's contact forces), which the batch cannot run;
then one MjData per simulation, stepped by `threads` Python threads, one contiguous chunk of
simulations per thread (mj_step releases the GIL). Tasks see either through the `Simulations`
interface. Several one-MjData backends (an evaluator's lanes) can share an `IdleThreads`: a thread
whose own work has ended then steps chunks of the others' simulations instead of waiting.

Process settings, made when this module is imported: MuJoCo's MUJOCO_LOG.TXT is turned off
(MjLogConfig.logto_file; warnings still reach the console once per simulation, as MuJoCo prints
them), and so are MuJoCo's per-stage timers (`stop_mujoco_timers`), which nothing here reads and
which cost a tenth of the physics' CPU. Both are process-wide.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import mujoco
import mujoco.batch  # a submodule: not imported by `import mujoco`
import numpy as np

__all__ = [
    "BatchSimulations",
    "DataSimulations",
    "IdleThreads",
    "Simulations",
    "resolve_threads",
    "silence_mujoco_log_file",
    "stop_mujoco_timers",
]


def silence_mujoco_log_file() -> None:
    """Stop MuJoCo from appending warnings to MUJOCO_LOG.TXT in the working directory.

    MuJoCo's default warning handler prints to the console and also writes the file; MuJoCo 4's
    MjLogConfig turns the file off without replacing the handler (a Python handler would have to
    take the GIL inside the batch's native threads).
    """
    config = mujoco.MjLogConfig.get()
    if config.logto_file:
        config.logto_file = False
        config.set()


silence_mujoco_log_file()

#: Set to 1 to keep MuJoCo's per-stage timers (mjData.timer) running in han's processes.
KEEP_TIMERS_VARIABLE = "HAN_MUJOCO_TIMERS"


def stop_mujoco_timers() -> bool:
    """Stop MuJoCo filling mjData.timer; True when its timer callback is off afterwards.

    MuJoCo times each stage of a step (TM_START / TM_END) through the global `mjcb_time` callback,
    and only when one is set; the Python bindings set one at import (a clock_gettime reader in
    `mujoco._callbacks`, which `mujoco.get_mjcb_time()` does not show and `set_mjcb_time(None)`
    leaves in place). That is dozens of clock reads per env-step: 9 % of an evolve's CPU samples
    sat in clock_gettime and 3 % in `_callbacks` (perf, HalfCheetah), and one HalfCheetah stepped
    4000 times took 14 % less CPU without it, the same trajectory bit for bit (the timers feed
    nothing back). Nothing in han reads mjData.timer, so the callback is cleared in libmujoco
    itself. Set HAN_MUJOCO_TIMERS=1 to keep the timers (e.g. to profile MuJoCo's stages); a
    library that cannot be found leaves them as they are."""
    if os.environ.get(KEEP_TIMERS_VARIABLE, "") not in ("", "0"):
        return False
    folder = os.path.dirname(mujoco.__file__)
    for path in sorted(
        glob.glob(os.path.join(folder, "libmujoco.so*")) + glob.glob(os.path.join(folder, "libmujoco*.dylib"))
    ):
        try:
            callback = ctypes.c_void_p.in_dll(ctypes.CDLL(path), "mjcb_time")
        except (OSError, ValueError):
            continue
        callback.value = None
        return True
    return False


stop_mujoco_timers()


def resolve_threads(threads: int | None, num_envs: int) -> int:
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be a positive int or None (all CPUs), got {threads!r}")
    return int(max(1, min(threads, num_envs)))


class Simulations:
    """What tasks see of the N simulations (see the module docstring)."""

    num_envs: int
    models: tuple[mujoco.MjModel, ...]
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    time: np.ndarray

    @property
    def model(self) -> mujoco.MjModel:
        return self.models[0]

    @functools.cached_property
    def timestep(self) -> float:
        """The physics step, s (fixed once the models are built; read twice a control step)."""
        return float(self.models[0].opt.timestep)

    def array(self, name: str) -> np.ndarray:
        raise NotImplementedError

    def reset(self, ids: np.ndarray | None) -> None:
        """mj_resetData, without mj_forward: the caller writes the state, then calls forward()."""
        raise NotImplementedError

    def forward(self, ids: np.ndarray | None) -> np.ndarray:
        """mj_forward; returns the ids of the simulations in which MuJoCo raised (int array)."""
        raise NotImplementedError

    def step(self, ids: np.ndarray | None, nstep: int) -> np.ndarray:
        """nstep mj_steps; returns the ids of the simulations in which MuJoCo raised."""
        raise NotImplementedError

    def warning_snapshot(self) -> bytes | None:
        """MuJoCo's warning counters (N, warnings) as they are now, for `warnings_rose`; None if
        they are not tracked."""
        return None

    def warnings_rose(self, snapshot: bytes | None) -> np.ndarray | None:
        """(N,) bool: the simulations whose warning total rose since `snapshot`; None when no
        counter changed at all (the usual step: one cheap comparison instead of two row sums)."""
        return None

    def share_idle_threads(self, idle: IdleThreads) -> bool:
        """Let the threads of `idle` step these simulations while their own work is done; False
        where the backend cannot use them (the batch's native threads balance its own work)."""
        return False

    def close(self) -> None:
        pass


_NO_IDS = np.zeros(0, np.intp)


class BatchSimulations(Simulations):
    """`mujoco.batch.Batch`: state rows stepped in native threads."""

    def __init__(self, models: Sequence[mujoco.MjModel], num_envs: int, threads: int):
        self.num_envs = num_envs
        self.models = tuple(models)
        self._batch = mujoco.batch.Batch(self.models[0], num_envs, threads)
        if len(self.models) > 1:
            self._batch.set_models(list(self.models))
        self.qpos = self._batch.bind("qpos")
        self.qvel = self._batch.bind("qvel")
        self.ctrl = self._batch.bind("ctrl")
        self.time = self._batch.bind("time")
        self._warning_numbers = self._batch.warning[:, :, 1]  # a view: (N, mjNWARNING) counts

    def array(self, name: str) -> np.ndarray:
        return self._batch.bind(name)

    def _call(self, fn: Callable[[], None]) -> np.ndarray:
        try:
            fn()
        except mujoco.batch.SimulationError as error:  # the other simulations ran to completion
            return np.asarray(error.ids, np.intp)
        return _NO_IDS

    def reset(self, ids):
        self._call(lambda: self._batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE))

    def forward(self, ids):
        return self._call(lambda: self._batch.forward(ids))

    def step(self, ids, nstep):
        return self._call(lambda: self._batch.step(ids, nstep=nstep))

    def warning_snapshot(self):
        # their bytes: a copy and a memcmp tell "no change" (every step but a diverging one) at a
        # fraction of an elementwise comparison's cost
        return self._warning_numbers.tobytes()

    def warnings_rose(self, snapshot):
        now = self._warning_numbers
        if snapshot is None or now.tobytes() == snapshot:
            return None
        before = np.frombuffer(snapshot, now.dtype).reshape(now.shape)
        return now.sum(axis=1) > before.sum(axis=1)


class _SharedCall:
    """One call's simulations in chunks, which the calling thread and idle threads take in turn."""

    def __init__(self, chunks: list[np.ndarray], run_chunk: Callable[[np.ndarray], None]):
        self.chunks = chunks
        self.run_chunk = run_chunk
        self.unfinished = len(chunks)
        self.error: BaseException | None = None


class IdleThreads:
    """Threads that have finished their own part of a joint piece of work (an evaluation's lanes)
    and step chunks of the others' one-MjData simulations until every part has ended.

    Without it a lane whose episodes ended early leaves its core idle while the others still step
    theirs. The owner calls `start(parts)` before the parts run and each part's thread
    `finish_and_help()` when its part returns (also when it raised); a `DataSimulations` sharing
    this object (`share_idle_threads`) splits a call into chunks for whoever waits there, and runs
    it alone, as before, while nobody does. Which thread steps a simulation changes none of its
    numbers (each MjData is stepped alone).
    """

    #: Chunks per taking thread: a call ends with the last chunk, so finer chunks end it more
    #: evenly, at one lock round per chunk (~10 us against ~0.3 ms of an Ant's step).
    CHUNKS_PER_THREAD = 8

    def __init__(self):
        self._cond = threading.Condition(threading.Lock())
        self._calls: list[_SharedCall] = []
        self._running = 0
        #: threads waiting for chunks; read without the lock by callers (a stale read only means
        #: one call runs alone or waits for no one)
        self.waiting = 0

    def start(self, parts: int) -> None:
        with self._cond:
            self._running = parts

    def finish_and_help(self) -> None:
        """Mark this thread's part finished, then step others' chunks until every part has."""
        cond = self._cond
        with cond:
            self._running -= 1
            if self._running <= 0:
                cond.notify_all()
                return
            self.waiting += 1
            try:
                while self._running > 0:
                    call = next((c for c in self._calls if c.chunks), None)
                    if call is None:
                        cond.wait()
                    else:
                        self._take(call)
            finally:
                self.waiting -= 1

    def run(self, chunks: list[np.ndarray], run_chunk: Callable[[np.ndarray], None]) -> None:
        """run_chunk(c) for every chunk, here and in the waiting threads; returns when all ran."""
        call = _SharedCall(chunks, run_chunk)
        cond = self._cond
        with cond:
            self._calls.append(call)
            cond.notify(self.waiting)
            try:
                while call.chunks:
                    self._take(call)
                while call.unfinished:
                    cond.wait()
            finally:
                self._calls.remove(call)
        if call.error is not None:
            raise call.error

    def _take(self, call: _SharedCall) -> None:
        """Run one chunk of `call` outside the lock (held on entry and on return)."""
        chunk = call.chunks.pop()
        self._cond.release()
        try:
            call.run_chunk(chunk)
        except BaseException as error:  # the caller raises it once every chunk has ended
            call.error = error
        finally:
            self._cond.acquire()
            call.unfinished -= 1
            if call.unfinished == 0:
                self._cond.notify_all()


class DataSimulations(Simulations):
    """One MjData per simulation, stepped by a few Python threads, one chunk of sims each.

    Used when the task needs mj_rnePostConstraint after the step, which Batch cannot run. The
    (N, ...) arrays mirror the MjData fields: state rows are pushed into each MjData before a call
    and everything bound is pulled back after it, inside the worker threads.
    """

    _STATE = ("qpos", "qvel", "ctrl")

    def __init__(
        self,
        models: Sequence[mujoco.MjModel],
        num_envs: int,
        threads: int,
        rne_post_constraint: bool,
    ):
        self.num_envs = num_envs
        self.models = tuple(models)
        self._sim_models = [self.models[i % len(self.models)] for i in range(num_envs)]
        self._datas = [mujoco.MjData(m) for m in self._sim_models]
        self._rne_post = rne_post_constraint
        self._threads = threads
        self._executor = ThreadPoolExecutor(threads - 1) if threads > 1 else None
        self._idle: IdleThreads | None = None
        self._arrays: dict[str, np.ndarray] = {}
        # cached per-simulation views of MjData memory, so a copy costs no attribute lookup
        self._views: dict[str, list[np.ndarray]] = {}
        self._failed = np.zeros(num_envs, bool)
        for name in self._STATE:
            self._bind(name)
        self.qpos, self.qvel, self.ctrl = (self._arrays[n] for n in self._STATE)
        self.time = np.zeros(num_envs)

    def _bind(self, name: str) -> np.ndarray:
        if name not in self._arrays:
            views = [np.asarray(getattr(d, name)) for d in self._datas]
            self._views[name] = views
            self._arrays[name] = np.stack(views)  # current values
        return self._arrays[name]

    def array(self, name: str) -> np.ndarray:
        if name in ("qpos", "qvel", "ctrl"):
            return self._arrays[name]
        if name == "time":
            return self.time
        out = self._bind(name)
        view = out.view()
        view.flags.writeable = False  # an output: a write would be lost at the next call
        return view

    def share_idle_threads(self, idle):
        self._idle = idle
        return True

    def _run(self, ids: np.ndarray | None, work: Callable[[int], None]) -> np.ndarray:
        sims = np.arange(self.num_envs) if ids is None else ids
        self._failed[sims] = False

        def run_chunk(chunk: np.ndarray) -> None:
            for i in chunk.tolist():
                try:
                    work(i)
                except mujoco.FatalError:
                    self._failed[i] = True

        idle = self._idle
        helpers = idle.waiting if idle is not None else 0
        if helpers:
            parts = min(len(sims), IdleThreads.CHUNKS_PER_THREAD * (helpers + self._threads))
            idle.run([c for c in np.array_split(sims, parts) if len(c)], run_chunk)
            return sims[self._failed[sims]]
        chunks = [c for c in np.array_split(sims, self._threads) if len(c)]
        futures = [self._executor.submit(run_chunk, c) for c in chunks[1:]] if self._executor else []
        if not self._executor:
            for c in chunks[1:]:
                run_chunk(c)
        if chunks:
            run_chunk(chunks[0])  # the caller's thread takes a chunk too: one wake-up fewer
        for f in futures:
            f.result()
        return sims[self._failed[sims]]

    def _push(self, i: int, names: Sequence[str]) -> None:
        for name in names:
            self._views[name][i][...] = self._arrays[name][i]
        self._datas[i].time = self.time[i]

    def _pull(self, i: int) -> None:
        for name, views in self._views.items():
            self._arrays[name][i] = views[i]
        self.time[i] = self._datas[i].time

    def reset(self, ids):
        def work(i):
            mujoco.mj_resetData(self._sim_models[i], self._datas[i])
            self._pull(i)

        self._run(ids, work)

    def forward(self, ids):
        def work(i):
            self._push(i, self._STATE)
            mujoco.mj_forward(self._sim_models[i], self._datas[i])
            self._pull(i)

        return self._run(ids, work)

    def step(self, ids, nstep):
        def work(i):
            model, data = self._sim_models[i], self._datas[i]
            self._push(i, self._STATE)
            mujoco.mj_step(model, data, nstep)
            if self._rne_post:
                # as Gymnasium's MujocoEnv: cfrc_ext & co. of the state before the last substep
                mujoco.mj_rnePostConstraint(model, data)
            self._pull(i)

        return self._run(ids, work)

    def close(self):
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
