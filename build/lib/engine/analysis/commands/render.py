"""`python run.py render RUN_DIR`: frames of a deployed genome from MuJoCo's offscreen renderer."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from engine import deploy as dep

from ..inputs import (
    AnalysisError,
    genome_choice,
    load,
    run_name,
    select,
)

RENDER_BACKENDS = ("egl", "osmesa")


class NoGLBackend(AnalysisError):
    pass


def render(
    run,
    out="gait.gif",
    seconds: float = 10.0,
    genome="best",
    seed: int = 0,
    fps: float | None = None,
    width: int = 480,
    height: int = 320,
    *,
    threads: int | None = None,
) -> dict:
    """`python run.py render RUN_DIR --out gait.gif`: frames from MuJoCo's offscreen renderer.

    The frames are drawn in a child process with MUJOCO_GL set to the first backend that works
    (MUJOCO_GL if the user set it, else egl, then osmesa), because MuJoCo and PyOpenGL pick their
    GL platform once per process, at import. The child opens its GL context first; the deployment
    runs here only once one did, and its joint positions go to the child through a temporary file.
    """
    run = load(run)
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise AnalysisError(f"--out must end in .gif or .mp4; got {str(out)!r}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise AnalysisError("writing .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); use a .gif") from None
    which = genome_choice(genome)
    genome_vec = select(run, which)
    if fps is not None and not float(fps) > 0:
        raise AnalysisError(f"--fps must be > 0; got {fps}")
    spec = {
        "task_id": run.config.task.id,
        "task_kwargs": dict(run.config.task.kwargs),
        "width": int(width),
        "height": int(height),
    }
    backends = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else list(RENDER_BACKENDS)
    errors = []
    for backend in backends:
        env = dict(os.environ, MUJOCO_GL=backend)
        if backend in ("egl", "osmesa"):
            env["PYOPENGL_PLATFORM"] = backend
        else:
            env.pop("PYOPENGL_PLATFORM", None)
        child = subprocess.Popen(
            [sys.executable, "-m", "engine.analysis.render", json.dumps(spec)],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ready = False
        for line in child.stdout:  # MuJoCo may print warnings before the context is up
            if line.strip() == "ready":
                ready = True
                break
        if not ready:
            _, err = child.communicate()
            last = (err.strip().splitlines() or ["failed"])[-1]
            if child.returncode != 3:  # not a GL problem
                raise AnalysisError(f"rendering failed: {last}")
            errors.append(f"{backend}: {last}")
            continue
        try:
            traj = dep.deploy_run(
                run, genome_vec, seeds=[seed], seconds=seconds, record=("qpos", "rewards"), threads=threads
            )
        except BaseException:
            child.kill()
            child.wait()
            raise
        dt = traj.dt
        rate = min(30.0, 1.0 / dt) if fps is None else float(fps)
        stride = max(1, int(round((1.0 / dt) / rate)))
        L = int(traj.lengths[0])
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            job = Path(tmp) / "job.npz"
            np.savez(job, qpos=traj.qpos[0, : L + 1 : stride])
            stdout, err = child.communicate(
                json.dumps({"job": str(job), "out": str(out), "fps": 1.0 / (dt * stride)}) + "\n"
            )
        if child.returncode != 0:
            raise AnalysisError(f"rendering failed: {(err.strip().splitlines() or ['failed'])[-1]}")
        info = json.loads(stdout.strip().splitlines()[-1])
        return {
            "command": "render",
            "run": run_name(run),
            "out": str(out),
            "backend": backend,
            "frames": info["frames"],
            "fps": 1.0 / (dt * stride),
            "width": width,
            "height": height,
            "seconds": L * dt,
            "return": float(traj.returns()[0]),
            "genome": which,
            "seed": seed,
        }
    raise NoGLBackend(
        "no OpenGL backend for offscreen rendering ("
        + "; ".join(errors)
        + "); install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL"
    )
