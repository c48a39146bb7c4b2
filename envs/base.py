"""Shared machinery of the batched MuJoCo tasks: the task interface, the pool, the wrappers.

A *task* (one module per task, mujoco_playground style) says how to build the MuJoCo model, how an
episode starts, how actions drive the physics, and how observation, reward and termination follow
from the batch's arrays. A *pool* runs one task over N simulations stepped in native threads; it is
the fast path the evolution engine calls. `VectorEnv` (Gymnasium's vector API, NEXT_STEP autoreset,
TimeLimit truncation) and `SingleEnv` (a `gymnasium.Env`, N = 1) are thin layers over a pool, so all
three give the same numbers.

Pool API (`envs.make_pool(task_id, num_envs, threads=None, **task_kwargs)`)::

    pool.obs_dim, pool.act_dim, pool.num_envs, pool.dt, pool.task_id
    obs = pool.reset(seeds, ids=None)    # (n, obs_dim) float64; seeds (n,) ints, or None entries /
                                         # seeds=None to continue each env's generator (Gymnasium's
                                         # reset() without a seed); noise draws identical to Gymnasium
    obs, reward, terminated = pool.step(actions, ids=None)
                                         # actions (n, act_dim) float32/float64 for the simulations ids
                                         # (sorted unique ints or a boolean mask; None = all); no
                                         # autoreset, no truncation; the arrays are preallocated views
                                         # that the next call overwrites
    pool.info(ids=None)                  # dict of (n,) arrays: the task's extras (x_position,
                                         # x_velocity, reward terms, ...) and the flags below,
                                         # computed on demand only
    pool.close()

Flags in `info`: `nonfinite_action` (the last action had a NaN/inf: that simulation was not stepped,
its episode ended with terminated=True and reward 0), `physics_warning` (MuJoCo reset the simulation
during the last step because it diverged, as Gymnasium's env would too), `physics_error` (MuJoCo
raised an error in that simulation: it kept its state and its episode ended). None of these touch the
other simulations.

Task interface (subclass `Task`, decorate with `register_task`)::

    class MyTask(Task):
        '''Docstring with observation and action tables.'''
        task_id = "han/MyTask-v0"          # registry key (and Gymnasium id, if registered there)
        Config = MyConfig                   # a dataclass of keyword arguments, one doc line per field
        max_episode_steps = 1000            # TimeLimit of the wrappers
        derived_fields = ("xpos",)          # MjData outputs read besides qpos/qvel/ctrl/time
        needs_rne_post_constraint = False   # True: cfrc_ext/cacc/cfrc_int after every step

        def model_xml(self) -> str                        # (a) XML text, edited at will
        def build_models(self, num_envs) -> list[MjModel] # (a) one model, or one per simulation
                                                          #     (variants with MjData's layout)
        def observation_size(self, model) -> int
        def reset_state(self, rng, model, init_qpos, init_qvel) -> (qpos, qvel)
                                                          # Gymnasium's reset_model draws, in order
        def before_step(self, frame) -> object            # copies the reward needs from before
        def apply_actions(self, sims, actions, ids)       # (b) default: ctrl = action, frame_skip
                                                          #     mj_steps; override for PD control
        def _get_obs(self, frame, out) -> out             # batched numpy, no per-sim Python
        def _get_reward(self, frame, before, actions) -> (reward, terminated, extras)
                                                          # (c) extras: dict of (n,) arrays kept
                                                          #     for info()
        def info(self, frame) -> dict                     # (c) state extras computed on demand
        def setup(self, sims) / on_reset(self, ids)       # per-env buffers of the task itself

`frame` is a `Frame`: `frame.qpos`, `frame.qvel`, `frame.ctrl`, `frame.time` and each of
`derived_fields` as (n, ...) arrays of the simulations of the call (views of the live arrays when
all simulations take part, so copy what must outlive the call). `sims` is the simulator backend:
`sims.qpos`/`qvel`/`ctrl`/`time` writable (N, ...) state arrays, `sims.array(name)` for the derived
fields, `sims.step(ids, nstep)`, `sims.forward(ids)`, `sims.models`, `sims.timestep`.

Gymnasium's locomotion pieces, for task modules: `reset_noise` (reset_model's draws),
`state_observation` (qpos less the root position, then qvel), `self._velocity(frame, position,
before)` (finite difference over the control step), `in_open_range`, `locomotion_reward` (forward
reward, healthy reward and termination, control and contact costs, with their info terms) and
`xy_position_info`.

Backends: `mujoco.batch.Batch` (native threads; bit-identical to one MjData per simulation) unless a
task needs `mj_rnePostConstraint` after the step (Ant's contact forces), which the batch cannot run;
then one MjData per simulation, stepped by `threads` Python threads, one contiguous chunk of
simulations per thread (mj_step releases the GIL).

Hygiene: importing this module turns off MuJoCo's MUJOCO_LOG.TXT (MjLogConfig.logto_file, a
process-wide setting); warnings still reach the console once per simulation, as MuJoCo prints them.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import mujoco
import mujoco.batch  # a submodule: not imported by `import mujoco`
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

__all__ = [
    "Frame",
    "Pool",
    "SingleEnv",
    "Task",
    "TASKS",
    "VectorEnv",
    "control_cost",
    "gymnasium_asset",
    "in_open_range",
    "locomotion_reward",
    "make_pool",
    "make_vec",
    "register_task",
    "reset_noise",
    "silence_mujoco_log_file",
    "state_observation",
    "xy_position_info",
]


# --------------------------------------------------------------------------------------------------
# Hygiene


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


# --------------------------------------------------------------------------------------------------
# Registry

#: task_id -> Task subclass; filled by `register_task` as the task modules are imported.
TASKS: dict[str, type[Task]] = {}


def register_task(cls: type[Task]) -> type[Task]:
    """Class decorator: add a task to `TASKS` under its `task_id`."""
    if not cls.task_id:
        raise ValueError(f"{cls.__name__}.task_id must be a non-empty string")
    if cls.task_id in TASKS and TASKS[cls.task_id] is not cls:
        raise ValueError(f"task_id {cls.task_id!r} is already registered by {TASKS[cls.task_id]}")
    TASKS[cls.task_id] = cls
    return cls


def task_class(task_id: str) -> type[Task]:
    """The registered task class of task_id; ValueError listing the valid ids otherwise."""
    try:
        return TASKS[task_id]
    except (KeyError, TypeError):
        valid = ", ".join(sorted(TASKS))
        raise ValueError(f"unknown task_id {task_id!r}; valid task ids: {valid}") from None


# --------------------------------------------------------------------------------------------------
# Helpers for task modules


def gymnasium_asset(xml_file: str) -> Path:
    """Resolve an `xml_file` argument as Gymnasium's MujocoEnv does.

    Names starting with '.' or '/' are paths, '~' is expanded, anything else is a file of
    Gymnasium's bundled MuJoCo assets.
    """
    if xml_file.startswith((".", "/")):
        path = Path(xml_file)
    elif xml_file.startswith("~"):
        path = Path(xml_file).expanduser()
    else:
        import gymnasium.envs.mujoco as gym_mujoco

        path = Path(gym_mujoco.__file__).parent / "assets" / xml_file
    if not path.exists():
        raise ValueError(f"xml_file {xml_file!r} does not exist (resolved to {path})")
    return path


def control_cost(actions: np.ndarray, weight: float) -> np.ndarray:
    """Gymnasium's `weight * sum(action**2)` per row, in the actions' dtype.

    Gymnasium computes it on the float32 action, so the sum and the product are float32 there;
    numpy's row reduction here rounds exactly as its reduction of each row alone does.
    """
    return weight * np.sum(np.square(actions), axis=1)


def reset_noise(
    rng: np.random.Generator,
    init_qpos: np.ndarray,
    init_qvel: np.ndarray,
    scale: float,
    normal_qvel: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Gymnasium's reset_model draws, in its order: qpos + U(-scale, scale), then qvel + U(-scale,
    scale), or qvel + scale * N(0, 1) with normal_qvel (HalfCheetah, Ant)."""
    qpos = init_qpos + rng.uniform(low=-scale, high=scale, size=len(init_qpos))
    if normal_qvel:
        qvel = init_qvel + scale * rng.standard_normal(len(init_qvel))
    else:
        qvel = init_qvel + rng.uniform(low=-scale, high=scale, size=len(init_qvel))
    return qpos, qvel


def state_observation(
    qpos: np.ndarray, qvel: np.ndarray, skip: int, out: np.ndarray, qvel_clip: float | None = None
) -> np.ndarray:
    """Gymnasium's locomotion observation: qpos[:, skip:] then qvel (clipped to ±qvel_clip), written
    to the first columns of out; returns out."""
    nq = qpos.shape[1] - skip
    state = out[:, : nq + qvel.shape[1]]
    state[:, :nq] = qpos[:, skip:]
    if qvel_clip is None:
        state[:, nq:] = qvel
    else:
        np.clip(qvel, -qvel_clip, qvel_clip, out=state[:, nq:])
    return out


def in_open_range(values: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """lo < values < hi, elementwise (False for NaN)."""
    lo, hi = bounds
    return (lo < values) & (values < hi)


def locomotion_reward(
    config: Any,
    x_velocity: np.ndarray,
    actions: np.ndarray,
    healthy: np.ndarray | None = None,
    contact_cost: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Gymnasium's locomotion reward: (reward, terminated, reward terms).

    reward = (forward_reward_weight * x_velocity [+ healthy_reward * healthy])
    - (ctrl_cost_weight * sum(action**2) [+ contact_cost]), grouped as Gymnasium adds. With healthy,
    terminated = ~healthy if config.terminate_when_unhealthy; never otherwise. The terms, in order:
    reward_forward, reward_ctrl, [reward_contact,] [reward_survive].
    """
    forward = config.forward_reward_weight * x_velocity
    ctrl_cost = control_cost(actions, config.ctrl_cost_weight)
    terms = {"reward_forward": forward, "reward_ctrl": -ctrl_cost}
    costs = ctrl_cost
    if contact_cost is not None:
        costs = ctrl_cost + contact_cost
        terms["reward_contact"] = -contact_cost
    if healthy is None:
        return forward - costs, np.zeros(len(x_velocity), bool), terms
    survive = healthy * config.healthy_reward
    terms["reward_survive"] = survive
    terminated = ~healthy if config.terminate_when_unhealthy else np.zeros(len(healthy), bool)
    return (forward + survive) - costs, terminated, terms


def xy_position_info(xy: np.ndarray) -> dict[str, np.ndarray]:
    """x_position, y_position and distance_from_origin of (n, 2) positions, as Gymnasium's info."""
    return {
        "x_position": xy[:, 0].copy(),
        "y_position": xy[:, 1].copy(),
        # row by row, as Gymnasium: its 1-D norm is sqrt(dot), which rounds apart from a
        # vectorized sum of squares (computed on demand only, so the loop costs little)
        "distance_from_origin": np.array([np.linalg.norm(row, ord=2) for row in xy]),
    }


# --------------------------------------------------------------------------------------------------
# Simulator backends


def _threads(threads: int | None, num_envs: int) -> int:
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be a positive int or None (all CPUs), got {threads!r}")
    return int(max(1, min(threads, num_envs)))


class _Simulations:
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

    @property
    def timestep(self) -> float:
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

    def warning_counts(self) -> np.ndarray | None:
        """(N,) total of MuJoCo's warning counters per simulation, or None if not tracked."""
        return None

    def close(self) -> None:
        pass


_NO_IDS = np.zeros(0, np.intp)


class _BatchSimulations(_Simulations):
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

    def warning_counts(self):
        return self._batch.warning[:, :, 1].sum(axis=1)


class _DataSimulations(_Simulations):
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

    def _run(self, ids: np.ndarray | None, work: Callable[[int], None]) -> np.ndarray:
        sims = np.arange(self.num_envs) if ids is None else ids
        self._failed[sims] = False
        chunks = [c for c in np.array_split(sims, self._threads) if len(c)]

        def run_chunk(chunk: np.ndarray) -> None:
            for i in chunk.tolist():
                try:
                    work(i)
                except mujoco.FatalError:
                    self._failed[i] = True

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


# --------------------------------------------------------------------------------------------------
# Task interface


class Frame:
    """The batch's arrays for the simulations of one call, gathered on first access.

    Attributes are MjData fields: qpos, qvel, ctrl, time and the task's derived_fields, each
    (n, ...). With ids=None they are views of the live arrays (no copy); with ids they are copies.
    """

    __slots__ = ("sims", "ids", "n", "_cache")

    def __init__(self, sims: _Simulations, ids: np.ndarray | None):
        self.sims = sims
        self.ids = ids
        self.n = sims.num_envs if ids is None else len(ids)
        self._cache: dict[str, np.ndarray] = {}

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_"):
            raise AttributeError(name)
        cache = self._cache
        if name not in cache:
            full = getattr(self.sims, name) if name in ("qpos", "qvel", "ctrl", "time") else self.sims.array(name)
            cache[name] = full if self.ids is None else full[self.ids]
        return cache[name]


@dataclasses.dataclass
class TaskConfig:
    """Base of the task configs: the keyword arguments of the task (see each task's Config)."""


class Task:
    """Base of the batched tasks; see the module docstring for the interface.

    The defaults implement Gymnasium's MujocoEnv: the model from `config.xml_file`, initial state
    qpos0 / zero velocity, actions written to ctrl and `config.frame_skip` mj_steps per action.
    """

    task_id: ClassVar[str] = ""
    Config: ClassVar[type] = TaskConfig
    max_episode_steps: ClassVar[int] = 1000
    #: MjData outputs (besides qpos, qvel, ctrl, time) that the task reads; bound once by the pool.
    derived_fields: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: Any = None, **kwargs: Any):
        if config is None:
            config = self.default_config()
        if kwargs:
            allowed = [f.name for f in dataclasses.fields(config)]
            unknown = sorted(set(kwargs) - set(allowed))
            if unknown:
                raise ValueError(
                    f"unknown keyword argument(s) {', '.join(unknown)} for {self.task_id}; "
                    f"allowed: {', '.join(allowed)}"
                )
            config = dataclasses.replace(config, **kwargs)
        self.config = config

    @classmethod
    def default_config(cls) -> Any:
        """The task's keyword arguments with Gymnasium's defaults."""
        return cls.Config()

    @property
    def needs_rne_post_constraint(self) -> bool:
        """Whether cfrc_ext (mj_rnePostConstraint) must be computed after every step."""
        return False

    @property
    def frame_skip(self) -> int:
        return int(self.config.frame_skip)

    # ---- model ----------------------------------------------------------------------------------

    def model_xml(self) -> str:
        """The model's MJCF text; override to edit it (an edited copy of the stock file, say)."""
        return gymnasium_asset(self.config.xml_file).read_text()

    def compile(self, xml: str) -> mujoco.MjModel:
        """Compile MJCF text; relative file references resolve against the stock XML's folder."""
        return mujoco.MjModel.from_xml_string(xml)

    def build_models(self, num_envs: int) -> list[mujoco.MjModel]:
        """One model for all simulations, or num_envs models with the same MjData layout."""
        return [self.compile(self.model_xml())]

    def observation_size(self, model: mujoco.MjModel) -> int:
        raise NotImplementedError

    # ---- episode start --------------------------------------------------------------------------

    def initial_state(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """Gymnasium's init_qpos / init_qvel: the state of a fresh MjData."""
        return model.qpos0.copy(), np.zeros(model.nv)

    def reset_state(
        self,
        rng: np.random.Generator,
        model: mujoco.MjModel,
        init_qpos: np.ndarray,
        init_qvel: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The state an episode starts from, drawn from the env's generator as Gymnasium does."""
        return reset_noise(rng, init_qpos, init_qvel, self.config.reset_noise_scale)

    def setup(self, sims: _Simulations) -> None:
        """Called once by the pool, after the simulations exist: allocate per-env buffers here."""

    def on_reset(self, ids: np.ndarray) -> None:
        """Called after the simulations ids were reset (ids: int array)."""

    # ---- step -----------------------------------------------------------------------------------

    def before_step(self, frame: Frame) -> Any:
        """What _get_reward needs from before the physics step (copies, not views)."""
        return None

    def _velocity(self, frame: Frame, position: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Gymnasium's velocity: (position - before) / dt, dt = timestep * frame_skip."""
        return (position - before) / (frame.sims.timestep * self.frame_skip)

    def apply_actions(self, sims: _Simulations, actions: np.ndarray, ids: np.ndarray | None) -> np.ndarray:
        """Drive the physics by one control step; returns the ids in which MuJoCo raised.

        Override for other control schemes: PD control at the physics rate, say, as a loop of
        `ctrl[ids] = kp * (target - q) - kd * qd; sims.step(ids, 1)` (each step call is one
        dispatch to the threads), or with MuJoCo position actuators (kp, kv), whose PD law runs
        inside mj_step at no dispatch cost.
        """
        if ids is None:
            sims.ctrl[...] = actions
        else:
            sims.ctrl[ids] = actions
        return sims.step(ids, self.frame_skip)

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _get_reward(
        self, frame: Frame, before: Any, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(reward (n,) float64, terminated (n,) bool, extras: dict of (n,) arrays for info)."""
        raise NotImplementedError

    def info(self, frame: Frame) -> dict[str, np.ndarray]:
        """Per-env extras of the current state (x_position, ...), computed on demand."""
        return {}


# --------------------------------------------------------------------------------------------------
# Pool


def _as_ids(ids: Any, num_envs: int) -> np.ndarray | None:
    """None, or sorted unique int ids; accepts int sequences and boolean masks of shape (N,)."""
    if ids is None:
        return None
    ids = np.asarray(ids)
    if ids.dtype == bool:
        if ids.shape != (num_envs,):
            raise ValueError(f"ids as a boolean mask must have shape ({num_envs},), got {ids.shape}")
        return None if ids.all() else np.flatnonzero(ids)
    if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"ids must be a 1-D array of ints or a boolean mask, got {ids.dtype} {ids.shape}")
    ids = ids.astype(np.intp, copy=False)
    if ids.size:
        if ids[0] < 0 or ids[-1] >= num_envs or (ids.size > 1 and not (ids[1:] > ids[:-1]).all()):
            raise ValueError(f"ids must be sorted, unique and in [0, {num_envs}), got {ids}")
    return ids


class Pool:
    """N simulations of one task, stepped in native threads: the engine's fast path.

    See the module docstring for the API. Results are those of Gymnasium's env with the same seeds
    and actions, bit for bit.
    """

    def __init__(self, task: Task, num_envs: int, threads: int | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.task = task
        self.task_id = task.task_id
        self.num_envs = n = int(num_envs)
        self.threads = _threads(threads, n)
        models = task.build_models(n)
        if len(models) not in (1, n):
            raise ValueError(f"{type(task).__name__}.build_models returned {len(models)} models, need 1 or {n}")
        self.models = tuple(models)
        model = models[0]
        if task.needs_rne_post_constraint:
            self.sims: _Simulations = _DataSimulations(models, n, self.threads, rne_post_constraint=True)
        else:
            self.sims = _BatchSimulations(models, n, self.threads)
        for name in task.derived_fields:
            self.sims.array(name)  # bind once, so that every call refreshes it
        self._init_state = [task.initial_state(m) for m in models]
        self.obs_dim = int(task.observation_size(model))
        self.act_dim = int(model.nu)
        self.dt = float(model.opt.timestep) * task.frame_skip
        low, high = model.actuator_ctrlrange.T.astype(np.float32)
        self.action_low, self.action_high = low, high
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._obs = np.zeros((n, self.obs_dim))
        self._reward = np.zeros(n)
        self._terminated = np.zeros(n, bool)
        self._flags = {
            "nonfinite_action": np.zeros(n, bool),
            "physics_warning": np.zeros(n, bool),
            "physics_error": np.zeros(n, bool),
        }
        self._extras: dict[str, np.ndarray] = {}
        self._all = np.arange(n)
        task.setup(self.sims)
        self._closed = False

    # ---- reset ----------------------------------------------------------------------------------

    def reset(self, seeds: Any = None, ids: Any = None) -> np.ndarray:
        """Start new episodes in the simulations ids; returns their (n, obs_dim) observations.

        seeds: (n,) ints, one per simulation of the call, as Gymnasium's `env.reset(seed=s)`; a None
        entry (or seeds=None) continues that env's generator, as `env.reset()` does.
        """
        ids = _as_ids(ids, self.num_envs)
        sel = self._all if ids is None else ids
        n = len(sel)
        if seeds is None:
            seeds = [None] * n
        elif np.isscalar(seeds) or np.ndim(seeds) != 1 or len(seeds) != n:
            raise ValueError(f"seeds must be a sequence of {n} ints (one per simulation reset), got {seeds!r}")
        if n == 0:
            return self._obs[:0]
        self.sims.reset(ids)
        qpos, qvel = self.sims.qpos, self.sims.qvel
        nmodels = len(self.models)
        for i, seed in zip(sel.tolist(), seeds):
            if seed is not None:
                if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
                    raise ValueError(f"seeds must be non-negative ints or None, got {seed!r}")
                self._rngs[i] = seeding.np_random(int(seed))[0]
            elif self._rngs[i] is None:
                self._rngs[i] = seeding.np_random()[0]  # fresh entropy, as Gymnasium's lazy np_random
            k = i % nmodels
            q, v = self.task.reset_state(self._rngs[i], self.models[k], *self._init_state[k])
            qpos[i] = q
            qvel[i] = v
        failed = self.sims.forward(ids)
        for flag in self._flags.values():
            flag[sel] = False
        if len(failed):
            self._flags["physics_error"][failed] = True
        for extra in self._extras.values():
            extra[sel] = 0
        self.task.on_reset(sel)
        out = self._obs[:n]
        self.task._get_obs(Frame(self.sims, ids), out)
        return out

    # ---- step -----------------------------------------------------------------------------------

    def _check_actions(self, actions: Any, n: int) -> np.ndarray:
        actions = np.asarray(actions)
        if actions.shape != (n, self.act_dim):
            raise ValueError(f"actions must have shape ({n}, {self.act_dim}) for {n} simulations, got {actions.shape}")
        if actions.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float32 or float64), got dtype {actions.dtype}")
        if actions.dtype.kind != "f":
            actions = actions.astype(np.float64)
        return actions

    def step(self, actions: Any, ids: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the simulations ids by one control step; (obs, reward, terminated), (n, ...)."""
        ids = _as_ids(ids, self.num_envs)
        n = self.num_envs if ids is None else len(ids)
        actions = self._check_actions(actions, n)
        obs, reward, terminated = self._obs[:n], self._reward[:n], self._terminated[:n]
        if n == 0:
            return obs, reward, terminated
        finite = np.isfinite(actions).all(axis=1)
        if finite.all():
            self._step(actions, ids, obs, reward, terminated)
            return obs, reward, terminated
        # a non-finite action ends that episode without touching its simulation or the others
        sel = self._all if ids is None else ids
        good = np.flatnonzero(finite)
        if len(good):
            self._step(actions[good], sel[good], obs[: len(good)], reward[: len(good)], terminated[: len(good)])
            good_obs, good_reward, good_term = (
                obs[: len(good)].copy(),
                reward[: len(good)].copy(),
                terminated[: len(good)].copy(),
            )
        bad = np.flatnonzero(~finite)
        self._flags["nonfinite_action"][sel[bad]] = True
        self.task._get_obs(Frame(self.sims, sel[bad]), obs[bad])
        reward[bad] = 0.0
        terminated[bad] = True
        if len(good):
            obs[good], reward[good], terminated[good] = good_obs, good_reward, good_term
        return obs, reward, terminated

    def _step(self, actions, ids, obs, reward, terminated) -> None:
        task, sims = self.task, self.sims
        before = task.before_step(Frame(sims, ids))
        time_before = sims.time.copy() if ids is None else sims.time[ids]
        warnings_before = sims.warning_counts()
        failed = task.apply_actions(sims, actions, ids)
        frame = Frame(sims, ids)
        task._get_obs(frame, obs)
        step_reward, step_terminated, extras = task._get_reward(frame, before, actions)
        reward[...] = step_reward
        terminated[...] = step_terminated
        # MuJoCo resets a diverging simulation's data (mj_checkPos/Vel/Acc), so its clock restarts;
        # its warning counters rise too, but only the first time (they stay at 1 until a reset)
        sel = self._all if ids is None else ids
        unstable = frame.time - time_before < self.dt - 0.5 * sims.timestep
        if warnings_before is not None:
            unstable |= (sims.warning_counts() > warnings_before)[sel]
        self._flags["physics_warning"][sel] = unstable
        if len(failed):
            self._flags["physics_error"][failed] = True
            terminated[np.searchsorted(sel, failed)] = True
        for key, value in extras.items():
            buf = self._extras.get(key)
            if buf is None:
                buf = self._extras[key] = np.zeros(self.num_envs, np.asarray(value).dtype)
            if ids is None:
                buf[...] = value
            else:
                buf[ids] = value

    # ---- info -----------------------------------------------------------------------------------

    def info(self, ids: Any = None) -> dict[str, np.ndarray]:
        """Per-env extras: the task's (x_position, x_velocity, reward terms, ...) and the flags."""
        ids = _as_ids(ids, self.num_envs)
        out = dict(self.task.info(Frame(self.sims, ids)))
        for key, buf in self._extras.items():
            out[key] = buf.copy() if ids is None else buf[ids]
        for key, flag in self._flags.items():
            out[key] = flag.copy() if ids is None else flag[ids]
        return out

    def close(self) -> None:
        if not self._closed:
            self.sims.close()
            self._closed = True

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Pool({self.task_id!r}, num_envs={self.num_envs}, threads={self.threads})"


def make_pool(task_id: str, num_envs: int, threads: int | None = None, **task_kwargs: Any) -> Pool:
    """A `Pool` of num_envs simulations of the registered task task_id (see the module docstring)."""
    return Pool(task_class(task_id)(**task_kwargs), num_envs, threads)


# --------------------------------------------------------------------------------------------------
# Gymnasium wrappers


class VectorEnv(gymnasium.vector.VectorEnv):
    """Gymnasium's vector API over a pool: NEXT_STEP autoreset and TimeLimit truncation.

    Equal, bit for bit, to `gymnasium.make_vec(id, num_envs, vectorization_mode="sync")`: with
    `reset(seed=s)` env i is seeded s + i; an env whose episode ended is reset (continuing its
    generator) at the next step(), which returns its first observation with reward 0.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, pool: Pool, max_episode_steps: int | None = None):
        self.pool = pool
        self.num_envs = pool.num_envs
        self.max_episode_steps = int(max_episode_steps or pool.task.max_episode_steps)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (pool.obs_dim,), np.float64)
        self.single_action_space = spaces.Box(pool.action_low, pool.action_high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = dict(self.metadata)
        self._observations = np.zeros((self.num_envs, pool.obs_dim))  # each env's latest
        self._elapsed = np.zeros(self.num_envs, np.int64)
        self._autoreset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed as a list must have num_envs={n} entries, got {len(seeds)}")
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != bool or mask.shape != (n,) or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a boolean array of shape ({n},) with a True entry")
            ids = np.flatnonzero(mask)
            self._observations[ids] = self.pool.reset([seeds[i] for i in ids], ids)
        else:
            ids = np.arange(n)
            self._observations[...] = self.pool.reset(seeds)
        self._elapsed[ids] = 0
        self._autoreset[ids] = False
        infos = self._infos(ids, stepped=False)
        return self._observations.copy(), infos

    def step(self, actions):
        pool = self.pool
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, pool.act_dim):
            raise ValueError(f"actions must have shape ({self.num_envs}, {pool.act_dim}), got {actions.shape}")
        rewards = np.zeros(self.num_envs)
        terminations = np.zeros(self.num_envs, bool)
        truncations = np.zeros(self.num_envs, bool)
        observations = self._observations
        resets = np.flatnonzero(self._autoreset)
        if len(resets) == 0:
            obs, reward, terminated = pool.step(actions)
            observations[...] = obs
            rewards[...] = reward
            terminations[...] = terminated
            stepped = np.arange(self.num_envs)
        else:
            stepped = np.flatnonzero(~self._autoreset)
            if len(stepped):
                obs, reward, terminated = pool.step(actions[stepped], stepped)
                observations[stepped] = obs
                rewards[stepped] = reward
                terminations[stepped] = terminated
            observations[resets] = pool.reset(None, resets)
            self._elapsed[resets] = 0
        self._elapsed[stepped] += 1
        truncations[stepped] = self._elapsed[stepped] >= self.max_episode_steps
        self._autoreset = terminations | truncations
        infos = self._infos(stepped, stepped=True)
        if len(resets):
            infos = self._merge(infos, self._infos(resets, stepped=False))
        return observations.copy(), rewards, terminations, truncations, infos

    def _infos(self, ids: np.ndarray, stepped: bool) -> dict[str, np.ndarray]:
        """Gymnasium's vector info layout: key -> (N,) values and '_key' -> (N,) mask."""
        if len(ids) == 0:
            return {}
        info = self.pool.info(ids)
        if not stepped:
            info = {k: v for k, v in info.items() if k not in self.pool._extras}
        out: dict[str, np.ndarray] = {}
        for key, value in info.items():
            full = np.zeros((self.num_envs, *value.shape[1:]), value.dtype)
            full[ids] = value
            mask = np.zeros(self.num_envs, bool)
            mask[ids] = True
            out[key], out["_" + key] = full, mask
        return out

    @staticmethod
    def _merge(a: dict, b: dict) -> dict:
        for key, value in b.items():
            if key.startswith("_"):
                continue
            mask = b["_" + key]
            if key in a:
                a[key][mask] = value[mask]
                a["_" + key] |= mask
            else:
                a[key], a["_" + key] = value, mask
        return a

    def close_extras(self, **kwargs: Any) -> None:
        self.pool.close()

    def __repr__(self) -> str:
        return f"VectorEnv({self.pool.task_id}, num_envs={self.num_envs})"


def make_vec(
    task_id: str,
    num_envs: int,
    threads: int | None = None,
    max_episode_steps: int | None = None,
    **task_kwargs: Any,
) -> VectorEnv:
    """A Gymnasium VectorEnv of num_envs simulations of task_id (TimeLimit: the task's, 1000)."""
    return VectorEnv(make_pool(task_id, num_envs, threads, **task_kwargs), max_episode_steps)


class SingleEnv(gymnasium.Env):
    """A `gymnasium.Env` over one simulation of a task, for `gymnasium.register`.

    `gymnasium.register("han/X-v0", entry_point=SingleEnv, kwargs={"task_id": "han/X-v0"},
    max_episode_steps=1000)` makes `gymnasium.make("han/X-v0", **task_kwargs)` work; TimeLimit comes
    from the registration, as for Gymnasium's own envs.
    """

    metadata = {"render_modes": []}

    def __init__(self, task_id: str, **task_kwargs: Any):
        self.pool = make_pool(task_id, 1, threads=1, **task_kwargs)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.pool.obs_dim,), np.float64)
        self.action_space = spaces.Box(self.pool.action_low, self.pool.action_high, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.pool.reset([seed]).copy()
        info = self.pool.info()
        extras = self.pool._extras
        return obs[0], {k: v[0] for k, v in info.items() if k not in extras}

    def step(self, action):
        action = np.asarray(action)
        if action.shape != (self.pool.act_dim,):
            raise ValueError(f"action must have shape ({self.pool.act_dim},), got {action.shape}")
        obs, reward, terminated = self.pool.step(action[None])
        info = {k: v[0] for k, v in self.pool.info().items()}
        return obs[0].copy(), float(reward[0]), bool(terminated[0]), False, info

    def close(self):
        self.pool.close()


def register_gymnasium(task_id: str, max_episode_steps: int | None = None) -> None:
    """Register a task with Gymnasium under its task_id, through `SingleEnv`."""
    cls = task_class(task_id)
    if task_id not in gymnasium.registry:
        gymnasium.register(
            id=task_id,
            entry_point=SingleEnv,
            kwargs={"task_id": task_id},
            max_episode_steps=max_episode_steps or cls.max_episode_steps,
        )
