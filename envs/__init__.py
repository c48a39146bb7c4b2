"""MuJoCo locomotion tasks on raw `mujoco`, batched and stepped in native threads.

    envs.make_vec(task_id, num_envs, threads=None, **task_kwargs)   # gymnasium.vector.VectorEnv
    envs.make_pool(task_id, num_envs, threads=None, **task_kwargs)  # the engine's fast path
    envs.TASKS                                                      # task_id -> task class

See envs/base.py for the pool API and the task interface.
"""

import importlib
import importlib.util

from . import ant, half_cheetah, hopper, swimmer, walker2d  # noqa: F401  (they register themselves)
from .base import TASKS, Pool, SingleEnv, Task, VectorEnv, make_pool, make_vec, register_gymnasium, register_task

# The paper's perturbation and morphology tasks, each in its own module; imported when present so
# that `import envs` registers them (with Gymnasium too).
for _module in ("pendulum_cheetah", "ant_mutilated", "velocity_cheetah", "go1"):
    if importlib.util.find_spec(f"{__name__}.{_module}") is not None:
        importlib.import_module(f"{__name__}.{_module}")

__all__ = [
    "TASKS",
    "Pool",
    "SingleEnv",
    "Task",
    "VectorEnv",
    "make_pool",
    "make_vec",
    "register_gymnasium",
    "register_task",
]
