"""Go1Walk: a Unitree-Go1-class quadruped tracking a forward velocity (the paper's MJX Go1 task)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np

from . import compiled
from .task import Frame, Task, register_task
from .wrappers import register_gymnasium

#: The robot's MJCF (primitive geoms, published dimensions; see the comment at its top).
GO1_XML = Path(__file__).parent / "assets" / "go1.xml"
#: Feet, in the order of the contact sensors, the air-time buffers and the legs' actuators.
FEET = ("FR", "FL", "RR", "RL")


@dataclasses.dataclass(frozen=True)
class Go1WalkConfig:
    """Keyword arguments of han/Go1Walk-v0 (defaults: the paper's modified Playground task)."""

    #: forward velocity to track in the base frame, m/s (the paper uses 1.0, 1.5 and 2.0).
    target_velocity: float = 1.5
    #: width of both Gaussian tracking terms: exp(-error**2 / tracking_sigma).
    tracking_sigma: float = 0.25
    #: scale of the zero-yaw-rate term (the velocity term has scale 1).
    yaw_reward_scale: float = 0.2
    #: end the episode (terminated=True) when the robot is upside down (base-frame gravity z > 0).
    terminate_on_fall: bool = False
    #: control period, s (the policy runs at 50 Hz).
    ctrl_dt: float = 0.02
    #: physics timestep, s; the PD runs at every one (ctrl_dt / sim_dt substeps per action).
    sim_dt: float = 0.004
    #: PD stiffness, N m / rad.
    kp: float = 50.0
    #: PD damping, N m s / rad.
    kd: float = 1.0
    #: joint targets are home pose + action_scale * action, rad.
    action_scale: float = 0.5
    #: half-width of the uniform x and y offsets of the base at reset, m.
    reset_xy_range: float = 0.5
    #: half-width of the uniform yaw of the base at reset, rad.
    reset_yaw_range: float = 3.14
    #: half-width of the uniform base velocities (linear and angular, 6 values) at reset.
    reset_base_velocity_range: float = 0.5
    #: MJCF file of the robot (a "home" keyframe and 12 actuators in the order of FEET x hip/thigh/calf).
    xml_file: str = str(GO1_XML)


# The rotation matrix of a unit quaternion (w, x, y, z), row by row, is 1 - 2 (yy + zz),
# 2 (xy - wz), 2 (xz + wy) / 2 (xy + wz), 1 - 2 (xx + zz), 2 (yz - wx) / 2 (xz - wy),
# 2 (yz + wx), 1 - 2 (xx + yy). Computed in a few numpy calls on all entries at once (each call
# costs a lane several microseconds of cold caches, whatever its size): both products of every
# entry from one gather of factor pairs (components _FACTOR_LEFT x _FACTOR_RIGHT, the entries' first
# products then their second), the first plus the second times its sign (a + (-1) b is a - b
# exactly), times 2, and 1 minus that on the diagonal: per element the same IEEE operations as the
# formulas, so the same bits (tests/envs/test_paper_tasks.py).
_FACTOR_LEFT = np.array([2, 1, 1, 1, 1, 2, 1, 2, 1, 3, 0, 0, 0, 3, 0, 0, 0, 2])
_FACTOR_RIGHT = np.array([2, 2, 3, 2, 1, 3, 3, 3, 1, 3, 3, 2, 3, 3, 1, 2, 1, 2])
_ENTRY_SIGN = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
# each row of R^T v's terms: R's entries times v's components (v0 for row 0, v1 for row 1, v2 for row 2)
_VELOCITY_OF_ENTRY = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])


def _rotation_entries(quat: np.ndarray) -> np.ndarray:
    """(n, 9) rotation matrices (body to world), row-major, of (n, 4) unit quaternions (w, x, y, z)."""
    products = quat[:, _FACTOR_LEFT] * quat[:, _FACTOR_RIGHT]
    rot, second = products[:, :9], products[:, 9:]
    second *= _ENTRY_SIGN
    rot += second
    rot *= 2
    np.subtract(1, rot[:, ::4], out=rot[:, ::4])  # the diagonal: entries 0, 4, 8
    return rot


def _base_velocity_and_gravity(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    rot = _rotation_entries(frame.qpos[:, 3:7])
    # rot^T v summed as einsum("nji,nj->ni") sums it, from +0: 0 + r0 v0 + r1 v1 + r2 v2 (an all-zero
    # sum is +0 then, not -0); terms[:, 3 j + i] = R[j, i] v_j
    terms = rot * frame.qvel[:, _VELOCITY_OF_ENTRY]
    linvel = terms[:, 0:3] + 0.0
    linvel += terms[:, 3:6]
    linvel += terms[:, 6:9]
    return linvel, -rot[:, 6:9]


@register_task
class Go1Walk(Task):
    """Go1-class quadruped (12.75 kg, 12 actuated joints) rewarded for walking forward at a target speed.

    Control: the policy acts at 50 Hz; action a in [-1, 1]^12 sets joint targets home + 0.5 a,
    tracked by PD (kp 50, kd 1) at every 0.004 s physics step (5 substeps per action), each
    torque clipped to the motor limit (23.7 N m hip/thigh, 35.55 N m calf). The PD lives in the
    model as affine actuators (torque = kp (target - q) - kd qdot, clipped by forcerange), so the
    batch steps it natively; kd's term is integrated implicitly (implicitfast).

    Reward per step: dt * (exp(-(v_x - target_velocity)**2 / 0.25) + 0.2 exp(-yaw_rate**2 / 0.25)),
    dt = 0.02 s, v_x the base's forward (base-frame x) velocity, yaw_rate the gyro's z. Falling
    (upside down: gravity's z in the base frame > 0) ends the episode only with
    terminate_on_fall=True (the paper's rollouts run all 1000 steps).

    Reset (as MuJoCo Playground's Go1 joystick): the "home" pose (base 0.29 m, thighs 0.9, calves
    -1.8 rad, at rest) with the base moved by U(-0.5, 0.5) m in x and y, turned by a yaw of
    U(-3.14, 3.14) and given base velocities U(-0.5, 0.5) (6 values); joints at rest in the pose.

    Info (per env): x_velocity, yaw_rate, fallen and the reward terms of the last step;
    base_height; torque (n, 12) of the last substep; episode_mean_velocity (mean v_x),
    episode_mean_air_time (mean duration of the feet's completed swing phases, lift-off to
    touch-down, all feet, s; 0 before any) and episode_steps of the episode so far (at the step
    that ends an episode: that episode's), and last_episode_mean_velocity /
    last_episode_mean_air_time of the episode before the current one.

    Observation (33, float64):

    | index | observation                                              | unit  |
    |-------|----------------------------------------------------------|-------|
    | 0-2   | base linear velocity in the base frame                   | m/s   |
    | 3-5   | base angular velocity in the base frame (gyro)           | rad/s |
    | 6-8   | gravity direction in the base frame (unit vector)        |       |
    | 9-20  | joint angles minus home pose (FR, FL, RR, RL x hip, thigh, calf) | rad |
    | 21-32 | joint velocities (same order)                            | rad/s |

    Action (12, float32 in [-1, 1]): joint target offsets / 0.5 rad, same joint order.
    """

    task_id = "han/Go1Walk-v0"
    robot_task = "han/Go1Walk-v0"
    feet = FEET
    #: the paper judges Go1 gaits with rho 0.4
    convergence_rho = 0.4
    Config = Go1WalkConfig
    max_episode_steps = 1000
    derived_fields = ("sensordata", "actuator_force")

    def __init__(self, config=None, **kwargs):
        super().__init__(config, **kwargs)
        c = self.config
        ratio = c.ctrl_dt / c.sim_dt
        if not (c.sim_dt > 0 and ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
            raise ValueError(f"ctrl_dt must be a positive multiple of sim_dt, got {c.ctrl_dt} and {c.sim_dt}")
        if not (c.tracking_sigma > 0 and c.kp >= 0 and c.kd >= 0):
            raise ValueError("need tracking_sigma > 0, kp >= 0, kd >= 0")
        self._frame_skip = int(round(ratio))

    @property
    def frame_skip(self) -> int:
        return self._frame_skip

    # ---- model ----------------------------------------------------------------------------------

    def model_xml(self) -> str:
        return Path(self.config.xml_file).read_text()

    def compile(self, xml: str) -> mujoco.MjModel:
        """Compile the robot and write the config's timestep and PD into its actuators."""
        c = self.config
        model = mujoco.MjModel.from_xml_string(xml)
        if model.nu != 12 or model.nq != 19 or model.nkey < 1:
            raise ValueError(f"{c.xml_file} must hold a floating base, 12 actuated joints and a 'home' keyframe")
        home = model.key("home").qpos[7:]
        model.opt.timestep = c.sim_dt
        model.actuator_gainprm[:, :] = 0
        model.actuator_biasprm[:, :] = 0
        model.actuator_gainprm[:, 0] = c.kp * c.action_scale
        model.actuator_biasprm[:, 0] = c.kp * home[model.jnt_qposadr[model.actuator_trnid[:, 0]] - 7]
        model.actuator_biasprm[:, 1] = -c.kp
        model.actuator_biasprm[:, 2] = -c.kd
        mujoco.mj_setConst(model, mujoco.MjData(model))
        return model

    def observation_size(self, model):
        return 33

    # ---- episodes -------------------------------------------------------------------------------

    def initial_state(self, model):
        return model.key("home").qpos.copy(), np.zeros(model.nv)

    def reset_state(self, rng, model, init_qpos, init_qvel):
        c = self.config
        qpos, qvel = init_qpos.copy(), init_qvel.copy()
        qpos[0:2] += rng.uniform(-c.reset_xy_range, c.reset_xy_range, size=2)
        yaw = rng.uniform(-c.reset_yaw_range, c.reset_yaw_range)
        turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, qpos[3:7], turn)
        qpos[3:7] = quat
        qvel[0:6] += rng.uniform(-c.reset_base_velocity_range, c.reset_base_velocity_range, size=6)
        return qpos, qvel

    def setup(self, sims):
        model = sims.model
        self._home = model.key("home").qpos[7:].copy()
        self._contact_adr = np.array([model.sensor(f"{foot}_contact").adr[0] for foot in FEET])
        n = sims.num_envs
        self._steps = np.zeros(n, np.int64)
        self._vx_sum = np.zeros(n)
        self._air = np.zeros((n, 4))
        self._air_sum = np.zeros(n)
        self._air_count = np.zeros(n, np.int64)
        self._last_velocity = np.zeros(n)
        self._last_air_time = np.zeros(n)

    def on_reset(self, ids):
        ended = ids[self._steps[ids] > 0]
        self._last_velocity[ended] = self._vx_sum[ended] / self._steps[ended]
        self._last_air_time[ended] = self._air_sum[ended] / np.maximum(self._air_count[ended], 1)
        for buf in (self._steps, self._vx_sum, self._air, self._air_sum, self._air_count):
            buf[ids] = 0

    def on_seed(self, ids):
        # a fresh start reports no previous episode (Gymnasium's determinism check after reset(seed))
        self._last_velocity[ids] = 0.0
        self._last_air_time[ids] = 0.0

    # ---- step -----------------------------------------------------------------------------------

    @staticmethod
    def _base_frame(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """Base linear velocity and gravity direction, both in the base frame, (n, 3) each."""
        return frame.derived("base_frame", _base_velocity_and_gravity)

    def _fused_step(self, sims, actions, obs, reward, terminated):
        return compiled.go1_step(
            self, sims, actions, obs, reward, terminated, (_FACTOR_LEFT, _FACTOR_RIGHT, _ENTRY_SIGN)
        )

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        linvel, gravity = self._base_frame(frame)
        out[:, 0:3] = linvel
        out[:, 3:6] = frame.qvel[:, 3:6]
        out[:, 6:9] = gravity
        out[:, 9:21] = frame.qpos[:, 7:19] - self._home
        out[:, 21:33] = frame.qvel[:, 6:18]
        return out

    def _get_reward(self, frame: Frame, before, actions: np.ndarray):
        c = self.config
        dt = frame.sims.timestep * self.frame_skip
        linvel, gravity = self._base_frame(frame)
        x_velocity = linvel[:, 0]
        yaw_rate = frame.qvel[:, 5]
        reward_velocity = np.exp(-np.square(x_velocity - c.target_velocity) / c.tracking_sigma)
        reward_yaw = c.yaw_reward_scale * np.exp(-np.square(yaw_rate) / c.tracking_sigma)
        reward = dt * (reward_velocity + reward_yaw)
        fallen = gravity[:, 2] > 0
        terminated = fallen.copy() if c.terminate_on_fall else np.zeros(frame.n, bool)
        if not self.keep_info:  # the episode statistics and extras are info's alone
            return reward, terminated, {}

        sel = slice(None) if frame.ids is None else frame.ids
        self._steps[sel] += 1
        self._vx_sum[sel] += x_velocity
        contact = frame.sensordata[:, self._contact_adr] > 0
        air = self._air[sel]
        touchdown = contact & (air > 0)
        self._air_sum[sel] += np.where(touchdown, air, 0.0).sum(axis=1)
        self._air_count[sel] += touchdown.sum(axis=1)
        self._air[sel] = np.where(contact, 0.0, air + dt)

        extras = {
            "x_velocity": x_velocity,
            "yaw_rate": yaw_rate,
            "fallen": fallen,
            "reward_velocity": dt * reward_velocity,
            "reward_yaw": dt * reward_yaw,
        }
        return reward, terminated, extras

    def episode_stats(self, ids=None) -> dict[str, np.ndarray]:
        """Mean forward velocity, mean foot air time and steps of each env's current episode."""
        sel = slice(None) if ids is None else ids
        steps = self._steps[sel]
        return {
            "episode_mean_velocity": self._vx_sum[sel] / np.maximum(steps, 1),
            "episode_mean_air_time": self._air_sum[sel] / np.maximum(self._air_count[sel], 1),
            "episode_steps": steps.copy(),
            "last_episode_mean_velocity": self._last_velocity[sel].copy(),
            "last_episode_mean_air_time": self._last_air_time[sel].copy(),
        }

    def info(self, frame: Frame):
        out = self.episode_stats(frame.ids)
        out["base_height"] = frame.qpos[:, 2].copy()
        out["torque"] = frame.actuator_force.copy()
        return out


register_gymnasium(Go1Walk.task_id)
