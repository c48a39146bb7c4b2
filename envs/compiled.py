"""Compiled loops of the pool's per-step work: the action check and, for the Gymnasium locomotion
tasks that need nothing else, the whole step's bookkeeping around the physics.

Bit-identical to the numpy code they stand for (`envs.gymnasium_terms`, `Pool.step`), element by
element: numba compiles without fast-math, so each subtraction, division, product and sum is the
same IEEE operation in the same order (tests/envs/test_compiled.py compares every output with the
numpy path on fresh random states and actions). See `engine.compiled` for why these exist.
"""

from __future__ import annotations

import functools
import sys
import threading

import numpy as np

__all__ = ["all_finite", "begin_locomotion_step", "end_locomotion_step", "lazy_njit", "locomotion_step"]

_compile_lock = threading.Lock()


def lazy_njit(fn):
    """`numba.njit(cache=True)(fn)`, made at fn's first call. numba's import and first dispatch
    (~1-1.5 s and ~150 MB of RSS here, once per process) are then paid by the processes that step a
    pool, not by every one that imports the package (`--help`, a config error's one-line message).
    The module's global is replaced by the compiled function, so later calls through the module go
    to numba's dispatcher directly."""
    module = sys.modules[fn.__module__]
    name = fn.__name__

    @functools.wraps(fn)
    def first_call(*args):
        with _compile_lock:  # two lanes' first steps may come at once
            compiled = getattr(module, name)
            if compiled is first_call:
                import numba

                compiled = numba.njit(cache=True)(fn)
                setattr(module, name, compiled)
        return compiled(*args)

    return first_call


_jit = lazy_njit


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
def begin_locomotion_step(actions, ctrl, qpos, x_before) -> None:
    """ctrl = actions (in ctrl's dtype) and x_before = qpos[:, 0] (the root's x): what a locomotion
    task sets and keeps before the physics step."""
    n, m = actions.shape
    for i in range(n):
        for k in range(m):
            ctrl[i, k] = actions[i, k]
        x_before[i] = qpos[i, 0]


@_jit
def end_locomotion_step(
    qpos, qvel, skip, x_before, dt, forward_weight, ctrl_weight, actions, obs, reward, terminated
) -> None:
    """After the physics step, for every simulation: obs = (qpos[skip:], qvel) in its first
    columns (`state_observation`), and the reward of a task that never terminates
    (`locomotion_reward`): forward_weight * (qpos[0] - x_before) / dt - ctrl_weight *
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
        forward = forward_weight * ((qpos[i, 0] - x_before[i]) / dt)
        cost = actions[i, 0] * actions[i, 0]
        for k in range(1, m):
            cost = cost + actions[i, k] * actions[i, k]
        reward[i] = forward - ctrl_weight * cost
        terminated[i] = False


def locomotion_step(task, skip, sims, actions, obs, reward, terminated) -> np.ndarray | None:
    """A whole control step of every simulation of a locomotion task whose reward is
    forward_reward_weight * x velocity - ctrl_cost_weight * sum(action**2) (its config's weights)
    and which never terminates, its observation qpos[skip:] then qvel (HalfCheetah, Swimmer): the
    `Task._fused_step` of such tasks. Returns the ids in which MuJoCo raised, or None, having done
    nothing, where the actions are too wide for the sum's order (numpy sums rows of 8 or more
    pairwise)."""
    if not 0 < actions.shape[1] < 8:
        return None
    config, frame_skip = task.config, task.frame_skip
    x_before = np.empty(len(actions))
    begin_locomotion_step(actions, sims.ctrl, sims.qpos, x_before)
    failed = sims.step(None, frame_skip)
    dt = sims.timestep * frame_skip  # as Task._velocity divides
    end_locomotion_step(
        sims.qpos,
        sims.qvel,
        skip,
        x_before,
        dt,
        config.forward_reward_weight,
        actions.dtype.type(config.ctrl_cost_weight),  # the cost is computed in the actions' dtype
        actions,
        obs,
        reward,
        terminated,
    )
    return failed
