"""HalfCheetah-v5 on the batch."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np

from . import compiled
from .gymnasium_terms import locomotion_reward, state_observation
from .task import Frame, Task, document_spaces, register_task


@dataclasses.dataclass(frozen=True)
class HalfCheetahConfig:
    """Gymnasium HalfCheetah-v5 keyword arguments."""

    #: MJCF file: a path, or a name in Gymnasium's assets.
    xml_file: str = "half_cheetah.xml"
    #: physics steps (of 0.01 s) per action.
    frame_skip: int = 5
    #: weight of the forward velocity in the reward.
    forward_reward_weight: float = 1.0
    #: weight of sum(action**2) in the reward.
    ctrl_cost_weight: float = 0.1
    #: half-width of the uniform qpos noise and std of the normal qvel noise at reset.
    reset_noise_scale: float = 0.1
    #: drop rootx from the observation.
    exclude_current_positions_from_observation: bool = True


_SETTOTALMASS = re.compile(r'\s+settotalmass="([^"]*)"')


def strip_settotalmass(xml: str) -> tuple[str, float | None]:
    """The MJCF text without its <compiler>'s settotalmass attribute, and that total mass (or None)."""
    match = _SETTOTALMASS.search(xml)
    if match is None:
        return xml, None
    return xml[: match.start()] + xml[match.end() :], float(match.group(1))


def compile_without_settotalmass(xml: str) -> mujoco.MjModel:
    """Compile MJCF whose <compiler> may carry settotalmass, without MuJoCo 4's deprecation warning.

    The attribute is removed from the text and applied as the warning advises, mj_setTotalmass then
    mj_setConst on the compiled model. mj_setConst leaves the statistics the compiler derived from
    the masses alone, and the solver scales its tolerance by stat.meaninertia, so those two are
    recomputed as the compiler does. The result equals the stock compile bit for bit
    (tests/test_envs_hygiene.py compares every array and statistic).
    """
    xml, total_mass = strip_settotalmass(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    if total_mass is None:
        return model
    mujoco.mj_setTotalmass(model, total_mass)
    mujoco.mj_setConst(model, mujoco.MjData(model))
    model.stat.meanmass = _sequential_sum(model.body_mass[1:]) / (model.nbody - 1)
    model.stat.meaninertia = _sequential_sum(model.dof_M0) / model.nv  # mean diagonal of M at qpos0
    return model


def _sequential_sum(values: np.ndarray) -> float:
    """Left-to-right sum, as the compiler's C loop adds (numpy's pairwise sum may round apart)."""
    total = 0.0
    for value in values.tolist():
        total += value
    return total


#: HalfCheetah-v5's observation and action tables, part of the docstrings of it and its variants.
SPACES = """
    Observation (17, float64; 18 with exclude_current_positions_from_observation=False, rootx first):

    | index | observation                       | unit    |
    |-------|-----------------------------------|---------|
    | 0     | rootz (torso height)              | m       |
    | 1     | rooty (torso angle)               | rad     |
    | 2-4   | bthigh, bshin, bfoot angles       | rad     |
    | 5-7   | fthigh, fshin, ffoot angles       | rad     |
    | 8-9   | rootx, rootz velocities           | m/s     |
    | 10    | rooty angular velocity            | rad/s   |
    | 11-16 | the six joint angular velocities  | rad/s   |

    Action (6, float32 in [-1, 1]): torques of bthigh, bshin, bfoot, fthigh, fshin, ffoot (gears
    120, 90, 60, 120, 60, 30).
"""


@register_task
@document_spaces(SPACES)
class HalfCheetah(Task):
    """HalfCheetah-v5: a planar cheetah running forward.

    Reward: forward_reward_weight * x_velocity - ctrl_cost_weight * sum(action**2); never
    terminates (episodes end by truncation at 1000 steps).
    """

    task_id = "HalfCheetah-v5"
    robot_task = "HalfCheetah-v5"
    pendulum_variant = "han/PendulumCheetah-v0"
    Config = HalfCheetahConfig
    normal_qvel_noise = True

    def compile(self, xml: str) -> mujoco.MjModel:
        return compile_without_settotalmass(xml)

    def observation_size(self, model):
        return model.nq + model.nv - int(self.config.exclude_current_positions_from_observation)

    def before_step(self, frame: Frame):
        return frame.qpos[:, 0].copy()

    def _fused_step(self, sims, actions, obs, reward, terminated):
        skip = int(self.config.exclude_current_positions_from_observation)
        return compiled.locomotion_step(self, skip, sims, actions, obs, reward, terminated)

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        skip = int(self.config.exclude_current_positions_from_observation)
        return state_observation(frame.qpos, frame.qvel, skip, out)

    def _get_reward(self, frame: Frame, x_before: np.ndarray, actions: np.ndarray):
        x_velocity = self._velocity(frame, frame.qpos[:, 0], x_before)
        reward, terminated, terms = locomotion_reward(self.config, x_velocity, actions, with_terms=self.keep_info)
        return reward, terminated, {"x_velocity": x_velocity, **terms}

    def info(self, frame: Frame):
        return {"x_position": frame.qpos[:, 0].copy()}
