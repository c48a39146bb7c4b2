"""MuJoCo locomotion tasks on raw `mujoco`, batched and stepped in native threads.

    envs.make_vec(task_id, num_envs, threads=None, **task_kwargs)   # gymnasium.vector.VectorEnv
    envs.make_pool(task_id, num_envs, threads=None, **task_kwargs)  # the engine's fast path
    envs.TASKS                                                      # task_id -> task class

Modules: `task` (the task interface and registry), `gymnasium_terms` (Gymnasium's formulas),
`simulators` (MuJoCo backends), `seeding` (many generators seeded at once), `pool` (`Pool`),
`wrappers` (Gymnasium's APIs over a pool); `base` re-exports all a task module needs. One module
per task below; importing `envs` registers them all (the `han/...` ones with Gymnasium too).
"""

from . import (  # noqa: F401  (each task module registers its task)
    ant,
    ant_mutilated,
    go1,
    half_cheetah,
    hopper,
    pendulum_cheetah,
    swimmer,
    velocity_cheetah,
    walker2d,
)
from .pool import Pool, SplitPool, make_pool
from .task import TASKS, Task, register_task, task_class
from .wrappers import SingleEnv, VectorEnv, attach_vector_entry_points, make_vec, register_gymnasium

# gymnasium.make_vec("HalfCheetah-v5", n, vectorization_mode="vector_entry_point") builds our pool
attach_vector_entry_points(task for task in TASKS if not task.startswith("han/"))

__all__ = [
    "TASKS",
    "Pool",
    "SingleEnv",
    "SplitPool",
    "Task",
    "VectorEnv",
    "make_pool",
    "make_vec",
    "register_gymnasium",
    "register_task",
    "task_class",
]
