"""Ant-v5 on the batch."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from . import compiled
from .gymnasium_terms import locomotion_reward, state_observation, xy_position_info
from .task import Frame, Task, document_spaces, register_task


@dataclasses.dataclass(frozen=True)
class AntConfig:
    """Gymnasium Ant-v5 keyword arguments."""

    #: MJCF file: a path, or a name in Gymnasium's assets.
    xml_file: str = "ant.xml"
    #: physics steps (of 0.01 s) per action.
    frame_skip: int = 5
    #: weight of the forward velocity (of main_body) in the reward.
    forward_reward_weight: float = 1.0
    #: weight of sum(action**2) in the reward.
    ctrl_cost_weight: float = 0.5
    #: weight of sum(clipped cfrc_ext**2) in the reward.
    contact_cost_weight: float = 5e-4
    #: reward per step while healthy.
    healthy_reward: float = 1.0
    #: body (id or name) whose x-y displacement gives the velocity.
    main_body: int | str = 1
    #: end the episode (terminated=True) when unhealthy.
    terminate_when_unhealthy: bool = True
    #: closed range of the torso height while healthy (the state must also be finite).
    healthy_z_range: tuple[float, float] = (0.2, 1.0)
    #: range the external contact forces cfrc_ext are clipped to.
    contact_force_range: tuple[float, float] = (-1.0, 1.0)
    #: half-width of the uniform qpos noise and std of the normal qvel noise at reset.
    reset_noise_scale: float = 0.1
    #: drop the torso x and y (the first two qpos) from the observation.
    exclude_current_positions_from_observation: bool = True
    #: append the clipped cfrc_ext of every body but the world (13 x 6) to the observation.
    include_cfrc_ext_in_observation: bool = True


#: The rows of Ant-v5's state observation (without contact forces), shared with its variants.
STATE_ROWS = """
    | index  | observation                                          | unit      |
    |--------|------------------------------------------------------|-----------|
    | 0      | torso z                                              | m         |
    | 1-4    | torso orientation quaternion (w, x, y, z)            |           |
    | 5-12   | hip and ankle angles, legs 1-4 (hip_1, ankle_1, ...) | rad       |
    | 13-15  | torso linear velocity (x, y, z)                      | m/s       |
    | 16-18  | torso angular velocity                               | rad/s     |
    | 19-26  | hip and ankle angular velocities, legs 1-4           | rad/s     |
"""
#: Ant-v5's action, shared with its variants.
ACTION = """
    Action (8, float32 in [-1, 1]): torques of hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2,
    hip_3, ankle_3 (gear 150), in the order of the XML's actuators: legs FR, FL, RL, RR.
"""


@register_task
@document_spaces(
    """
    Observation (105, float64; 27 with include_cfrc_ext_in_observation=False; +2 with
    exclude_current_positions_from_observation=False, torso x and y first):
"""
    + STATE_ROWS
    + """    | 27-104 | cfrc_ext of bodies 1-13 (torque:force, 6 each),      | N·m, N    |
    |        | clipped to contact_force_range                       |           |
"""
    + ACTION
)
class Ant(Task):
    """Ant-v5: a four-legged ant walking forward (+x).

    Reward: forward_reward_weight * x_velocity + healthy_reward * healthy
    - ctrl_cost_weight * sum(action**2) - contact_cost_weight * sum(clip(cfrc_ext)**2), x_velocity
    from main_body's position (xpos, as MuJoCo left it after the step). Healthy: finite state and
    torso z within healthy_z_range (closed). Terminates when unhealthy if terminate_when_unhealthy.

    cfrc_ext needs mj_rnePostConstraint after each step, which mujoco.batch.Batch cannot run, so
    this task steps its simulations from Python threads (`envs.simulators.DataSimulations`: state
    rows, one MjData per thread), unless neither the observation nor the reward reads it
    (include_cfrc_ext_in_observation=False and contact_cost_weight=0).
    """

    task_id = "Ant-v5"
    robot_task = "Ant-v5"
    morphology_variant = "han/AntMutilated-v0"
    Config = AntConfig
    normal_qvel_noise = True
    derived_fields = ("xpos", "cfrc_ext")

    @property
    def needs_rne_post_constraint(self) -> bool:
        c = self.config
        return bool(c.include_cfrc_ext_in_observation) or c.contact_cost_weight != 0

    def setup(self, sims):
        main_body = self.config.main_body
        if isinstance(main_body, str):
            self._main_body = mujoco.mj_name2id(sims.model, mujoco.mjtObj.mjOBJ_BODY, main_body)
            if self._main_body < 0:
                raise ValueError(f"main_body {main_body!r} is not a body of the model")
        else:
            self._main_body = int(main_body)
            if not 0 <= self._main_body < sims.model.nbody:
                raise ValueError(f"main_body must be a body id in [0, {sims.model.nbody}) or a name, got {main_body!r}")

    def observation_size(self, model):
        c = self.config
        size = model.nq + model.nv - 2 * int(c.exclude_current_positions_from_observation)
        return size + (model.nbody - 1) * 6 * int(c.include_cfrc_ext_in_observation)

    def before_step(self, frame: Frame):
        return frame.xpos[:, self._main_body, :2].copy()

    def _fused_step(self, sims, actions, obs, reward, terminated):
        return compiled.ant_step(self, sims, actions, obs, reward, terminated)

    def _contact_forces(self, frame: Frame) -> np.ndarray:
        low, high = self.config.contact_force_range
        return np.clip(frame.cfrc_ext, low, high)

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        c = self.config
        state_observation(frame.qpos, frame.qvel, 2 * int(c.exclude_current_positions_from_observation), out)
        if c.include_cfrc_ext_in_observation:
            cfrc_ext = self._contact_forces(frame)[:, 1:].reshape(frame.n, -1)
            out[:, -cfrc_ext.shape[1] :] = cfrc_ext  # after the state
        return out

    def _get_reward(self, frame: Frame, xy_before: np.ndarray, actions: np.ndarray):
        c = self.config
        xy_velocity = self._velocity(frame, frame.xpos[:, self._main_body, :2], xy_before)
        qpos, qvel = frame.qpos, frame.qvel
        finite = np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1)
        z = qpos[:, 2]
        healthy = finite & (c.healthy_z_range[0] <= z) & (z <= c.healthy_z_range[1])  # closed range
        if c.contact_cost_weight != 0:
            squares = np.square(self._contact_forces(frame)).reshape(frame.n, -1)
            contact_cost = c.contact_cost_weight * np.sum(squares, axis=1)
        else:  # cfrc_ext is not computed then; 0 * its (finite, clipped) square sum is +0.0
            contact_cost = np.zeros(frame.n)
        reward, terminated, terms = locomotion_reward(
            c, xy_velocity[:, 0], actions, healthy, contact_cost, with_terms=self.keep_info
        )
        return reward, terminated, {"x_velocity": xy_velocity[:, 0], "y_velocity": xy_velocity[:, 1], **terms}

    def info(self, frame: Frame):
        return xy_position_info(frame.qpos[:, 0:2])
