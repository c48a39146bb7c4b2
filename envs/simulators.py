"""Simulator backends: what runs N MuJoCo simulations of one task, and MuJoCo's process settings.

Backends: `mujoco.batch.Batch` (native threads; bit-identical to one MjData per simulation) unless a
task needs `mj_rnePostConstraint` after the step (Ant's contact forces), which the batch cannot run;
then `DataSimulations`: state rows as the batch keeps them, each stepped in an MjData of the
stepping thread by MuJoCo's Python functions, one contiguous chunk of simulations per thread
(mj_step releases the GIL). Tasks see either through the `Simulations` interface. Several
`DataSimulations` (an evaluator's lanes) can share an `IdleThreads`: a thread whose own work has
ended then steps chunks of the others' simulations instead of waiting.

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
    and step chunks of the others' `DataSimulations` until every part has ended.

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
    """Simulations stepped by MuJoCo's C functions from Python threads, one state row each.

    Used when the task needs mj_rnePostConstraint after the step, which Batch cannot run. Each
    simulation is a row of MuJoCo's integration state (`mj_getState`, mjSTATE_INTEGRATION: time,
    qpos, qvel, act, warm start, ctrl, applied forces, ...), which is all a step reads; qpos, qvel,
    ctrl and time are views of the rows. A call loads a row into an MjData of the calling
    thread's (one per thread and model), steps it, stores the row and copies the bound outputs
    (`array`) out: bit for bit what one MjData per simulation gives, and a working set of a few
    MjData instead of one per simulation (in a lane of 128 Ants, 0.93 of the physics' CPU of one
    MjData each, whose copies left the caches between two steps). Outputs a call does not
    compute (mj_forward does not run mj_rnePostConstraint) keep the simulation's own values, as
    its own MjData would; after a reset, outputs are those of a reset MjData.

    MuJoCo prints a warning the first time an MjData raises it: here once per thread's MjData (a
    reset copies a row and leaves that MjData as it is), where one MjData per simulation printed
    it once per simulation and episode.
    """

    #: outputs only mj_rnePostConstraint computes (mj_forward leaves them as they were)
    _RNE_OUTPUTS = frozenset({"cacc", "cfrc_int", "cfrc_ext"})

    def __init__(
        self,
        models: Sequence[mujoco.MjModel],
        num_envs: int,
        threads: int,
        rne_post_constraint: bool,
    ):
        self.num_envs = num_envs
        self.models = tuple(models)
        distinct = list({id(m): m for m in self.models}.values())
        self._model_of_sim = [self.models[i % len(self.models)] for i in range(num_envs)]
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        sizes = {mujoco.mj_stateSize(m, self._spec) for m in distinct}
        if len(sizes) != 1:
            raise ValueError(f"the models must share one state layout; their state sizes: {sorted(sizes)}")
        model = distinct[0]
        self._state = np.zeros((num_envs, sizes.pop()))
        self.time = self._component(model, mujoco.mjtState.mjSTATE_TIME)[:, 0]
        self.qpos = self._component(model, mujoco.mjtState.mjSTATE_QPOS)
        self.qvel = self._component(model, mujoco.mjtState.mjSTATE_QVEL)
        self.ctrl = self._component(model, mujoco.mjtState.mjSTATE_CTRL)
        # per model: the state row and the data of a freshly reset MjData (what mj_resetData gives)
        self._reset_datas = {id(m): mujoco.MjData(m) for m in distinct}
        self._reset_rows = {}
        for m in distinct:
            row = np.empty(self._state.shape[1])
            mujoco.mj_getState(m, self._reset_datas[id(m)], row, self._spec)
            self._reset_rows[id(m)] = row
        self._sims_of_model = {
            id(m): np.array([i for i, sm in enumerate(self._model_of_sim) if sm is m], np.intp) for m in distinct
        }
        self._rne_post = rne_post_constraint
        # the outputs a call leaves as they were: mj_forward runs mj_rnePostConstraint itself only
        # for the sensors that need it
        rne_sensors = {int(t) for m in distinct for t in m.sensor_type} & _RNE_SENSORS
        self._uncomputed = frozenset() if rne_sensors else self._RNE_OUTPUTS
        self._threads = threads
        self._executor = ThreadPoolExecutor(threads - 1) if threads > 1 else None
        self._idle: IdleThreads | None = None
        self._local = threading.local()  # each thread's MjData, per model
        self._outputs: dict[str, np.ndarray] = {}
        self._failed = np.zeros(num_envs, bool)
        self._rows = list(self._state)  # one view per row: no slicing per call

    def _component(self, model: mujoco.MjModel, component) -> np.ndarray:
        """The (N, size) view of one component of the state rows."""
        offset = sum(mujoco.mj_stateSize(model, bit) for bit in _state_bits_below(int(component)))
        size = mujoco.mj_stateSize(model, component)
        return self._state[:, offset : offset + size]

    def array(self, name: str) -> np.ndarray:
        if name in ("qpos", "qvel", "ctrl"):
            return getattr(self, name)
        if name == "time":
            return self.time
        out = self._outputs.get(name)
        if out is None:
            data = self._reset_datas[id(self.models[0])]
            template = np.asarray(getattr(data, name))
            out = np.empty((self.num_envs, *template.shape), template.dtype)
            for model_id, sims in self._sims_of_model.items():  # as a reset MjData holds them
                out[sims] = np.asarray(getattr(self._reset_datas[model_id], name))
            self._outputs[name] = out
        view = out.view()
        view.flags.writeable = False  # an output: a write would be lost at the next call
        return view

    def share_idle_threads(self, idle):
        self._idle = idle
        return True

    def _thread_datas(self) -> dict:
        """The calling thread's MjData per model id, each with its views of the bound outputs."""
        datas = getattr(self._local, "datas", None)
        if datas is None:
            datas = self._local.datas = {}
        return datas

    def _data(self, model: mujoco.MjModel, datas: dict) -> tuple[mujoco.MjData, dict]:
        entry = datas.get(id(model))
        if entry is None or len(entry[1]) != len(self._outputs):  # new, or an output bound since
            data = mujoco.MjData(model) if entry is None else entry[0]
            # array fields as views of the MjData's memory (no attribute lookup per copy);
            # scalars (ncon, ...) are read from the data each time
            views = {name: getattr(data, name) for name in self._outputs}
            views = {name: v if isinstance(v, np.ndarray) else None for name, v in views.items()}
            entry = datas[id(model)] = (data, views)
        return entry

    def _run(self, ids: np.ndarray | None, call: Callable[[mujoco.MjModel, mujoco.MjData], None], keep) -> np.ndarray:
        """call(model, data) for each simulation, its row loaded into `data` and stored after, and
        the outputs copied out but those in `keep`, which are loaded in before the call."""
        sims = np.arange(self.num_envs) if ids is None else ids
        self._failed[sims] = False
        copied = [(out, name) for name, out in self._outputs.items() if name not in keep]
        kept = [(out, name) for name, out in self._outputs.items() if name in keep]
        rows, models, spec, failed = self._rows, self._model_of_sim, self._spec, self._failed
        set_state, get_state = mujoco.mj_setState, mujoco.mj_getState

        def run_chunk(chunk: np.ndarray) -> None:
            datas = self._thread_datas()
            for i in chunk.tolist():
                model = models[i]
                data, views = self._data(model, datas)
                row = rows[i]
                set_state(model, data, row, spec)
                for out, name in kept:
                    view = views[name]
                    if view is None:
                        setattr(data, name, out[i])
                    else:
                        view[...] = out[i]
                try:
                    call(model, data)
                except mujoco.FatalError:
                    failed[i] = True  # its row and outputs keep what they held before the call
                    # MuJoCo left the call midway (its stack unwound by a long jump): the next
                    # simulation gets a fresh MjData, as the one-MjData-each path gave it its own
                    del datas[id(model)]
                    continue
                get_state(model, data, row, spec)
                for out, name in copied:
                    view = views[name]
                    out[i] = getattr(data, name) if view is None else view

        idle = self._idle
        helpers = idle.waiting if idle is not None else 0
        if helpers:
            parts = min(len(sims), IdleThreads.CHUNKS_PER_THREAD * (helpers + self._threads))
            idle.run([c for c in np.array_split(sims, parts) if len(c)], run_chunk)
            return sims[failed[sims]]
        chunks = [c for c in np.array_split(sims, self._threads) if len(c)]
        futures = [self._executor.submit(run_chunk, c) for c in chunks[1:]] if self._executor else []
        if not self._executor:
            for c in chunks[1:]:
                run_chunk(c)
        if chunks:
            run_chunk(chunks[0])  # the caller's thread takes a chunk too: one wake-up fewer
        for f in futures:
            f.result()
        return sims[failed[sims]]

    def reset(self, ids):
        """mj_resetData: each row and output as a reset MjData of its model holds them."""
        for model_id, of_model in self._sims_of_model.items():
            sims = of_model if ids is None else np.intersect1d(of_model, ids, assume_unique=True)
            if len(sims) == 0:
                continue
            self._state[sims] = self._reset_rows[model_id]
            data = self._reset_datas[model_id]
            for name, out in self._outputs.items():
                out[sims] = np.asarray(getattr(data, name))

    def forward(self, ids):
        return self._run(ids, mujoco.mj_forward, self._uncomputed)

    def step(self, ids, nstep):
        rne_post = self._rne_post
        step = mujoco.mj_step

        def call(model, data):
            step(model, data, nstep)
            if rne_post:
                # as Gymnasium's MujocoEnv: cfrc_ext & co. of the state before the last substep
                mujoco.mj_rnePostConstraint(model, data)

        return self._run(ids, call, () if rne_post else self._uncomputed)

    def close(self):
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None


#: sensor types for which mj_forward computes cacc, cfrc_int and cfrc_ext (mj_rnePostConstraint)
_RNE_SENSORS = frozenset(
    int(getattr(mujoco.mjtSensor, name))
    for name in ("mjSENS_ACCELEROMETER", "mjSENS_FORCE", "mjSENS_TORQUE", "mjSENS_FRAMELINACC", "mjSENS_FRAMEANGACC")
)


def _state_bits_below(component: int) -> list[int]:
    """The mjtState bits of mjSTATE_INTEGRATION that come before `component` in a state row
    (rows hold the components in the order of their bits)."""
    integration = int(mujoco.mjtState.mjSTATE_INTEGRATION)
    return [1 << b for b in range(component.bit_length() - 1) if integration & (1 << b)]
