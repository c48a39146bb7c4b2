"""Child process of `render`: draw recorded joint positions with MuJoCo's offscreen renderer, write a GIF/MP4.

    python -m engine.analysis.render '{"task_id": ..., "task_kwargs": ..., "width": 480, "height": 320}'

Run with MUJOCO_GL set (egl or osmesa). It builds the task's model and a GL context first, then
prints "ready" (or exits with code 3: no usable GL context, and the parent tries the next backend
before it spends time on the deployment), reads one JSON line {"job": "job.npz", "out": "x.gif",
"fps": 20} from stdin, and prints JSON {"frames": n} as its last line.
"""

from __future__ import annotations

import io
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

GL_FAILURE = 3


def write_frames(frames, out: Path, fps: float) -> None:
    """Encode the frames as a GIF (or an MP4 through imageio-ffmpeg) and write `out` atomically."""
    from engine.files import atomic_write_bytes

    if out.suffix.lower() == ".mp4":
        import imageio.v2 as imageio

        with tempfile.TemporaryDirectory() as tmp:  # ffmpeg writes to a path
            path = Path(tmp) / out.name
            imageio.mimsave(path, frames, fps=fps)
            atomic_write_bytes(out, path.read_bytes())
        return
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    gif = io.BytesIO()
    duration = max(1, int(round(1000.0 / fps)))
    images[0].save(gif, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)
    atomic_write_bytes(out, gif.getvalue())


def main(spec: dict) -> int:
    import envs  # noqa: F401  (registers the tasks)
    from envs import task_class
    from envs.rendering import FrameRenderer

    task = task_class(spec["task_id"])(**spec["task_kwargs"])
    model = task.build_models(1, np.zeros(1, int))[0]
    try:
        renderer = FrameRenderer(model, spec["width"], spec["height"])
    except Exception as error:  # no GL context on this backend
        print(f"{type(error).__name__}: {error}".splitlines()[0], file=sys.stderr)
        return GL_FAILURE
    print("ready", flush=True)
    line = sys.stdin.readline()
    if not line.strip():
        return 0  # the parent gave up
    job = json.loads(line)
    qpos = np.load(job["job"])["qpos"]
    frames = []
    for q in qpos:
        if not np.isfinite(q).all():
            break
        frames.append(renderer.frame(q))
    renderer.close()
    if not frames:
        print("no finite frames to render", file=sys.stderr)
        return 1
    write_frames(frames, Path(job["out"]), float(job["fps"]))
    print(json.dumps({"frames": len(frames)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(json.loads(sys.argv[1])))
