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
