"""The batched Gymnasium terms against the per-env arithmetic they stand for, on fresh random rows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.gymnasium_terms import control_cost, locomotion_reward


def _rows(rng: np.random.Generator, n: int, width: int, dtype) -> np.ndarray:
    """Rows whose entries span eight decades, so that any change in the order of the additions shows."""
    return (rng.standard_normal((n, width)) * 10.0 ** rng.uniform(-4, 4, (n, width))).astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("width", [1, 3, 6, 7, 8, 12, 17])
def test_control_cost_is_each_rows_own_sum(dtype, width):
    # Gymnasium: ctrl_cost_weight * np.sum(np.square(action)) on one env's action
    rng = np.random.default_rng()
    actions = _rows(rng, 300, width, dtype)
    weight = float(rng.uniform(0.01, 1.0))
    expected = np.array([weight * np.sum(np.square(row)) for row in actions], dtype)
    got = control_cost(actions, weight)
    assert got.dtype == dtype
    assert got.tobytes() == expected.tobytes()


@dataclasses.dataclass
class _Config:
    forward_reward_weight: float
    ctrl_cost_weight: float = 0.1
    healthy_reward: float = 1.0
    terminate_when_unhealthy: bool = True


@pytest.mark.parametrize("forward_weight", [1.0, 1.25])
@pytest.mark.parametrize("shape", ["plain", "healthy", "contact"])
def test_locomotion_reward_without_terms_gives_the_same_bits(forward_weight, shape):
    rng = np.random.default_rng()
    n = 64
    config = _Config(forward_weight)
    velocity = rng.standard_normal(n) * 3.0
    velocity[:3] = [np.nan, np.inf, -0.0]
    actions = rng.uniform(-1, 1, (n, 6)).astype(np.float32)
    healthy = rng.random(n) < 0.7 if shape != "plain" else None
    contact = rng.random(n) * 0.5 if shape == "contact" else None
    full = locomotion_reward(config, velocity, actions, healthy, contact)
    lean = locomotion_reward(config, velocity, actions, healthy, contact, with_terms=False)
    assert lean[0].tobytes() == full[0].tobytes()
    assert lean[1].tobytes() == full[1].tobytes()
    assert lean[2] == {}
    assert set(full[2]) >= {"reward_forward", "reward_ctrl"}
