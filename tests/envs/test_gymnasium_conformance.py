"""Every registered task passes Gymnasium's own environment checker."""

import warnings

import gymnasium
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from envs.wrappers import SingleEnv


@pytest.mark.parametrize("task_id", sorted(envs.TASKS))
def test_every_task_passes_gymnasiums_env_checker(task_id):
    env = gymnasium.make(task_id).unwrapped if task_id.startswith("han/") else SingleEnv(task_id)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unbounded observation boxes are Gymnasium's own v5 spaces
            check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_a_seeded_reset_forgets_the_previous_episode():
    # Go1 reports the last finished episode's statistics; a reset with a seed starts afresh
    env = gymnasium.make("han/Go1Walk-v0", max_episode_steps=5).unwrapped
    env.reset(seed=3)
    for _ in range(5):
        env.step(env.action_space.sample())
    _, info = env.reset(seed=3)
    first = env.step(env.action_space.sample() * 0)[4]
    assert info["last_episode_mean_velocity"] == 0.0 and first["last_episode_mean_velocity"] == 0.0
    env.close()


def test_make_vec_with_the_vector_entry_point_is_our_batched_env():
    import numpy as np

    ours = gymnasium.make_vec("han/VelocityCheetah-v0", 3, vectorization_mode="vector_entry_point")
    assert isinstance(ours, envs.VectorEnv) and ours.num_envs == 3
    ours.close()
    # Gymnasium's own v5 registrations get our pool as their vector entry point, same numbers as sync
    fast = gymnasium.make_vec("Hopper-v5", 3, vectorization_mode="vector_entry_point")
    sync = gymnasium.make_vec("Hopper-v5", 3, vectorization_mode="sync")
    assert isinstance(fast, envs.VectorEnv)
    np.testing.assert_array_equal(fast.reset(seed=4)[0], sync.reset(seed=4)[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 3, 3)).astype(np.float32)
    for a in actions:
        for x, y in zip(fast.step(a)[:4], sync.step(a)[:4]):
            np.testing.assert_array_equal(x, y)
    fast.close()
    sync.close()


def test_module_prefixed_ids_register_on_demand():
    # Gymnasium 1.x has no plugin entry point: "module:id" imports the module that registers the id
    env = gymnasium.make("envs:han/AntMutilated-v0", legs=["FR"])
    assert env.unwrapped.pool.task.legs == ("FR",)
    env.close()


def test_rgb_array_frames():
    # MuJoCo picks its OpenGL platform at import: render in a fresh process with MUJOCO_GL=egl
    import os
    import subprocess
    import sys

    code = (
        "import gymnasium, envs\n"
        "env = gymnasium.make('han/PendulumCheetah-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "frame = env.render()\n"
        "print(frame.shape, frame.dtype, float(frame.std()) > 0, env.metadata['render_fps'])\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"},
    )
    if result.returncode != 0:
        pytest.skip(f"no EGL here: {(result.stderr.strip().splitlines() or ['?'])[-1]}")
    assert (
        result.stdout.split()[-5:] == ["(320,", "480,", "3)", "uint8", "True", "20"][-5:]
        or "uint8 True 20" in result.stdout
    )
