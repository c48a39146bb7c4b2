"""The task interface and the task registry.

A *task* (one module per task, mujoco_playground style) says how to build the MuJoCo model, how an
episode starts, how actions drive the physics, and how observation, reward and termination follow
from the batch's arrays. Subclass `Task` and decorate it with `register_task`::

    class MyTask(Task):
        '''Docstring with observation and action tables.'''
        task_id = "han/MyTask-v0"          # registry key (and Gymnasium id, if registered there)
        Config = MyConfig                   # a dataclass of keyword arguments, one doc line per field
        max_episode_steps = 1000            # TimeLimit of the wrappers
        derived_fields = ("xpos",)          # MjData outputs read besides qpos/qvel/ctrl/time
        needs_rne_post_constraint = False   # True: cfrc_ext/cacc/cfrc_int after every step

        def model_xml(self) -> str                        # (a) XML text, edited at will
        def build_models(self, num_envs, variants) -> list[MjModel]
                                                          # (a) one model, or one per simulation
                                                          #     (variants with MjData's layout)
        def observation_size(self, model) -> int
        normal_qvel_noise = False           # the stock reset_state: qpos + U(-s, s), qvel + U(-s, s)
                                            # (True: qvel + s * N(0, 1)), drawn for a batch at once
        def reset_state(self, rng, model, init_qpos, init_qvel) -> (qpos, qvel)
                                                          # or: Gymnasium's reset_model draws, in
                                                          #     order (then one call per simulation)
        def before_step(self, frame) -> object            # copies the reward needs from before
        def apply_actions(self, sims, actions, ids)       # (b) default: ctrl = action, frame_skip
                                                          #     mj_steps; override for PD control
        def _get_obs(self, frame, out) -> out             # batched numpy, no per-sim Python
        def _get_reward(self, frame, before, actions) -> (reward, terminated, extras)
                                                          # (c) extras: dict of (n,) arrays kept
                                                          #     for info()
        def info(self, frame) -> dict                     # (c) state extras computed on demand
        def setup(self, sims) / on_reset(self, ids)       # per-env buffers of the task itself
        def _fused_step(self, sims, actions, obs, reward, terminated) -> failed ids
                                                          # optional: the whole step of every
                                                          #     simulation, without info (below)

`frame` is a `Frame`: `frame.qpos`, `frame.qvel`, `frame.ctrl`, `frame.time` and each of
`derived_fields` as (n, ...) arrays of the simulations of the call (views of the live arrays when
all simulations take part, so copy what must outlive the call). `sims` is the simulator backend
(`envs.simulators.Simulations`): `sims.qpos`/`qvel`/`ctrl`/`time` writable (N, ...) state arrays,
`sims.array(name)` for the derived fields, `sims.step(ids, nstep)`, `sims.forward(ids)`,
`sims.models`, `sims.timestep`. Gymnasium's locomotion formulas are in `envs.gymnasium_terms`.

`self.keep_info` is False in a pool made with info=False (the evaluator's, which never asks for
`info`): the task may then skip what only `info` reads (episode statistics, extras) but must give
the same observations, rewards and terminations. Such a pool, stepping every simulation, calls the
task's `_fused_step` instead of the hooks above where the task defines one: the same step (actions
to ctrl, the physics, observations, rewards and terminations written into the pool's buffers)
done in compiled loops, bit for bit the hooks' results. It is a class's own: a subclass that
changes any hook gets none unless it defines its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import mujoco
import numpy as np

from .gymnasium_terms import reset_noise, reset_noise_rows
from .keywords import check_keywords

if TYPE_CHECKING:
    from .simulators import Simulations

__all__ = ["TASKS", "Frame", "Task", "TaskConfig", "document_spaces", "gymnasium_asset", "register_task", "task_class"]

TASKS: dict[str, type[Task]] = {}


def register_task(cls: type[Task]) -> type[Task]:
    """Class decorator: add a task to `TASKS` under its `task_id`."""
    if not cls.task_id:
        raise ValueError(f"{cls.__name__}.task_id must be a non-empty string")
    if cls.task_id in TASKS and TASKS[cls.task_id] is not cls:
        raise ValueError(f"task_id {cls.task_id!r} is already registered by {TASKS[cls.task_id]}")
    TASKS[cls.task_id] = cls
    return cls


def document_spaces(table: str):
    """Class decorator: append an observation/action `table` to the task's docstring (tasks that
    share their spaces share one table instead of copies)."""

    def decorate(cls: type[Task]) -> type[Task]:
        cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n" + table.rstrip() + "\n    "
        return cls

    return decorate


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


class Frame:
    """The batch's arrays for the simulations of one call, gathered on first access.

    Attributes are MjData fields: qpos, qvel, ctrl, time and the task's derived_fields, each
    (n, ...). With ids=None they are views of the live arrays (no copy); with ids they are copies.
    """

    __slots__ = ("sims", "ids", "n", "_cache")

    def __init__(self, sims: Simulations, ids: np.ndarray | None):
        self.sims = sims
        self.ids = ids
        self.n = sims.num_envs if ids is None else len(ids)
        self._cache: dict[str, np.ndarray] = {}

    def derived(self, name: str, compute: Callable[[Frame], Any]) -> Any:
        """`compute(self)`, computed once per frame: what `_get_obs` and `_get_reward` both need from
        the same state (the pool hands both the same frame)."""
        key = "derived:" + name
        cache = self._cache
        if key not in cache:
            cache[key] = compute(self)
        return cache[key]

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

    # What the task is, for the analyses (they look it up here, never from task ids):
    #: the stock task of this robot (variants of a robot share its genomes' shapes and settings).
    robot_task: ClassVar[str] = ""
    #: the task that hangs heavy pendulums in this robot's path (`run.py perturb`), if any.
    pendulum_variant: ClassVar[str | None] = None
    #: the task with this robot's damaged morphologies (`run.py morph`), if any.
    morphology_variant: ClassVar[str | None] = None
    #: a morphology variant's damaged morphologies, and its keywords that pick one per simulation
    #: (one for all, a list spread over the simulations)
    morphologies: ClassVar[tuple[str, ...]] = ()
    morphology_keywords: ClassVar[tuple[str, str]] = ("", "")
    #: feet whose air time the task reports at the end of an episode (`run.py gait`).
    feet: ClassVar[tuple[str, ...]] = ()
    #: the paper's threshold factor rho of the fixed-point criterion for this task.
    convergence_rho: ClassVar[float] = 0.9
    #: the stock reset's qvel noise: normal (scale * N(0, 1), HalfCheetah, Ant) or uniform.
    normal_qvel_noise: ClassVar[bool] = False

    #: False when the pool's caller never asks for `info` (set by the pool before `setup`): the
    #: task may skip the bookkeeping only `info` reads; observations and rewards stay the same.
    keep_info: bool = True

    #: `_fused_step(sims, actions, obs, reward, terminated) -> failed ids` (see the module
    #: docstring), or None: the pool then calls before_step, apply_actions, _get_obs, _get_reward.
    _fused_step: ClassVar[Callable[..., np.ndarray] | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "_fused_step" not in cls.__dict__:  # not inherited: it stands for the hooks of its class
            cls._fused_step = None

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
            check_keywords(self.task_id, type(config), kwargs)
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

    def build_models(self, num_envs: int, variants: np.ndarray) -> list[mujoco.MjModel]:
        """One model for all simulations, or num_envs models with the same MjData layout.

        variants: (num_envs,) ints, each simulation's variant index: a task with several bodies
        (AntMutilated's legs) gives simulation i the body of variants[i]. The pool's default is
        0..num_envs-1; the evaluator passes each simulation's repeat index, so that the body a
        rollout gets depends on its repeat only, not on the lane, shard or worker that runs it.
        """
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
        return reset_noise(rng, init_qpos, init_qvel, self.config.reset_noise_scale, self.normal_qvel_noise)

    def reset_states(
        self,
        rngs: list[np.random.Generator],
        models: list[mujoco.MjModel],
        init_qpos: np.ndarray,
        init_qvel: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """`reset_state` of n simulations, (n, nq) and (n, nv), from their generators, models and
        (n, nq) and (n, nv) initial states. A task that draws its own reset (overrides reset_state)
        is called once per simulation; the stock draws are made for the batch at once."""
        if type(self).reset_state is not Task.reset_state:
            qpos, qvel = np.empty(init_qpos.shape), np.empty(init_qvel.shape)
            for k, (rng, model) in enumerate(zip(rngs, models)):
                qpos[k], qvel[k] = self.reset_state(rng, model, init_qpos[k], init_qvel[k])
            return qpos, qvel
        return reset_noise_rows(rngs, init_qpos, init_qvel, self.config.reset_noise_scale, self.normal_qvel_noise)

    def setup(self, sims: Simulations) -> None:
        """Called once by the pool, after the simulations exist: allocate per-env buffers here."""

    def on_reset(self, ids: np.ndarray) -> None:
        """Called after the simulations ids were reset (ids: int array)."""

    def on_seed(self, ids: np.ndarray) -> None:
        """Called after `on_reset` for the simulations whose generator was seeded anew: a fresh
        start (Gymnasium's reset(seed=...)), so whatever the task keeps across episodes is forgotten."""

    # ---- step -----------------------------------------------------------------------------------

    def before_step(self, frame: Frame) -> Any:
        """What _get_reward needs from before the physics step (copies, not views)."""
        return None

    def _velocity(self, frame: Frame, position: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Gymnasium's velocity: (position - before) / dt, dt = timestep * frame_skip."""
        return (position - before) / (frame.sims.timestep * self.frame_skip)

    def apply_actions(self, sims: Simulations, actions: np.ndarray, ids: np.ndarray | None) -> np.ndarray:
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
