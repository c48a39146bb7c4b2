"""Offscreen frames of one simulation with MuJoCo's renderer (needs EGL or OSMesa: MUJOCO_GL)."""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["FrameRenderer", "tracking_camera"]


def tracking_camera(model: mujoco.MjModel):
    """The model's "track" camera, else a free camera following body 1 from the side."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
    if cam >= 0:
        return cam
    free = mujoco.MjvCamera()
    free.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    free.trackbodyid = 1
    free.distance = 3.0
    free.elevation = -15.0
    free.azimuth = 90.0
    return free


class FrameRenderer:
    """RGB frames (height, width, 3) of a model at given joint positions and velocities."""

    def __init__(self, model: mujoco.MjModel, width: int = 480, height: int = 320):
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.model = model
        self.data = mujoco.MjData(model)
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        self.camera = tracking_camera(model)

    def frame(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> np.ndarray:
        self.data.qpos[:] = qpos
        if qvel is not None:
            self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()
