"""Swimmer-v5 on the batch."""

from __future__ import annotations

import dataclasses

import numpy as np

from . import compiled
from .gymnasium_terms import locomotion_reward, state_observation, xy_position_info
from .task import Frame, Task, register_task


@dataclasses.dataclass(frozen=True)
class SwimmerConfig:
    """Gymnasium Swimmer-v5 keyword arguments."""

    #: MJCF file: a path, or a name in Gymnasium's assets.
    xml_file: str = "swimmer.xml"
    #: physics steps (of 0.01 s) per action.
    frame_skip: int = 4
    #: weight of the forward velocity in the reward.
    forward_reward_weight: float = 1.0
    #: weight of sum(action**2) in the reward.
    ctrl_cost_weight: float = 1e-4
    #: half-width of the uniform qpos and qvel noise at reset.
    reset_noise_scale: float = 0.1
    #: drop slider x and y (the first two qpos) from the observation.
    exclude_current_positions_from_observation: bool = True


@register_task
class Swimmer(Task):
    """Swimmer-v5: a three-link swimmer in a viscous fluid, moving forward.

    Reward: forward_reward_weight * x_velocity - ctrl_cost_weight * sum(action**2); never
    terminates.

    Observation (8, float64; 10 with exclude_current_positions_from_observation=False, x and y
    first):

    | index | observation                        | unit  |
    |-------|------------------------------------|-------|
    | 0     | free_body_rot (tip angle)          | rad   |
    | 1-2   | motor1_rot, motor2_rot angles      | rad   |
    | 3-4   | slider x, y velocities             | m/s   |
    | 5     | tip angular velocity               | rad/s |
    | 6-7   | rotor angular velocities           | rad/s |

    Action (2, float32 in [-1, 1]): torques of motor1_rot and motor2_rot (gear 150).
    """

    task_id = "Swimmer-v5"
    robot_task = "Swimmer-v5"
    Config = SwimmerConfig

    def observation_size(self, model):
        return model.nq + model.nv - 2 * int(self.config.exclude_current_positions_from_observation)

    def before_step(self, frame: Frame):
        return frame.qpos[:, 0:2].copy()

    def _fused_step(self, sims, actions, obs, reward, terminated):
        skip = 2 * int(self.config.exclude_current_positions_from_observation)
        return compiled.locomotion_step(self, skip, sims, actions, obs, reward, terminated)

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        skip = 2 * int(self.config.exclude_current_positions_from_observation)
        return state_observation(frame.qpos, frame.qvel, skip, out)

    def _get_reward(self, frame: Frame, xy_before: np.ndarray, actions: np.ndarray):
        xy_velocity = self._velocity(frame, frame.qpos[:, 0:2], xy_before)
        reward, terminated, terms = locomotion_reward(
            self.config, xy_velocity[:, 0], actions, with_terms=self.keep_info
        )
        return reward, terminated, {"x_velocity": xy_velocity[:, 0], "y_velocity": xy_velocity[:, 1], **terms}

    def info(self, frame: Frame):
        return xy_position_info(frame.qpos[:, 0:2])
