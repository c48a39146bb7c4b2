"""Exact parity of envs.make_vec with gymnasium.make_vec(..., vectorization_mode="sync").

Same seeds, same float32 actions, 1200 steps (so the TimeLimit at 1000 and NEXT_STEP autoresets are
crossed): observations, rewards, terminations and truncations must be equal bit for bit.
"""

import gymnasium
import numpy as np
import pytest

import envs

NUM_ENVS = 3
STEPS = 1200
SEED = 123


def _actions(rng, shape, step):
    """Random actions, with bursts of saturated ones that make the walkers fall and reset early."""
    actions = rng.uniform(-1.0, 1.0, shape)
    if (step // 40) % 3 == 0:
        actions = np.sign(actions) * 1.5  # outside the box: MuJoCo clamps ctrl, the cost does not
    return actions.astype(np.float32)


def _run_parity(task_id, steps=STEPS, **kwargs):
    ours = envs.make_vec(task_id, NUM_ENVS, threads=2, **kwargs)
    ref = gymnasium.make_vec(task_id, num_envs=NUM_ENVS, vectorization_mode="sync", **kwargs)
    try:
        assert ours.single_observation_space.shape == ref.single_observation_space.shape
        assert np.array_equal(ours.single_action_space.low, ref.single_action_space.low)
        obs, _ = ours.reset(seed=SEED)
        ref_obs, _ = ref.reset(seed=SEED)
        assert np.array_equal(obs, ref_obs)
        rng = np.random.default_rng(7)
        ends = truncations = 0
        for step in range(steps):
            actions = _actions(rng, ref.action_space.shape, step)
            got = ours.step(actions)
            want = ref.step(actions)
            for name, a, b in zip(("obs", "reward", "terminated", "truncated"), got[:4], want[:4]):
                assert a.dtype == b.dtype, (name, step)
                assert np.array_equal(a, b), f"{task_id} {kwargs}: {name} differs at step {step}"
            ends += int(want[2].sum())
            truncations += int(want[3].sum())
        return ends, truncations
    finally:
        ours.close()
        ref.close()


@pytest.mark.parametrize(
    "task_id, kwargs",
    [
        ("HalfCheetah-v5", {}),
        (
            "HalfCheetah-v5",
            {
                "forward_reward_weight": 0.5,
                "ctrl_cost_weight": 0.3,
                "reset_noise_scale": 0.2,
                "exclude_current_positions_from_observation": False,
            },
        ),
        ("Swimmer-v5", {}),
        (
            "Swimmer-v5",
            {"ctrl_cost_weight": 1e-2, "frame_skip": 2, "exclude_current_positions_from_observation": False},
        ),
    ],
)
def test_parity_never_terminating(task_id, kwargs):
    ends, truncations = _run_parity(task_id, **kwargs)
    assert ends == 0 and truncations == NUM_ENVS  # every env crossed the TimeLimit once


@pytest.mark.parametrize(
    "task_id, kwargs",
    [
        ("Hopper-v5", {}),
        (
            "Hopper-v5",
            {
                "healthy_angle_range": (-0.5, 0.5),
                "healthy_reward": 2.0,
                "ctrl_cost_weight": 0.01,
                "reset_noise_scale": 0.05,
                "exclude_current_positions_from_observation": False,
            },
        ),
        ("Walker2d-v5", {}),
        ("Walker2d-v5", {"healthy_z_range": (0.9, 2.0), "forward_reward_weight": 2.0, "frame_skip": 3}),
        ("Ant-v5", {}),
        ("Ant-v5", {"include_cfrc_ext_in_observation": False}),
        (
            "Ant-v5",
            {"include_cfrc_ext_in_observation": False, "contact_cost_weight": 0.0, "healthy_z_range": (0.3, 0.9)},
        ),
        (
            "Ant-v5",
            {
                "main_body": "torso",
                "contact_force_range": (-0.5, 2.0),
                "ctrl_cost_weight": 0.1,
                "healthy_z_range": (0.3, 0.9),
                "exclude_current_positions_from_observation": False,
            },
        ),
    ],
)
def test_parity_terminating(task_id, kwargs):
    ends, _ = _run_parity(task_id, **kwargs)
    assert ends > 0  # episodes ended and were reset along the way
