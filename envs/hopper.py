"""Hopper-v5 on the batch."""

from __future__ import annotations

import dataclasses

import numpy as np

from . import compiled
from .gymnasium_terms import in_open_range, locomotion_reward, state_observation
from .task import Frame, Task, register_task


@dataclasses.dataclass(frozen=True)
class HopperConfig:
    """Gymnasium Hopper-v5 keyword arguments."""

    #: MJCF file: a path, or a name in Gymnasium's assets.
    xml_file: str = "hopper.xml"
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
    #: open range of every state element but rootx and rootz (qpos[2:], qvel) while healthy.
    healthy_state_range: tuple[float, float] = (-100.0, 100.0)
    #: open range of the torso height rootz while healthy.
    healthy_z_range: tuple[float, float] = (0.7, float("inf"))
    #: open range of the torso angle rooty while healthy.
    healthy_angle_range: tuple[float, float] = (-0.2, 0.2)
    #: half-width of the uniform qpos and qvel noise at reset.
    reset_noise_scale: float = 5e-3
    #: drop rootx from the observation.
    exclude_current_positions_from_observation: bool = True


@register_task
class Hopper(Task):
    """Hopper-v5: a planar one-legged hopper moving forward.

    Reward: forward_reward_weight * x_velocity + healthy_reward * healthy
    - ctrl_cost_weight * sum(action**2). Healthy: all of qpos[2:] and qvel within
    healthy_state_range, rootz within healthy_z_range, rooty within healthy_angle_range (open
    ranges). Terminates when unhealthy if terminate_when_unhealthy.

    Observation (11, float64; 12 with exclude_current_positions_from_observation=False, rootx first):

    | index | observation                          | unit  |
    |-------|--------------------------------------|-------|
    | 0     | rootz (torso height)                 | m     |
    | 1     | rooty (torso angle)                  | rad   |
    | 2-4   | thigh, leg, foot joint angles        | rad   |
    | 5-6   | rootx, rootz velocities, clip ±10    | m/s   |
    | 7     | rooty angular velocity, clip ±10     | rad/s |
    | 8-10  | joint angular velocities, clip ±10   | rad/s |

    Action (3, float32 in [-1, 1]): torques of the thigh, leg and foot joints (gear 200).
    """

    task_id = "Hopper-v5"
    robot_task = "Hopper-v5"
    Config = HopperConfig

    def observation_size(self, model):
        return model.nq + model.nv - int(self.config.exclude_current_positions_from_observation)

    def before_step(self, frame: Frame):
        return frame.qpos[:, 0].copy()

    #: Gymnasium's clip of the observed velocities
    QVEL_CLIP = 10

    def _fused_step(self, sims, actions, obs, reward, terminated):
        return compiled.hopper_step(self, sims, actions, obs, reward, terminated, self.config.healthy_state_range)

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        skip = int(self.config.exclude_current_positions_from_observation)
        return state_observation(frame.qpos, frame.qvel, skip, out, qvel_clip=self.QVEL_CLIP)

    def _upright(self, qpos: np.ndarray) -> np.ndarray:
        """rootz within healthy_z_range and rooty within healthy_angle_range (open ranges)."""
        c = self.config
        return in_open_range(qpos[:, 1], c.healthy_z_range) & in_open_range(qpos[:, 2], c.healthy_angle_range)

    def _healthy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        state_range = self.config.healthy_state_range
        healthy = in_open_range(qpos[:, 2:], state_range).all(axis=1)
        healthy &= in_open_range(qvel, state_range).all(axis=1)
        return healthy & self._upright(qpos)

    def _get_reward(self, frame: Frame, x_before: np.ndarray, actions: np.ndarray):
        x_velocity = self._velocity(frame, frame.qpos[:, 0], x_before)
        healthy = self._healthy(frame.qpos, frame.qvel)
        reward, terminated, terms = locomotion_reward(
            self.config, x_velocity, actions, healthy, with_terms=self.keep_info
        )
        return reward, terminated, {"x_velocity": x_velocity, **terms}

    def info(self, frame: Frame):
        init_z = frame.sims.model.qpos0[1]
        return {"x_position": frame.qpos[:, 0].copy(), "z_distance_from_origin": frame.qpos[:, 1] - init_z}
