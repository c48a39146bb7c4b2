"""Walker2d-v5 on the batch."""

from __future__ import annotations

import dataclasses

import numpy as np

from . import compiled
from .hopper import Hopper
from .task import register_task


@dataclasses.dataclass(frozen=True)
class Walker2dConfig:
    """Gymnasium Walker2d-v5 keyword arguments."""

    #: MJCF file: a path, or a name in Gymnasium's assets (v5 has both feet with friction 0.9).
    xml_file: str = "walker2d_v5.xml"
    #: physics steps (of 0.002 s) per action.
    frame_skip: int = 4
    #: weight of the forward velocity in the reward.
    forward_reward_weight: float = 1.0
    #: weight of sum(action**2) in the reward.
    ctrl_cost_weight: float = 1e-3
    #: reward per step while healthy.
    healthy_reward: float = 1.0
    #: end the episode (terminated=True) when unhealthy.
    terminate_when_unhealthy: bool = True
    #: open range of the torso height rootz while healthy.
    healthy_z_range: tuple[float, float] = (0.8, 2.0)
    #: open range of the torso angle rooty while healthy.
    healthy_angle_range: tuple[float, float] = (-1.0, 1.0)
    #: half-width of the uniform qpos and qvel noise at reset.
    reset_noise_scale: float = 5e-3
    #: drop rootx from the observation.
    exclude_current_positions_from_observation: bool = True


@register_task
class Walker2d(Hopper):
    """Walker2d-v5: a planar biped walking forward (Hopper-v5 with a second leg).

    Reward: forward_reward_weight * x_velocity + healthy_reward * healthy
    - ctrl_cost_weight * sum(action**2). Healthy: rootz within healthy_z_range and rooty within
    healthy_angle_range (open ranges; unlike Hopper-v5, no range on the other state elements).
    Terminates when unhealthy if terminate_when_unhealthy. Observation, reward, termination and info
    are computed as Hopper-v5's.

    Observation (17, float64; 18 with exclude_current_positions_from_observation=False, rootx first):

    | index | observation                                       | unit  |
    |-------|---------------------------------------------------|-------|
    | 0     | rootz (torso height)                              | m     |
    | 1     | rooty (torso angle)                               | rad   |
    | 2-4   | right thigh, leg, foot joint angles               | rad   |
    | 5-7   | left thigh, leg, foot joint angles                | rad   |
    | 8-9   | rootx, rootz velocities, clip ±10                 | m/s   |
    | 10    | rooty angular velocity, clip ±10                  | rad/s |
    | 11-16 | joint angular velocities (right, left), clip ±10  | rad/s |

    Action (6, float32 in [-1, 1]): torques of the right thigh, leg, foot and left thigh, leg,
    foot joints (gear 100).
    """

    task_id = "Walker2d-v5"
    robot_task = "Walker2d-v5"
    Config = Walker2dConfig

    def _fused_step(self, sims, actions, obs, reward, terminated):
        return compiled.hopper_step(self, sims, actions, obs, reward, terminated, None)

    def _healthy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        return self._upright(qpos)
