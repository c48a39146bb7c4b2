"""Compiled loops of the pool's per-step work: the action check and, for the Gymnasium locomotion
tasks that need nothing else, the whole step's bookkeeping around the physics.

Bit-identical to the numpy code they stand for (`envs.gymnasium_terms`, `Pool.step`), element by
element: numba compiles without fast-math, so each subtraction, division, product and sum is the
same IEEE operation in the same order (tests/envs/test_compiled.py compares every output with the
numpy path on fresh random states and actions). See `engine.compiled` for why these exist.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["all_finite", "begin_locomotion_step", "end_locomotion_step", "locomotion_step"]

_jit = numba.njit(cache=True, nogil=False)


@_jit
def all_finite(values) -> bool:
    """Whether every entry of a 2-D array is finite."""
    n, d = values.shape
    for i in range(n):
        for j in range(d):
            if not np.isfinite(values[i, j]):
                return False
    return True


@_jit
def begin_locomotion_step(actions, ctrl, qpos, x_column, x_before) -> None:
    """ctrl = actions (in ctrl's dtype) and x_before = qpos[:, x_column]: what a locomotion task
    sets and keeps before the physics step."""
    n, m = actions.shape
    for i in range(n):
        for k in range(m):
            ctrl[i, k] = actions[i, k]
        x_before[i] = qpos[i, x_column]


@_jit
def end_locomotion_step(
    qpos, qvel, skip, x_column, x_before, dt, forward_weight, ctrl_weight, actions, obs, reward, terminated
) -> None:
    """After the physics step, for every simulation: obs = (qpos[skip:], qvel) in its first
    columns (`state_observation`), and the reward of a task that never terminates
    (`locomotion_reward`): forward_weight * (qpos[x_column] - x_before) / dt - ctrl_weight *
    sum(action**2), the cost in the actions' dtype (ctrl_weight given in it) summed left to right,
    as numpy sums a row of fewer than 8; terminated = False."""
    n, nq = qpos.shape
    nv = qvel.shape[1]
    m = actions.shape[1]
    width = nq - skip
    for i in range(n):
        for j in range(width):
            obs[i, j] = qpos[i, skip + j]
        for j in range(nv):
            obs[i, width + j] = qvel[i, j]
        forward = forward_weight * ((qpos[i, x_column] - x_before[i]) / dt)
        cost = actions[i, 0] * actions[i, 0]
        for k in range(1, m):
            cost = cost + actions[i, k] * actions[i, k]
        reward[i] = forward - ctrl_weight * cost
        terminated[i] = False


def locomotion_step(
    sims, actions, obs, reward, terminated, *, skip, x_column, frame_skip, forward_weight, ctrl_weight
) -> np.ndarray | None:
    """A whole control step of every simulation of a locomotion task whose reward is
    forward_weight * x velocity - ctrl_weight * sum(action**2) and which never terminates
    (HalfCheetah, Swimmer): the `Task._fused_step` of such tasks. Returns the ids in which MuJoCo
    raised, or None, having done nothing, where the actions are too wide for the sum's order
    (numpy sums rows of 8 or more pairwise)."""
    if not 0 < actions.shape[1] < 8:
        return None
    x_before = np.empty(len(actions))
    begin_locomotion_step(actions, sims.ctrl, sims.qpos, x_column, x_before)
    failed = sims.step(None, frame_skip)
    dt = sims.timestep * frame_skip  # as Task._velocity divides
    end_locomotion_step(
        sims.qpos,
        sims.qvel,
        skip,
        x_column,
        x_before,
        dt,
        forward_weight,
        actions.dtype.type(ctrl_weight),  # the cost is computed in the actions' dtype
        actions,
        obs,
        reward,
        terminated,
    )
    return failed
