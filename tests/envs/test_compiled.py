"""The tasks' fused steps (envs.compiled) against the hooks they stand for, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from envs import compiled
from envs.task import Task, task_class

FUSED = ["HalfCheetah-v5", "Swimmer-v5", "Ant-v5", "Hopper-v5", "Walker2d-v5"]


def _pair(task_id: str, n: int, **kwargs):
    """Two pools without info: one takes the task's fused step, the other its hooks."""
    fused = envs.make_pool(task_id, n, threads=2, info=False, **kwargs)
    hooks = envs.make_pool(task_id, n, threads=2, info=False, **kwargs)
    assert fused.task._fused_step is not None
    hooks.task._fused_step = None  # an instance attribute over the class's: the pool calls the hooks
    return fused, hooks


@pytest.mark.parametrize("task_id", FUSED)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("kwargs", [{}, {"forward_reward_weight": 1.3, "ctrl_cost_weight": 0.37}])
def test_fused_step_gives_the_hooks_bits(task_id, dtype, kwargs):
    if task_id == "Ant-v5" and kwargs:  # Ant's own terms too, and the paper's settings
        ant_terms = {"contact_cost_weight": 1e-4, "healthy_reward": 0.7, "include_cfrc_ext_in_observation": False}
        kwargs = {**kwargs, **ant_terms}
    rng = np.random.default_rng()
    n, steps = 6, 40
    seeds = rng.integers(0, 2**31, n)
    fused, hooks = _pair(task_id, n, **kwargs)
    with fused, hooks:
        assert fused.reset(seeds).tobytes() == hooks.reset(seeds).tobytes()
        for k in range(steps):
            actions = rng.uniform(-1.2, 1.2, (n, fused.act_dim)).astype(dtype)
            ids = [1, 4] if k % 7 == 3 else None  # a subset takes the hooks in both
            if ids is not None:
                actions = actions[ids]
            for a, b in zip(fused.step(actions, ids), hooks.step(actions, ids)):
                assert a.tobytes() == b.tobytes(), (task_id, k)
            assert fused.sims.qpos.tobytes() == hooks.sims.qpos.tobytes()


@pytest.mark.parametrize("task_id", FUSED)
def test_fused_step_with_the_root_position_in_the_observation(task_id):
    rng = np.random.default_rng()
    fused, hooks = _pair(task_id, 4, exclude_current_positions_from_observation=False)
    with fused, hooks:
        fused.reset([1, 2, 3, 4])
        hooks.reset([1, 2, 3, 4])
        for _ in range(10):
            actions = rng.uniform(-1, 1, (4, fused.act_dim)).astype(np.float32)
            for a, b in zip(fused.step(actions), hooks.step(actions)):
                assert a.tobytes() == b.tobytes()


def test_a_subclass_does_not_inherit_a_fused_step():
    # its hooks may differ (the pendulum cheetah's observation, the velocity cheetah's reward)
    for task_id in ("han/PendulumCheetah-v0", "han/VelocityCheetah-v0"):
        cls = task_class(task_id)
        assert issubclass(cls, task_class("HalfCheetah-v5")) and cls._fused_step is None
    assert Task._fused_step is None


def test_locomotion_step_declines_actions_of_eight_or_more():
    # numpy sums rows of 8 or more pairwise: the fused step leaves those to the hooks, untouched
    assert compiled.locomotion_step(None, 0, None, np.zeros((3, 8), np.float32), None, None, None) is None


def test_all_finite():
    rng = np.random.default_rng()
    values = rng.standard_normal((9, 5)).astype(np.float32)
    assert compiled.all_finite(values)
    for bad in (np.nan, np.inf, -np.inf):
        broken = values.copy()
        broken[int(rng.integers(9)), int(rng.integers(5))] = bad
        assert not compiled.all_finite(broken)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"contact_cost_weight": 0.0, "include_cfrc_ext_in_observation": False},  # the batch path: no cfrc_ext
        {"terminate_when_unhealthy": False, "healthy_z_range": (0.45, 0.8), "contact_force_range": (-0.3, 0.5)},
        {"main_body": "torso", "exclude_current_positions_from_observation": False},
    ],
)
def test_ant_fused_step_with_other_settings(kwargs):
    # random actions leave the healthy range and exceed the clip bounds within a few dozen steps
    rng = np.random.default_rng()
    fused, hooks = _pair("Ant-v5", 5, **kwargs)
    low, high = fused.task.config.healthy_z_range
    with fused, hooks:
        seeds = rng.integers(0, 2**31, 5)
        fused.reset(seeds)
        hooks.reset(seeds)
        unhealthy = 0
        for _ in range(60):
            actions = rng.uniform(-1, 1, (5, fused.act_dim)).astype(np.float32)
            for x, y in zip(fused.step(actions), hooks.step(actions)):
                assert x.tobytes() == y.tobytes()
            z = fused.sims.qpos[:, 2]
            unhealthy += int(((z < low) | (z > high)).sum())
        assert fused.sims.qpos.tobytes() == hooks.sims.qpos.tobytes()
        if not fused.task.config.terminate_when_unhealthy:
            assert unhealthy > 0  # the survive term was 0 on some steps


def test_pairwise_sum_is_numpys_row_sum():
    rng = np.random.default_rng()
    for dtype in (np.float32, np.float64):
        for count in range(1, compiled.PAIRWISE_MAX + 1):
            row = (rng.standard_normal(count) * rng.uniform(0.1, 100)).astype(dtype)
            offset = int(rng.integers(0, 5))
            padded = np.concatenate([rng.standard_normal(offset).astype(dtype), row])
            expected = np.add.reduce(np.stack([row, row]), axis=1)[0]
            got = np.asarray(compiled.pairwise_sum(padded, offset, count), dtype)
            assert got.tobytes() == expected.tobytes(), (dtype, count)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize(
    "kwargs",
    [{}, {"terminate_on_fall": True, "target_velocity": 1.0, "tracking_sigma": 0.3, "yaw_reward_scale": 0.4}],
)
def test_go1_fused_step_gives_the_hooks_bits(dtype, kwargs):
    # random actions topple some robots within a few dozen steps: the fall flag is covered
    rng = np.random.default_rng()
    n = 6
    fused, hooks = _pair("han/Go1Walk-v0", n, **kwargs)
    with fused, hooks:
        seeds = rng.integers(0, 2**31, n)
        assert fused.reset(seeds).tobytes() == hooks.reset(seeds).tobytes()
        fallen = 0
        for k in range(120):
            actions = rng.uniform(-1, 1, (n, fused.act_dim)).astype(dtype)
            ids = [0, 5] if k % 9 == 4 else None  # a subset takes the hooks in both
            if ids is not None:
                actions = actions[ids]
            for a, b in zip(fused.step(actions, ids), hooks.step(actions, ids)):
                assert a.tobytes() == b.tobytes(), k
            obs = fused.step(np.zeros((n, fused.act_dim), dtype))[0]  # gravity's base-frame z is obs[:, 8]
            assert obs.tobytes() == hooks.step(np.zeros((n, fused.act_dim), dtype))[0].tobytes()
            fallen += int((obs[:, 8] > 0).sum())
        assert fused.sims.qpos.tobytes() == hooks.sims.qpos.tobytes()
        assert fallen > 0


@pytest.mark.parametrize(
    "task_id, kwargs",
    [
        ("Hopper-v5", {"healthy_state_range": (-2.0, 2.0), "terminate_when_unhealthy": False, "healthy_reward": 0.3}),
        ("Walker2d-v5", {"healthy_z_range": (0.9, 1.5), "healthy_angle_range": (-0.5, 0.5), "healthy_reward": 0.5}),
    ],
)
def test_hopper_and_walker_fused_steps_with_other_health_settings(task_id, kwargs):
    # wide actions make the robots unhealthy and their velocities reach the observation's clip
    rng = np.random.default_rng()
    n = 6
    fused, hooks = _pair(task_id, n, **kwargs)
    with fused, hooks:
        seeds = rng.integers(0, 2**31, n)
        assert fused.reset(seeds).tobytes() == hooks.reset(seeds).tobytes()
        clipped = unhealthy = 0
        for _ in range(100):
            actions = rng.uniform(-1.3, 1.3, (n, fused.act_dim)).astype(np.float32)
            a, b = fused.step(actions), hooks.step(actions)
            for x, y in zip(a, b):
                assert x.tobytes() == y.tobytes()
            clipped += int((np.abs(a[0]) == fused.task.QVEL_CLIP).sum())
            unhealthy += int((~fused.task._healthy(fused.sims.qpos, fused.sims.qvel)).sum())
        assert fused.sims.qpos.tobytes() == hooks.sims.qpos.tobytes()
        assert clipped > 0 and unhealthy > 0
