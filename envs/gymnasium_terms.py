"""Gymnasium's locomotion formulas, batched over simulations, for task modules.

`reset_noise` (reset_model's draws; `reset_noise_rows` for many simulations at once),
`state_observation` (qpos less the root position, then qvel),
`in_open_range`, `locomotion_reward` (forward reward, healthy reward and termination, control and
contact costs, with their info terms), `control_cost` and `xy_position_info`. Each rounds as
Gymnasium's own env does, so that the tasks match it bit for bit (tests/envs).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "control_cost",
    "in_open_range",
    "locomotion_reward",
    "reset_noise",
    "reset_noise_rows",
    "state_observation",
    "xy_position_info",
]


def control_cost(actions: np.ndarray, weight: float) -> np.ndarray:
    """Gymnasium's `weight * sum(action**2)` per row, in the actions' dtype.

    Gymnasium computes it on the float32 action, so the sum and the product are float32 there.
    numpy sums a row of fewer than 8 left to right, and so does its reduction over the columns of
    a column-major array, one column added to all rows at a time: the same additions, in one
    vectorized loop per column instead of a loop call per row (a third faster for 256 rows of 6).
    Longer rows are summed pairwise, in blocks of 8, so they keep numpy's row reduction
    (tests/envs/test_gymnasium_terms.py compares both with each row's own sum).
    """
    if actions.ndim == 2 and actions.shape[1] < _PAIRWISE_BLOCK:
        squares = np.square(actions, out=np.empty(actions.shape, actions.dtype, order="F"))
    else:
        squares = np.square(actions)
    return weight * np.add.reduce(squares, axis=1)  # np.sum's own reduction, without its wrapper


#: numpy's pairwise summation adds rows shorter than this one element after the other.
_PAIRWISE_BLOCK = 8


def reset_noise(
    rng: np.random.Generator,
    init_qpos: np.ndarray,
    init_qvel: np.ndarray,
    scale: float,
    normal_qvel: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Gymnasium's reset_model draws, in its order: qpos + U(-scale, scale), then qvel + U(-scale,
    scale), or qvel + scale * N(0, 1) with normal_qvel (HalfCheetah, Ant)."""
    qpos = init_qpos + rng.uniform(low=-scale, high=scale, size=len(init_qpos))
    if normal_qvel:
        qvel = init_qvel + scale * rng.standard_normal(len(init_qvel))
    else:
        qvel = init_qvel + rng.uniform(low=-scale, high=scale, size=len(init_qvel))
    return qpos, qvel


def _uniform_is_low_plus_width_times_random() -> bool:
    """Whether this numpy's `Generator.uniform(low, high)` rounds as `low + (high - low) * random()`
    computed in two numpy operations. Its C code is that expression; a build that fuses the
    multiply-add into one FMA instruction (compilers may, on ARM64 for one) rounds apart, which
    draws of awkward bounds show at once."""
    low, high = -0.1, 0.3
    drawn = np.random.default_rng(20261222).uniform(low, high, 1024)
    composed = low + (high - low) * np.random.default_rng(20261222).random(1024)
    return drawn.tobytes() == composed.tobytes()


#: `reset_noise_rows` draws unit uniforms and scales them for the whole batch (else one
#: `uniform` call per simulation and row, which rounds as Gymnasium's env whatever the build).
UNIFORM_FROM_RANDOM = _uniform_is_low_plus_width_times_random()


def reset_noise_rows(
    rngs: list[np.random.Generator],
    init_qpos: np.ndarray,
    init_qvel: np.ndarray,
    scale: float,
    normal_qvel: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """`reset_noise` for n simulations, generator k drawing row k: (n, nq) qpos and (n, nv) qvel from
    (n, nq) and (n, nv) initial states, bit for bit those of n reset_noise calls.

    Each generator makes one call per draw and the arithmetic runs on the whole batch: numpy's
    `uniform(low, high)` is `low + (high - low) * random()`, which `UNIFORM_FROM_RANDOM` checks
    this numpy rounds as the batch's two operations do (tests/envs compare both ways with
    `reset_noise` and Gymnasium's resets)."""
    low, high = -scale, scale
    composed = UNIFORM_FROM_RANDOM
    draws_qpos = np.empty(init_qpos.shape)
    draws_qvel = np.empty(init_qvel.shape)
    for rng, draws_q, draws_v in zip(rngs, draws_qpos, draws_qvel):
        if composed:
            rng.random(out=draws_q)
        else:
            draws_q[...] = rng.uniform(low, high, len(draws_q))
        if normal_qvel:
            rng.standard_normal(out=draws_v)
        elif composed:
            rng.random(out=draws_v)
        else:
            draws_v[...] = rng.uniform(low, high, len(draws_v))
    if composed:
        width = high - low
        draws_qpos = low + width * draws_qpos
        if not normal_qvel:
            draws_qvel = low + width * draws_qvel
    qpos = init_qpos + draws_qpos
    qvel = init_qvel + (scale * draws_qvel if normal_qvel else draws_qvel)
    return qpos, qvel


def state_observation(
    qpos: np.ndarray, qvel: np.ndarray, skip: int, out: np.ndarray, qvel_clip: float | None = None
) -> np.ndarray:
    """Gymnasium's locomotion observation: qpos[:, skip:] then qvel (clipped to ±qvel_clip), written
    to the first columns of out; returns out."""
    nq = qpos.shape[1] - skip
    state = out[:, : nq + qvel.shape[1]]
    state[:, :nq] = qpos[:, skip:]
    if qvel_clip is None:
        state[:, nq:] = qvel
    else:
        np.clip(qvel, -qvel_clip, qvel_clip, out=state[:, nq:])
    return out


def in_open_range(values: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """lo < values < hi, elementwise (False for NaN)."""
    lo, hi = bounds
    return (lo < values) & (values < hi)


def locomotion_reward(
    config: Any,
    x_velocity: np.ndarray,
    actions: np.ndarray,
    healthy: np.ndarray | None = None,
    contact_cost: np.ndarray | None = None,
    with_terms: bool = True,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Gymnasium's locomotion reward: (reward, terminated, reward terms).

    reward = (forward_reward_weight * x_velocity [+ healthy_reward * healthy])
    - (ctrl_cost_weight * sum(action**2) [+ contact_cost]), grouped as Gymnasium adds. With healthy,
    terminated = ~healthy if config.terminate_when_unhealthy; never otherwise. The terms, in order:
    reward_forward, reward_ctrl, [reward_contact,] [reward_survive]; with_terms=False (a pool that
    keeps no info) returns no terms and skips what only they need.
    """
    weight = config.forward_reward_weight
    if with_terms or weight != 1.0:
        forward = weight * x_velocity
    else:
        forward = x_velocity  # x * 1.0 is x, bit for bit
    ctrl_cost = control_cost(actions, config.ctrl_cost_weight)
    terms = {"reward_forward": forward, "reward_ctrl": -ctrl_cost} if with_terms else {}
    costs = ctrl_cost
    if contact_cost is not None:
        costs = ctrl_cost + contact_cost
        if with_terms:
            terms["reward_contact"] = -contact_cost
    if healthy is None:
        return forward - costs, np.zeros(len(x_velocity), bool), terms
    survive = healthy * config.healthy_reward
    if with_terms:
        terms["reward_survive"] = survive
    terminated = ~healthy if config.terminate_when_unhealthy else np.zeros(len(healthy), bool)
    return (forward + survive) - costs, terminated, terms


def xy_position_info(xy: np.ndarray) -> dict[str, np.ndarray]:
    """x_position, y_position and distance_from_origin of (n, 2) positions, as Gymnasium's info."""
    return {
        "x_position": xy[:, 0].copy(),
        "y_position": xy[:, 1].copy(),
        # row by row, as Gymnasium: its 1-D norm is sqrt(dot), which rounds apart from a
        # vectorized sum of squares (computed on demand only, so the loop costs little)
        "distance_from_origin": np.array([np.linalg.norm(row, ord=2) for row in xy]),
    }
