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

__all__ = [
    "all_finite",
    "ant_step",
    "begin_locomotion_step",
    "end_ant_step",
    "end_go1_step",
    "end_hopper_step",
    "end_locomotion_step",
    "go1_step",
    "hopper_step",
    "lazy_njit",
    "locomotion_step",
    "pairwise_sum",
]

_compile_lock = threading.Lock()


def lazy_njit(fn):
    """`numba.njit(cache=True)(fn)`, made at the first call of any such function of fn's module.
    numba's import and first dispatch (~1-1.5 s and ~150 MB of RSS here, once per process) are then
    paid by the processes that step a pool, not by every one that imports the package (`--help`, a
    config error's one-line message). The module's globals are all replaced by their compiled
    functions at once, so that one compiled function can call another (numba resolves a call by
    the global's value when it compiles), and later calls through the module go to numba's
    dispatcher directly."""
    module = sys.modules[fn.__module__]
    _lazy.setdefault(module.__name__, []).append(fn)

    @functools.wraps(fn)
    def first_call(*args):
        with _compile_lock:  # two lanes' first steps may come at once
            pending = _lazy.pop(module.__name__, [])
            if pending:
                import numba

                for each in pending:
                    setattr(module, each.__name__, numba.njit(cache=True)(each))
        return getattr(module, fn.__name__)(*args)

    return first_call


#: per module, the functions lazy_njit has not compiled yet
_lazy: dict[str, list] = {}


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
def begin_locomotion_step(actions, ctrl, position, x_before) -> None:
    """ctrl = actions (in ctrl's dtype) and x_before = position, the (n,) x coordinate a task's
    velocity is measured on (the root's qpos[:, 0], Ant's main body's xpos): what a locomotion
    task sets and keeps before the physics step."""
    n, m = actions.shape
    for i in range(n):
        for k in range(m):
            ctrl[i, k] = actions[i, k]
        x_before[i] = position[i]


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


def _velocity_and_cost_terms(task, sims, actions) -> tuple:
    """(dt, forward_reward_weight, ctrl_cost_weight) as the hooks use them: dt = timestep x
    frame_skip (as `Task._velocity` divides), the control cost's weight in the actions' dtype (the
    cost is computed in it, as Gymnasium does on the float32 action)."""
    config = task.config
    return (
        sims.timestep * task.frame_skip,
        float(config.forward_reward_weight),
        actions.dtype.type(config.ctrl_cost_weight),
    )


def locomotion_step(task, skip, sims, actions, obs, reward, terminated) -> np.ndarray | None:
    """A whole control step of every simulation of a locomotion task whose reward is
    forward_reward_weight * x velocity - ctrl_cost_weight * sum(action**2) (its config's weights)
    and which never terminates, its observation qpos[skip:] then qvel (HalfCheetah, Swimmer): the
    `Task._fused_step` of such tasks. Returns the ids in which MuJoCo raised, or None, having done
    nothing, where the actions are too wide for the sum's order (numpy sums rows of 8 or more
    pairwise)."""
    if not 0 < actions.shape[1] < 8:
        return None
    x_before = np.empty(len(actions))
    begin_locomotion_step(actions, sims.ctrl, sims.qpos[:, 0], x_before)
    failed = sims.step(None, task.frame_skip)
    end_locomotion_step(
        sims.qpos,
        sims.qvel,
        skip,
        x_before,
        *_velocity_and_cost_terms(task, sims, actions),
        actions,
        obs,
        reward,
        terminated,
    )
    return failed


#: the longest row `pairwise_sum` sums as numpy does (numpy's PW_BLOCKSIZE)
PAIRWISE_MAX = 128


@_jit
def pairwise_sum(values, start, count):
    """values[start:start + count], 0 < count <= PAIRWISE_MAX, summed as numpy's add reduction sums
    a contiguous row (its pairwise summation): rows of fewer than 8 left to right, longer ones in
    eight running sums, one per position modulo 8, combined as ((0+1)+(2+3))+((4+5)+(6+7)), then
    the remainder one after the other. (numpy sums longer rows as two halves; a recursive loop
    crashes when numba loads it from its cache, so callers leave those rows to numpy.)"""
    if count < 8:
        total = values[start]
        for i in range(1, count):
            total += values[start + i]
        return total
    r0, r1, r2, r3 = values[start], values[start + 1], values[start + 2], values[start + 3]
    r4, r5, r6, r7 = values[start + 4], values[start + 5], values[start + 6], values[start + 7]
    i = 8
    whole = count - count % 8
    while i < whole:
        k = start + i
        r0 += values[k]
        r1 += values[k + 1]
        r2 += values[k + 2]
        r3 += values[k + 3]
        r4 += values[k + 4]
        r5 += values[k + 5]
        r6 += values[k + 6]
        r7 += values[k + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < count:
        total += values[start + i]
        i += 1
    return total


@_jit
def _clip(x, low, high):
    """np.clip of one float: NaN stays NaN, as numpy's clip loop does."""
    if not np.isnan(x):
        x = x if x > low else low
    if not np.isnan(x):
        x = x if x < high else high
    return x


@_jit
def end_ant_step(
    qpos,
    qvel,
    xpos,
    cfrc_ext,
    main_body,
    skip,
    x_before,
    dt,
    forward_weight,
    ctrl_weight,
    contact_weight,
    contact_low,
    contact_high,
    healthy_reward,
    z_low,
    z_high,
    terminate_when_unhealthy,
    include_contact_forces,
    actions,
    obs,
    reward,
    terminated,
):
    """After the physics step, for every simulation: Ant's observation (`state_observation`, then
    the clipped cfrc_ext of bodies 1.. where included) and reward as `Ant._get_reward` and
    `locomotion_reward` compute them: forward_weight * (xpos[main_body, 0] - x_before) / dt (the
    product skipped at weight 1, as there) + healthy * healthy_reward - (ctrl_weight *
    sum(action**2) in the actions' dtype + contact_weight * sum(clip(cfrc_ext)**2)), both sums
    numpy's pairwise ones over the row; healthy = finite state and z_low <= qpos[2] <= z_high."""
    n, nq = qpos.shape
    nv = qvel.shape[1]
    m = actions.shape[1]
    nbody = cfrc_ext.shape[1]
    width = nq - skip
    forces = nbody * 6
    squares = np.empty(max(forces, 1))
    action_squares = np.empty(m, actions.dtype)
    contact_columns = obs.shape[1] - (nbody - 1) * 6
    for i in range(n):
        for j in range(width):
            obs[i, j] = qpos[i, skip + j]
        for j in range(nv):
            obs[i, width + j] = qvel[i, j]
        finite = True
        for j in range(nq):
            if not np.isfinite(qpos[i, j]):
                finite = False
        for j in range(nv):
            if not np.isfinite(qvel[i, j]):
                finite = False
        z = qpos[i, 2]
        healthy = finite and z_low <= z and z <= z_high
        for b in range(nbody):
            for k in range(6):
                clipped = _clip(cfrc_ext[i, b, k], contact_low, contact_high)
                squares[b * 6 + k] = clipped * clipped
                if include_contact_forces and b > 0:
                    obs[i, contact_columns + (b - 1) * 6 + k] = clipped
        if contact_weight != 0:
            contact_cost = contact_weight * pairwise_sum(squares, 0, forces)
        else:
            contact_cost = 0.0
        for k in range(m):
            action_squares[k] = actions[i, k] * actions[i, k]
        ctrl_cost = ctrl_weight * pairwise_sum(action_squares, 0, m)
        x_velocity = (xpos[i, main_body, 0] - x_before[i]) / dt
        forward = x_velocity if forward_weight == 1.0 else forward_weight * x_velocity
        survive = (1.0 if healthy else 0.0) * healthy_reward
        reward[i] = (forward + survive) - (np.float64(ctrl_cost) + contact_cost)
        terminated[i] = terminate_when_unhealthy and not healthy


def ant_step(task, sims, actions, obs, reward, terminated) -> np.ndarray | None:
    """A whole control step of every simulation of Ant-v5 (`Ant._fused_step`): ctrl, the main
    body's x before, the physics, then `end_ant_step`. Returns the ids in which MuJoCo raised, or
    None, having done nothing, where a row to sum is longer than `PAIRWISE_MAX` (a model of more
    than 21 bodies)."""
    if actions.shape[1] > PAIRWISE_MAX or sims.model.nbody * 6 > PAIRWISE_MAX:
        return None
    config, frame_skip, main_body = task.config, task.frame_skip, task._main_body
    x_before = np.empty(len(actions))
    xpos = sims.array("xpos")  # a view of what every step refreshes, on either backend
    begin_locomotion_step(actions, sims.ctrl, xpos[:, main_body, 0], x_before)
    failed = sims.step(None, frame_skip)
    low, high = config.contact_force_range
    z_low, z_high = config.healthy_z_range
    # cfrc_ext is computed only where the task needs mj_rnePostConstraint; elsewhere (the batch)
    # its weight is 0 and it is not observed, and zeros stand in for it, as in the hooks (0 times
    # an uncomputed inf would be NaN)
    cfrc_ext = sims.array("cfrc_ext") if task.needs_rne_post_constraint else np.zeros((len(actions), 1, 6))
    end_ant_step(
        sims.qpos,
        sims.qvel,
        xpos,
        cfrc_ext,
        main_body,
        2 * int(config.exclude_current_positions_from_observation),
        x_before,
        *_velocity_and_cost_terms(task, sims, actions),
        float(config.contact_cost_weight),
        float(low),
        float(high),
        float(config.healthy_reward),
        float(z_low),
        float(z_high),
        bool(config.terminate_when_unhealthy),
        bool(config.include_cfrc_ext_in_observation),
        actions,
        obs,
        reward,
        terminated,
    )
    return failed


@_jit
def end_go1_step(
    qpos, qvel, home, factor_left, factor_right, entry_sign, target_velocity, tracking_sigma, obs, velocity_arg, yaw_arg
):
    """After the physics step, for every simulation: Go1Walk's observation, and the arguments of
    its reward's two exponentials, velocity_arg = -(v_x - target)**2 / sigma and yaw_arg =
    -yaw_rate**2 / sigma (numpy computes the exponentials: its exp need not round as libm's does).
    The base frame as `envs.go1._base_velocity_and_gravity` computes it, entry by entry in the same
    operations: R's entry e = 2 (q[l_e] q[r_e] + sign_e q[l_9+e] q[r_9+e]), 1 minus that on the
    diagonal; v_base_i = ((0 + R[0, i] v_0) + R[1, i] v_1) + R[2, i] v_2; gravity = -R's last row."""
    n = qpos.shape[0]
    rot = np.empty(9)
    for i in range(n):
        for e in range(9):
            first = qpos[i, 3 + factor_left[e]] * qpos[i, 3 + factor_right[e]]
            second = qpos[i, 3 + factor_left[9 + e]] * qpos[i, 3 + factor_right[9 + e]]
            entry = (first + second * entry_sign[e]) * 2.0
            rot[e] = 1.0 - entry if e % 4 == 0 else entry
        for k in range(3):
            linvel = rot[k] * qvel[i, 0] + 0.0
            linvel += rot[3 + k] * qvel[i, 1]
            linvel += rot[6 + k] * qvel[i, 2]
            obs[i, k] = linvel
            obs[i, 3 + k] = qvel[i, 3 + k]
            obs[i, 6 + k] = -rot[6 + k]
        for j in range(12):
            obs[i, 9 + j] = qpos[i, 7 + j] - home[j]
            obs[i, 21 + j] = qvel[i, 6 + j]
        error = obs[i, 0] - target_velocity
        velocity_arg[i] = -(error * error) / tracking_sigma
        yaw = qvel[i, 5]
        yaw_arg[i] = -(yaw * yaw) / tracking_sigma


@_jit
def _go1_reward(velocity_term, yaw_term, yaw_reward_scale, dt, obs, terminate_on_fall, reward, terminated):
    """reward = dt * (velocity_term + yaw_reward_scale * yaw_term); terminated = fallen (gravity's
    base-frame z > 0) where terminate_on_fall."""
    for i in range(len(reward)):
        reward[i] = dt * (velocity_term[i] + yaw_reward_scale * yaw_term[i])
        terminated[i] = terminate_on_fall and obs[i, 8] > 0


def go1_step(task, sims, actions, obs, reward, terminated, factors) -> np.ndarray:
    """A whole control step of every simulation of han/Go1Walk-v0 without info (`Go1Walk._fused_step`):
    ctrl, the physics, `end_go1_step`, numpy's two exponentials, the reward. `factors`: the
    rotation's (left, right, sign) tables of `envs.go1`."""
    config = task.config
    sims.ctrl[...] = actions
    failed = sims.step(None, task.frame_skip)
    n = len(actions)
    velocity, yaw = np.empty(n), np.empty(n)
    left, right, sign = factors
    end_go1_step(
        sims.qpos,
        sims.qvel,
        task._home,
        left,
        right,
        sign,
        float(config.target_velocity),
        float(config.tracking_sigma),
        obs,
        velocity,
        yaw,
    )
    np.exp(velocity, out=velocity)
    np.exp(yaw, out=yaw)
    dt = sims.timestep * task.frame_skip  # as Go1Walk._get_reward
    _go1_reward(
        velocity, yaw, float(config.yaw_reward_scale), dt, obs, bool(config.terminate_on_fall), reward, terminated
    )
    return failed


@_jit
def end_hopper_step(
    qpos,
    qvel,
    skip,
    x_before,
    dt,
    forward_weight,
    ctrl_weight,
    healthy_reward,
    state_range_checked,
    state_low,
    state_high,
    z_low,
    z_high,
    angle_low,
    angle_high,
    terminate_when_unhealthy,
    qvel_clip,
    actions,
    obs,
    reward,
    terminated,
):
    """After the physics step, for every simulation: Hopper's and Walker2d's observation (qpos[skip:],
    then qvel clipped to +-qvel_clip) and reward as their hooks and `locomotion_reward` compute
    them: forward_weight * (qpos[0] - x_before) / dt (the product skipped at weight 1) + healthy *
    healthy_reward - ctrl_weight * sum(action**2) in the actions' dtype (numpy's row sum);
    healthy: rootz (qpos[1]) and rooty (qpos[2]) within their open ranges, and, where
    state_range_checked (Hopper), qpos[2:] and qvel within the state range."""
    n, nq = qpos.shape
    nv = qvel.shape[1]
    m = actions.shape[1]
    width = nq - skip
    squares = np.empty(m, actions.dtype)
    for i in range(n):
        for j in range(width):
            obs[i, j] = qpos[i, skip + j]
        for j in range(nv):
            obs[i, width + j] = _clip(qvel[i, j], -qvel_clip, qvel_clip)
        healthy = True
        if state_range_checked:
            for j in range(2, nq):
                if not (state_low < qpos[i, j] and qpos[i, j] < state_high):
                    healthy = False
            for j in range(nv):
                if not (state_low < qvel[i, j] and qvel[i, j] < state_high):
                    healthy = False
        z, angle = qpos[i, 1], qpos[i, 2]
        healthy = healthy and z_low < z and z < z_high and angle_low < angle and angle < angle_high
        for k in range(m):
            squares[k] = actions[i, k] * actions[i, k]
        ctrl_cost = ctrl_weight * pairwise_sum(squares, 0, m)
        x_velocity = (qpos[i, 0] - x_before[i]) / dt
        forward = x_velocity if forward_weight == 1.0 else forward_weight * x_velocity
        survive = (1.0 if healthy else 0.0) * healthy_reward
        reward[i] = (forward + survive) - np.float64(ctrl_cost)
        terminated[i] = terminate_when_unhealthy and not healthy


def hopper_step(task, sims, actions, obs, reward, terminated, state_range) -> np.ndarray | None:
    """A whole control step of every simulation of Hopper-v5 (state_range: its healthy_state_range)
    or Walker2d-v5 (None: no range on the state) (`_fused_step`): ctrl and rootx before, the
    physics, then `end_hopper_step`. Returns the ids in which MuJoCo raised, or None, having done
    nothing, for actions wider than `PAIRWISE_MAX`."""
    if actions.shape[1] > PAIRWISE_MAX:
        return None
    config, frame_skip = task.config, task.frame_skip
    x_before = np.empty(len(actions))
    begin_locomotion_step(actions, sims.ctrl, sims.qpos[:, 0], x_before)
    failed = sims.step(None, frame_skip)
    state_low, state_high = (0.0, 0.0) if state_range is None else state_range
    z_low, z_high = config.healthy_z_range
    angle_low, angle_high = config.healthy_angle_range
    end_hopper_step(
        sims.qpos,
        sims.qvel,
        int(config.exclude_current_positions_from_observation),
        x_before,
        *_velocity_and_cost_terms(task, sims, actions),
        float(config.healthy_reward),
        state_range is not None,
        float(state_low),
        float(state_high),
        float(z_low),
        float(z_high),
        float(angle_low),
        float(angle_high),
        bool(config.terminate_when_unhealthy),
        float(task.QVEL_CLIP),
        actions,
        obs,
        reward,
        terminated,
    )
    return failed
