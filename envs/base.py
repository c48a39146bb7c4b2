"""Everything a task module imports, in one place (the stable import surface for task authors).

envs/task.py             the task interface (`Task`, `Frame`) and the registry (`TASKS`, `register_task`)
envs/gymnasium_terms.py  Gymnasium's locomotion formulas (rewards, observations, reset noise)
envs/simulators.py       the simulator backends (`mujoco.batch.Batch`, or state rows stepped from Python threads)
envs/pool.py             `Pool`: N simulations of one task, the engine's fast path
envs/wrappers.py         Gymnasium's `VectorEnv` and `Env` over a pool, and registration
"""

from .gymnasium_terms import (
    control_cost,
    in_open_range,
    locomotion_reward,
    reset_noise,
    state_observation,
    xy_position_info,
)
from .pool import Pool, make_pool
from .simulators import Simulations, silence_mujoco_log_file
from .task import TASKS, Frame, Task, TaskConfig, document_spaces, gymnasium_asset, register_task, task_class
from .wrappers import SingleEnv, VectorEnv, make_vec, register_gymnasium

__all__ = [
    "TASKS",
    "Frame",
    "Pool",
    "Simulations",
    "SingleEnv",
    "Task",
    "TaskConfig",
    "VectorEnv",
    "control_cost",
    "document_spaces",
    "gymnasium_asset",
    "in_open_range",
    "locomotion_reward",
    "make_pool",
    "make_vec",
    "register_gymnasium",
    "register_task",
    "reset_noise",
    "silence_mujoco_log_file",
    "state_observation",
    "task_class",
    "xy_position_info",
]
