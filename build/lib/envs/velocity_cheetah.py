"""VelocityCheetah: HalfCheetah-v5 tracking a target forward velocity (the paper's attractor-switching task)."""

from __future__ import annotations

import dataclasses

import numpy as np

from .gymnasium_terms import control_cost
from .half_cheetah import SPACES, HalfCheetah
from .task import Frame, document_spaces, register_task
from .wrappers import register_gymnasium


@dataclasses.dataclass(frozen=True)
class VelocityCheetahConfig:
    """Keyword arguments of han/VelocityCheetah-v0 (HalfCheetah-v5's, minus the forward weight)."""

    #: forward velocity to track, m/s (the paper uses 2, 4 and 6).
    target_velocity: float = 4.0
    #: MJCF file: a path, or a name in Gymnasium's assets.
    xml_file: str = "half_cheetah.xml"
    #: physics steps (of 0.01 s) per action.
    frame_skip: int = 5
    #: weight of sum(action**2) in the reward.
    ctrl_cost_weight: float = 0.1
    #: half-width of the uniform qpos noise and std of the normal qvel noise at reset.
    reset_noise_scale: float = 0.1
    #: drop rootx from the observation.
    exclude_current_positions_from_observation: bool = True


@register_task
@document_spaces(SPACES)
class VelocityCheetah(HalfCheetah):
    """HalfCheetah-v5 rewarded for running at `target_velocity` instead of as fast as possible.

    Reward per step: -|target_velocity - x_velocity| - ctrl_cost_weight * sum(action**2), with
    x_velocity = (rootx after - rootx before) / dt, dt = 0.05 s, exactly as HalfCheetah-v5 measures
    it. Never terminates (truncation at 1000 steps). Model, reset and dynamics are HalfCheetah-v5's.
    Info: x_velocity, x_position, reward_tracking, reward_ctrl.
    """

    task_id = "han/VelocityCheetah-v0"
    Config = VelocityCheetahConfig

    def _get_reward(self, frame: Frame, x_before: np.ndarray, actions: np.ndarray):
        x_velocity = self._velocity(frame, frame.qpos[:, 0], x_before)
        tracking = -np.abs(self.config.target_velocity - x_velocity)
        ctrl_cost = control_cost(actions, self.config.ctrl_cost_weight)
        reward = tracking - ctrl_cost
        extras = {"x_velocity": x_velocity, "reward_tracking": tracking, "reward_ctrl": -ctrl_cost}
        return reward, np.zeros(frame.n, bool), extras


register_gymnasium(VelocityCheetah.task_id)
