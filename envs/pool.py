"""The pool: N simulations of one task, stepped in native threads, the engine's fast path.

Pool API (`envs.make_pool(task_id, num_envs, threads=None, variants=None, info=True, **task_kwargs)`)::

    pool.obs_dim, pool.act_dim, pool.num_envs, pool.dt, pool.task_id
    obs = pool.reset(seeds, ids=None)    # (n, obs_dim) float64; seeds (n,) ints, or None entries /
                                         # seeds=None to continue each env's generator (Gymnasium's
                                         # reset() without a seed); noise draws identical to Gymnasium
    obs, reward, terminated = pool.step(actions, ids=None, out=None)
                                         # actions (n, act_dim) float32/float64 for the simulations ids
                                         # (sorted unique ints or a boolean mask; None = all); no
                                         # autoreset, no truncation; the arrays are preallocated views
                                         # that the next call overwrites; out: a C-contiguous
                                         # (n, obs_dim) float64 array to write obs into instead
    pool.info(ids=None)                  # dict of (n,) arrays: the task's extras (x_position,
                                         # x_velocity, reward terms, ...) and the flags below,
                                         # computed on demand only; a pool made with info=False
                                         # (the evaluator's) keeps none of it and refuses the call
    pool.close()

`SplitPool([pool, pool, ...])` has the same API over consecutive parts, each a pool of its own, so
that a step's parts can run on different threads (the evaluator's lanes, `engine.evaluate`).

Flags in `info`: `nonfinite_action` (the last action had a NaN/inf: that simulation was not stepped,
its episode ended with terminated=True and reward 0, and its observation is that of its unchanged
state), `physics_warning` (MuJoCo reset the simulation during the last step because it diverged, as
Gymnasium's env would too), `physics_error` (MuJoCo raised an error in that simulation: it kept its
state and its episode ended). None of these touch the other simulations.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import compiled
from .seeding import reseed
from .simulators import BatchSimulations, DataSimulations, IdleThreads, Simulations, resolve_threads
from .task import Frame, Task, task_class

__all__ = ["Pool", "SplitPool", "make_pool", "parts_of"]


def _as_ids(ids: Any, num_envs: int) -> np.ndarray | None:
    """None, or sorted unique int ids; accepts int sequences and boolean masks of shape (N,)."""
    if ids is None:
        return None
    ids = np.asarray(ids)
    if ids.dtype == bool:
        if ids.shape != (num_envs,):
            raise ValueError(f"ids as a boolean mask must have shape ({num_envs},), got {ids.shape}")
        return None if ids.all() else np.flatnonzero(ids)
    if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"ids must be a 1-D array of ints or a boolean mask, got {ids.dtype} {ids.shape}")
    ids = ids.astype(np.intp, copy=False)
    if ids.size:
        if ids[0] < 0 or ids[-1] >= num_envs or (ids.size > 1 and not (ids[1:] > ids[:-1]).all()):
            raise ValueError(f"ids must be sorted, unique and in [0, {num_envs}), got {ids}")
    return ids


class Pool:
    """N simulations of one task, stepped in native threads: the engine's fast path.

    See the module docstring for the API. Results are those of Gymnasium's env with the same seeds
    and actions, bit for bit.
    """

    def __init__(self, task: Task, num_envs: int, threads: int | None = None, variants=None, info: bool = True):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.task = task
        self.task_id = task.task_id
        self.num_envs = n = int(num_envs)
        self.threads = resolve_threads(threads, n)
        if variants is None:
            variants = np.arange(n)
        variants = np.asarray(variants)
        if variants.shape != (n,) or not np.issubdtype(variants.dtype, np.integer) or (variants < 0).any():
            raise ValueError(f"variants must be {n} non-negative ints (one per simulation), got {variants!r}")
        models = task.build_models(n, variants)
        if len(models) not in (1, n):
            raise ValueError(f"{type(task).__name__}.build_models returned {len(models)} models, need 1 or {n}")
        self.models = tuple(models)
        model = models[0]
        if task.needs_rne_post_constraint:
            self.sims: Simulations = DataSimulations(models, n, self.threads, rne_post_constraint=True)
        else:
            self.sims = BatchSimulations(models, n, self.threads)
        for name in task.derived_fields:
            self.sims.array(name)  # bind once, so that every call refreshes it
        init_states = [task.initial_state(m) for m in models]
        self._init_qpos = np.stack([q for q, _ in init_states])  # (models, nq)
        self._init_qvel = np.stack([v for _, v in init_states])
        self.obs_dim = int(task.observation_size(model))
        self.act_dim = int(model.nu)
        self.dt = float(model.opt.timestep) * task.frame_skip
        # a step that advanced the clock by less than this restarted the simulation (see _step)
        self._restarted_below = self.dt - 0.5 * float(model.opt.timestep)
        low, high = model.actuator_ctrlrange.T.astype(np.float32)
        self.action_low, self.action_high = low, high
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._obs = np.zeros((n, self.obs_dim))
        self._reward = np.zeros(n)
        self._terminated = np.zeros(n, bool)
        self._flags = {
            "nonfinite_action": np.zeros(n, bool),
            "physics_warning": np.zeros(n, bool),
            "physics_error": np.zeros(n, bool),
        }
        self._extras: dict[str, np.ndarray] = {}
        self._all = np.arange(n)
        # without info the per-step extras are not kept, nor the task's own statistics (a lane's
        # step is a fixed count of numpy calls, each paying for cold caches: fewer is faster)
        task.keep_info = bool(info)
        task.setup(self.sims)
        self._closed = False

    # ---- reset ----------------------------------------------------------------------------------

    def reset(self, seeds: Any = None, ids: Any = None) -> np.ndarray:
        """Start new episodes in the simulations ids; returns their (n, obs_dim) observations.

        seeds: (n,) ints, one per simulation of the call, as Gymnasium's `env.reset(seed=s)`; a None
        entry (or seeds=None) continues that env's generator, as `env.reset()` does.
        """
        ids = _as_ids(ids, self.num_envs)
        sel = self._all if ids is None else ids
        n = len(sel)
        if seeds is None:
            seeds = [None] * n
        elif np.isscalar(seeds) or np.ndim(seeds) != 1 or len(seeds) != n:
            raise ValueError(f"seeds must be a sequence of {n} ints (one per simulation reset), got {seeds!r}")
        if n == 0:
            return self._obs[:0]
        seed_list = list(seeds)
        for seed in seed_list:
            if seed is not None and (
                isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0
            ):
                raise ValueError(f"seeds must be non-negative ints or None, got {seed!r}")
        self.sims.reset(ids)
        sel_list = sel.tolist()
        seeded = [i for i, seed in zip(sel_list, seed_list) if seed is not None]
        for i in sel_list:
            if self._rngs[i] is None:  # fresh entropy, as Gymnasium's lazy np_random (kept if seeded)
                self._rngs[i] = np.random.Generator(np.random.PCG64())
        if seeded:
            # Gymnasium's np_random(seed) is Generator(PCG64(seed)): each env's generator re-seeded
            reseed([self._rngs[i] for i in seeded], [seed for seed in seed_list if seed is not None])
        model_index = sel % len(self.models)
        qpos, qvel = self.task.reset_states(
            [self._rngs[i] for i in sel_list],
            [self.models[k] for k in model_index.tolist()],
            self._init_qpos[model_index],
            self._init_qvel[model_index],
        )
        if ids is None:
            self.sims.qpos[...] = qpos
            self.sims.qvel[...] = qvel
        else:
            self.sims.qpos[sel] = qpos
            self.sims.qvel[sel] = qvel
        failed = self.sims.forward(ids)
        for flag in self._flags.values():
            flag[sel] = False
        if len(failed):
            self._flags["physics_error"][failed] = True
        for extra in self._extras.values():
            extra[sel] = 0
        self.task.on_reset(sel)
        if seeded:
            self.task.on_seed(np.array(seeded, np.intp))
        out = self._obs[:n]
        self.task._get_obs(Frame(self.sims, ids), out)
        return out

    # ---- step -----------------------------------------------------------------------------------

    def _check_actions(self, actions: Any, n: int) -> np.ndarray:
        actions = np.asarray(actions)
        if actions.shape != (n, self.act_dim):
            raise ValueError(f"actions must have shape ({n}, {self.act_dim}) for {n} simulations, got {actions.shape}")
        if actions.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float32 or float64), got dtype {actions.dtype}")
        if actions.dtype.kind != "f":
            actions = actions.astype(np.float64)
        return actions

    def _check_out(self, out: Any, n: int) -> np.ndarray:
        if (
            type(out) is not np.ndarray
            or out.shape != (n, self.obs_dim)
            or out.dtype != np.float64
            or not out.flags.c_contiguous
        ):
            raise ValueError(f"out must be a C-contiguous float64 array of shape ({n}, {self.obs_dim})")
        return out

    def step(
        self, actions: Any, ids: Any = None, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the simulations ids by one control step; (obs, reward, terminated), (n, ...).
        obs is `out` where given (the caller's buffer, written in place of the pool's own)."""
        ids = _as_ids(ids, self.num_envs)
        n = self.num_envs if ids is None else len(ids)
        actions = self._check_actions(actions, n)
        obs = self._obs[:n] if out is None else self._check_out(out, n)
        reward, terminated = self._reward[:n], self._terminated[:n]
        if n == 0:
            return obs, reward, terminated
        finite = None if compiled.all_finite(actions) else np.isfinite(actions).all(axis=1)
        if finite is None or finite.all():
            self._step(actions, ids, obs, reward, terminated)
            return obs, reward, terminated
        # a non-finite action ends that episode without touching its simulation or the others
        sel = self._all if ids is None else ids
        good = np.flatnonzero(finite)
        if len(good):
            self._step(actions[good], sel[good], obs[: len(good)], reward[: len(good)], terminated[: len(good)])
            good_obs, good_reward, good_term = (
                obs[: len(good)].copy(),
                reward[: len(good)].copy(),
                terminated[: len(good)].copy(),
            )
        bad = np.flatnonzero(~finite)
        self._flags["nonfinite_action"][sel[bad]] = True
        bad_obs = np.empty((len(bad), self.obs_dim))  # their unchanged state's observation
        self.task._get_obs(Frame(self.sims, sel[bad]), bad_obs)
        if len(good):
            obs[good], reward[good], terminated[good] = good_obs, good_reward, good_term
        obs[bad] = bad_obs
        reward[bad] = 0.0
        terminated[bad] = True
        return obs, reward, terminated

    def _step(self, actions, ids, obs, reward, terminated) -> None:
        task, sims = self.task, self.sims
        keeps_info = self.keeps_info
        if ids is None and not keeps_info and task._fused_step is not None:
            failed = task._fused_step(sims, actions, obs, reward, terminated)
            if failed is not None:
                if len(failed):
                    self._flags["physics_error"][failed] = True
                    terminated[failed] = True
                return
        before = task.before_step(Frame(sims, ids))
        if keeps_info:  # the flags are info's alone: a pool without it reads no clock nor counters
            time_before = sims.time.copy() if ids is None else sims.time[ids]
            warnings_before = sims.warning_snapshot()
        failed = task.apply_actions(sims, actions, ids)
        frame = Frame(sims, ids)
        task._get_obs(frame, obs)
        step_reward, step_terminated, extras = task._get_reward(frame, before, actions)
        reward[...] = step_reward
        terminated[...] = step_terminated
        sel = self._all if ids is None else ids
        if len(failed):
            self._flags["physics_error"][failed] = True
            terminated[np.searchsorted(sel, failed)] = True
        if not keeps_info:
            return
        # MuJoCo resets a diverging simulation's data (mj_checkPos/Vel/Acc), so its clock restarts;
        # its warning counters rise too, but only the first time (they stay at 1 until a reset)
        rose = sims.warnings_rose(warnings_before)
        # into the flags themselves when every simulation stepped (time_before is a copy, reusable)
        unstable = self._flags["physics_warning"] if ids is None else np.empty(len(ids), bool)
        np.less(np.subtract(frame.time, time_before, out=time_before), self._restarted_below, out=unstable)
        if rose is not None:
            unstable |= rose[sel]
        if ids is not None:
            self._flags["physics_warning"][ids] = unstable
        for key, value in extras.items():
            buf = self._extras.get(key)
            if buf is None:
                buf = self._extras[key] = np.zeros(self.num_envs, np.asarray(value).dtype)
            if ids is None:
                buf[...] = value
            else:
                buf[ids] = value

    @property
    def keeps_info(self) -> bool:
        """Whether the pool keeps what `info` reports (make_pool's info; the task holds it)."""
        return self.task.keep_info

    def share_idle_threads(self, idle: IdleThreads) -> bool:
        """Let the threads waiting in `idle` step this pool's simulations with it (see
        `IdleThreads`); False where its backend cannot use them."""
        return self.sims.share_idle_threads(idle)

    @property
    def step_info_keys(self) -> tuple[str, ...]:
        """The info keys that describe the last step (x_velocity, reward terms), not the state."""
        return tuple(self._extras)

    # ---- info -----------------------------------------------------------------------------------

    def info(self, ids: Any = None) -> dict[str, np.ndarray]:
        """Per-env extras: the task's (x_position, x_velocity, reward terms, ...) and the flags."""
        if not self.keeps_info:
            raise ValueError("this pool keeps no info: make it with info=True to read info()")
        ids = _as_ids(ids, self.num_envs)
        out = dict(self.task.info(Frame(self.sims, ids)))
        for key, buf in self._extras.items():
            out[key] = buf.copy() if ids is None else buf[ids]
        for key, flag in self._flags.items():
            out[key] = flag.copy() if ids is None else flag[ids]
        return out

    def close(self) -> None:
        if not self._closed:
            self.sims.close()
            self._closed = True

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Pool({self.task_id!r}, num_envs={self.num_envs}, threads={self.threads})"


class SplitPool:
    """A pool's API over consecutive parts, each a `Pool` of its own (its own task object and
    simulator), so that a step's parts can run on different threads.

    The evaluator's lanes on the batch path use it with one physics thread per part: the lane's
    thread steps its parts one after the other, and once another lane has finished its rollout and
    waits in the `IdleThreads` shared with it (`share_idle_threads`), that thread steps some of
    the parts instead of leaving its core idle. A batch on two native threads balanced the lanes
    too, but paid for the hand-off between its threads every step (docs/throughput.md, 2026-12-24).
    Which thread steps a part changes none of its numbers.

    Simulation k of the pool is simulation k - start of the part whose [start, stop) holds it; the
    arrays `step` and `reset` return are the split pool's own, filled from the parts'.
    """

    def __init__(self, parts: Sequence[Pool]):
        parts = tuple(parts)
        if not parts:
            raise ValueError("SplitPool needs at least one part")
        first = parts[0]
        for part in parts[1:]:
            if (part.task_id, part.obs_dim, part.act_dim, part.dt) != (
                first.task_id,
                first.obs_dim,
                first.act_dim,
                first.dt,
            ):
                raise ValueError("SplitPool: every part must be a pool of the same task and spaces")
        self.parts = parts
        self.task_id, self.obs_dim, self.act_dim, self.dt = first.task_id, first.obs_dim, first.act_dim, first.dt
        self.threads = max(part.threads for part in parts)
        edges = np.cumsum([0] + [part.num_envs for part in parts])
        self.bounds = tuple((int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:]))
        self._edges = edges
        self.num_envs = n = int(edges[-1])
        self._obs = np.zeros((n, self.obs_dim))
        self._reward = np.zeros(n)
        self._terminated = np.zeros(n, bool)
        self._idle: IdleThreads | None = None
        self._closed = False

    @property
    def keeps_info(self) -> bool:
        return self.parts[0].keeps_info

    def share_idle_threads(self, idle: IdleThreads) -> bool:
        self._idle = idle
        return True

    def _split(self, ids: np.ndarray) -> list[tuple[int, int, int]]:
        """(part, first, stop) positions in the sorted `ids` of each part's simulations."""
        cuts = np.searchsorted(ids, self._edges)
        return [(k, int(cuts[k]), int(cuts[k + 1])) for k in range(len(self.parts)) if cuts[k + 1] > cuts[k]]

    def reset(self, seeds: Any = None, ids: Any = None) -> np.ndarray:
        """`Pool.reset` of the simulations ids (None: all), part by part."""
        ids = _as_ids(ids, self.num_envs)
        n = self.num_envs if ids is None else len(ids)
        if seeds is not None and (np.isscalar(seeds) or np.ndim(seeds) != 1 or len(seeds) != n):
            raise ValueError(f"seeds must be a sequence of {n} ints (one per simulation reset), got {seeds!r}")
        obs = self._obs[:n]
        if ids is None:
            for (lo, hi), part in zip(self.bounds, self.parts):
                obs[lo:hi] = part.reset(None if seeds is None else seeds[lo:hi])
            return obs
        for k, a, b in self._split(ids):
            local = ids[a:b] - self.bounds[k][0]
            obs[a:b] = self.parts[k].reset(None if seeds is None else seeds[a:b], ids=local)
        return obs

    def step(self, actions: Any, ids: Any = None, out: np.ndarray | None = None):
        """`Pool.step` of the simulations ids (None: all): each part's in turn, or in the threads
        waiting in the shared `IdleThreads` too."""
        ids = _as_ids(ids, self.num_envs)
        n = self.num_envs if ids is None else len(ids)
        actions = np.asarray(actions)
        if actions.shape != (n, self.act_dim):
            raise ValueError(f"actions must have shape ({n}, {self.act_dim}), got {actions.shape}")
        obs = self._obs[:n] if out is None else out
        if obs.shape != (n, self.obs_dim):
            raise ValueError(f"out must have shape ({n}, {self.obs_dim}), got {obs.shape}")
        reward, terminated = self._reward[:n], self._terminated[:n]
        if ids is None:
            work = [(k, lo, hi, None) for k, (lo, hi) in enumerate(self.bounds)]
        else:
            work = [(k, a, b, ids[a:b] - self.bounds[k][0]) for k, a, b in self._split(ids)]

        def run_part(item) -> None:
            k, a, b, local = item
            # rows of C-contiguous arrays: the parts write their observations in place
            _, part_reward, part_terminated = self.parts[k].step(actions[a:b], local, out=obs[a:b])
            reward[a:b] = part_reward
            terminated[a:b] = part_terminated

        idle = self._idle
        if idle is not None and idle.waiting and len(work) > 1:
            idle.run(work[::-1], run_part)  # taken from the end: the caller starts with the first
        else:
            for item in work:
                run_part(item)
        return obs, reward, terminated

    def info(self, ids: Any = None) -> dict[str, np.ndarray]:
        """The parts' `info` of the simulations ids, joined."""
        ids = _as_ids(ids, self.num_envs)
        if ids is None:
            pieces = [part.info() for part in self.parts]
        else:
            pieces = [self.parts[k].info(ids[a:b] - self.bounds[k][0]) for k, a, b in self._split(ids)]
        if not pieces:
            return self.parts[0].info(np.zeros(0, np.intp))
        return {key: np.concatenate([piece[key] for piece in pieces]) for key in pieces[0]}

    def close(self) -> None:
        if not self._closed:
            for part in self.parts:
                part.close()
            self._closed = True

    def __enter__(self) -> SplitPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SplitPool({self.task_id!r}, num_envs={self.num_envs}, parts={len(self.parts)})"


def parts_of(pool) -> tuple[Pool, ...]:
    """The `Pool`s a pool steps: a `SplitPool`'s parts, or the pool itself."""
    return tuple(getattr(pool, "parts", (pool,)))


def make_pool(
    task_id: str, num_envs: int, threads: int | None = None, variants=None, info: bool = True, **task_kwargs: Any
) -> Pool:
    """A `Pool` of num_envs simulations of the registered task task_id (see the module docstring);
    variants: each simulation's variant index (`Task.build_models`), default 0..num_envs-1; info:
    False when `info()` will never be called (the task may skip what only it reads)."""
    return Pool(task_class(task_id)(**task_kwargs), num_envs, threads, variants, info)
