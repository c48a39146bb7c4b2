"""PendulumCheetah: HalfCheetah-v5 running into heavy hanging pendulums (the paper's perturbation test)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from .gymnasium_terms import state_observation
from .half_cheetah import SPACES, HalfCheetah, HalfCheetahConfig, compile_without_settotalmass, strip_settotalmass
from .task import Frame, document_spaces, register_task
from .wrappers import register_gymnasium

#: Default bob position, m. A good gait runs at about 7 m/s; the head's tip is about 0.76 m ahead
#: of rootx and the bob's radius is 0.1 m, so at 7 m/s from rest (about 0.3 s lost speeding up) the
#: head meets the bob when rootx is about 132.1 m, i.e. at about 19 s of a 50 s (1000-step)
#: deployment, as in the paper's perturbation figure (collision around 19 s).
DEFAULT_PENDULUM_X = 133.0

_CHEETAH_NQ, _CHEETAH_NV = 9, 9


@dataclasses.dataclass(frozen=True)
class _PendulumConfig:
    """The pendulums' keyword arguments (the first of han/PendulumCheetah-v0's)."""

    #: x of each pendulum's anchor and bob, m: a float, or a sequence for several pendulums.
    pendulum_x: float | Sequence[float] = DEFAULT_PENDULUM_X
    #: mass of each bob, kg.
    pendulum_mass: float = 50.0
    #: rope length (the spatial tendon's upper limit), m.
    pendulum_length: float = 1.35
    #: height of the fixed anchors, m; the bob's centre hangs at anchor_height - pendulum_length.
    anchor_height: float = 2.0


@dataclasses.dataclass(frozen=True)
class PendulumCheetahConfig(HalfCheetahConfig, _PendulumConfig):
    """Keyword arguments of han/PendulumCheetah-v0: the pendulums' (first: dataclasses put the fields
    of the last base first), then HalfCheetah-v5's, with their defaults; xml_file is the cheetah's and
    the reset noise moves the cheetah's coordinates only."""


@register_task
@document_spaces(SPACES)
class PendulumCheetah(HalfCheetah):
    """HalfCheetah-v5 with one or more heavy pendulums hanging in its path.

    Each pendulum: a fixed anchor body at (x, 0, anchor_height) with a small non-colliding sphere;
    a free cylinder bob (radius 0.1 m, half-height 0.1 m, condim 4, `pendulum_mass` kg) whose centre
    hangs from the anchor on a rope, a spatial tendon limited to `pendulum_length` (slack when
    shorter). With the defaults the bob's centre hangs 0.65 m above the floor, at torso height, at
    x = 133 m (see DEFAULT_PENDULUM_X). The bob collides with the cheetah and the floor.

    The cheetah is HalfCheetah-v5's, bit for bit: its bodies keep the stock masses (settotalmass 14
    applies to them only), its qpos/qvel come first (qpos[:9], qvel[:9]), its observation, reward
    and reset noise are HalfCheetah-v5's (same draws from the same seed); the pendulums start at
    rest, hanging. Never terminates (truncation at 1000 steps).

    Info (per env): x_position, x_velocity, reward terms; `pendulum_pos` (n, P, 3) bob centres, m;
    `pendulum_contact` (bool) a bob touches the cheetah at the step's last physics substep (contact
    sensor); `pendulum_hit` (bool) a bob has touched the cheetah since the episode began.
    """

    task_id = "han/PendulumCheetah-v0"
    Config = PendulumCheetahConfig
    derived_fields = ("sensordata",)

    def __init__(self, config=None, **kwargs):
        super().__init__(config, **kwargs)
        xs = self.config.pendulum_x
        xs = (xs,) if np.isscalar(xs) else tuple(xs)
        if not xs or not all(np.isfinite(float(x)) for x in xs):
            raise ValueError(f"pendulum_x must be a finite float or a non-empty sequence of them, got {xs!r}")
        c = self.config
        if not (c.pendulum_mass > 0 and c.pendulum_length > 0 and c.anchor_height > c.pendulum_length + 0.1):
            raise ValueError("need pendulum_mass > 0, pendulum_length > 0, anchor_height > pendulum_length + 0.1")
        self.pendulum_x = tuple(float(x) for x in xs)

    # ---- model ----------------------------------------------------------------------------------

    def model_xml(self) -> str:
        """The stock cheetah XML with the pendulums appended (bodies, ropes, contact sensors)."""
        xml = super().model_xml()
        c = self.config
        bob_z = c.anchor_height - c.pendulum_length
        bodies, ropes, sensors = [], [], []
        for i, x in enumerate(self.pendulum_x):
            bodies.append(
                f"""
    <body name="pendulum{i}_anchor" pos="{x!r} 0 {c.anchor_height!r}">
      <geom name="pendulum{i}_anchor" type="sphere" size="0.05" contype="0" conaffinity="0" rgba="0.3 0.3 0.3 1"/>
      <site name="pendulum{i}_top" size="0.01"/>
    </body>
    <body name="pendulum{i}_bob" pos="{x!r} 0 {bob_z!r}">
      <freejoint name="pendulum{i}_free"/>
      <geom name="pendulum{i}_bob" type="cylinder" size="0.1 0.1" mass="{float(c.pendulum_mass)!r}" condim="4"
        contype="1" conaffinity="1" rgba="0.2 0.4 0.8 1"/>
      <site name="pendulum{i}_hook" size="0.01"/>
    </body>"""
            )
            ropes.append(
                f"""
    <spatial name="pendulum{i}_rope" limited="true" range="0 {c.pendulum_length!r}" width="0.005">
      <site site="pendulum{i}_top"/>
      <site site="pendulum{i}_hook"/>
    </spatial>"""
            )
            sensors.append(
                f"""
    <contact name="pendulum{i}_contact" geom1="pendulum{i}_bob" subtree2="torso" num="1" data="found"/>"""
            )
        end = xml.rindex("</worldbody>")
        xml = xml[:end] + "".join(bodies) + "\n  " + xml[end:]
        end = xml.rindex("</mujoco>")
        extra = f"  <tendon>{''.join(ropes)}\n  </tendon>\n  <sensor>{''.join(sensors)}\n  </sensor>\n"
        return xml[:end] + extra + xml[end:]

    def compile(self, xml: str) -> mujoco.MjModel:
        """Compile without settotalmass, then give the cheetah's bodies the stock (scaled) masses."""
        model = mujoco.MjModel.from_xml_string(strip_settotalmass(xml)[0])
        cheetah = compile_without_settotalmass(super().model_xml())
        nb = cheetah.nbody  # the cheetah's bodies come first, the pendulums' after them
        if cheetah.nq != _CHEETAH_NQ or model.nq != _CHEETAH_NQ + 7 * len(self.pendulum_x):
            raise ValueError(f"{self.config.xml_file!r} is not a HalfCheetah model with 9 position coordinates")
        model.body_mass[:nb] = cheetah.body_mass
        model.body_inertia[:nb] = cheetah.body_inertia
        mujoco.mj_setConst(model, mujoco.MjData(model))
        # the solver scales its tolerance by stat.meaninertia: keep the stock cheetah's, so that the
        # 50 kg bobs do not loosen the cheetah's contact solve
        model.stat.meaninertia = cheetah.stat.meaninertia
        model.stat.meanmass = cheetah.stat.meanmass
        return model

    def observation_size(self, model):
        return _CHEETAH_NQ + _CHEETAH_NV - int(self.config.exclude_current_positions_from_observation)

    # ---- episodes -------------------------------------------------------------------------------

    def reset_state(self, rng, model, init_qpos, init_qvel):
        """HalfCheetah-v5's draws for the cheetah's coordinates; the pendulums at rest, hanging."""
        qpos, qvel = init_qpos.copy(), init_qvel.copy()
        cheetah = super().reset_state(rng, model, init_qpos[:_CHEETAH_NQ], init_qvel[:_CHEETAH_NV])
        qpos[:_CHEETAH_NQ], qvel[:_CHEETAH_NV] = cheetah
        return qpos, qvel

    def setup(self, sims):
        self._hit = np.zeros(sims.num_envs, bool)

    def on_reset(self, ids):
        self._hit[ids] = False

    # ---- step -----------------------------------------------------------------------------------

    def _get_obs(self, frame: Frame, out: np.ndarray) -> np.ndarray:
        """HalfCheetah-v5's observation of the cheetah's coordinates."""
        skip = int(self.config.exclude_current_positions_from_observation)
        return state_observation(frame.qpos[:, :_CHEETAH_NQ], frame.qvel[:, :_CHEETAH_NV], skip, out)

    def _get_reward(self, frame: Frame, x_before: np.ndarray, actions: np.ndarray):
        reward, terminated, extras = super()._get_reward(frame, x_before, actions)
        contact = (frame.sensordata[:, : len(self.pendulum_x)] > 0).any(axis=1)
        if frame.ids is None:
            self._hit |= contact
        else:
            self._hit[frame.ids] |= contact
        extras["pendulum_contact"] = contact
        return reward, terminated, extras

    def info(self, frame: Frame):
        out = super().info(frame)
        starts = _CHEETAH_NQ + 7 * np.arange(len(self.pendulum_x))
        out["pendulum_pos"] = frame.qpos[:, starts[:, None] + np.arange(3)]
        out["pendulum_hit"] = self._hit.copy() if frame.ids is None else self._hit[frame.ids]
        return out


register_gymnasium(PendulumCheetah.task_id)
