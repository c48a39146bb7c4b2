"""Gymnasium's APIs over a pool: `VectorEnv` (NEXT_STEP autoreset, TimeLimit truncation) and
`SingleEnv` (a `gymnasium.Env`, N = 1), thin layers that give the pool's numbers."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .pool import Pool, make_pool
from .task import task_class

__all__ = ["SingleEnv", "VectorEnv", "attach_vector_entry_points", "make_vec", "register_gymnasium", "vector_env"]


class VectorEnv(gymnasium.vector.VectorEnv):
    """Gymnasium's vector API over a pool: NEXT_STEP autoreset and TimeLimit truncation.

    Equal, bit for bit, to `gymnasium.make_vec(id, num_envs, vectorization_mode="sync")`: with
    `reset(seed=s)` env i is seeded s + i; an env whose episode ended is reset (continuing its
    generator) at the next step(), which returns its first observation with reward 0.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, pool: Pool, max_episode_steps: int | None = None):
        self.pool = pool
        self.num_envs = pool.num_envs
        self.max_episode_steps = int(max_episode_steps or pool.task.max_episode_steps)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (pool.obs_dim,), np.float64)
        self.single_action_space = spaces.Box(pool.action_low, pool.action_high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = dict(self.metadata)
        self._observations = np.zeros((self.num_envs, pool.obs_dim))  # each env's latest
        self._elapsed = np.zeros(self.num_envs, np.int64)
        self._autoreset = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed as a list must have num_envs={n} entries, got {len(seeds)}")
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != bool or mask.shape != (n,) or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a boolean array of shape ({n},) with a True entry")
            ids = np.flatnonzero(mask)
            self._observations[ids] = self.pool.reset([seeds[i] for i in ids], ids)
        else:
            ids = np.arange(n)
            self._observations[...] = self.pool.reset(seeds)
        self._elapsed[ids] = 0
        self._autoreset[ids] = False
        infos = self._infos(ids, stepped=False)
        return self._observations.copy(), infos

    def step(self, actions):
        pool = self.pool
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, pool.act_dim):
            raise ValueError(f"actions must have shape ({self.num_envs}, {pool.act_dim}), got {actions.shape}")
        rewards = np.zeros(self.num_envs)
        terminations = np.zeros(self.num_envs, bool)
        truncations = np.zeros(self.num_envs, bool)
        observations = self._observations
        resets = np.flatnonzero(self._autoreset)
        if len(resets) == 0:
            obs, reward, terminated = pool.step(actions)
            observations[...] = obs
            rewards[...] = reward
            terminations[...] = terminated
            stepped = np.arange(self.num_envs)
        else:
            stepped = np.flatnonzero(~self._autoreset)
            if len(stepped):
                obs, reward, terminated = pool.step(actions[stepped], stepped)
                observations[stepped] = obs
                rewards[stepped] = reward
                terminations[stepped] = terminated
            observations[resets] = pool.reset(None, resets)
            self._elapsed[resets] = 0
        self._elapsed[stepped] += 1
        truncations[stepped] = self._elapsed[stepped] >= self.max_episode_steps
        self._autoreset = terminations | truncations
        infos = self._infos(stepped, stepped=True)
        if len(resets):
            infos = self._merge(infos, self._infos(resets, stepped=False))
        return observations.copy(), rewards, terminations, truncations, infos

    def _infos(self, ids: np.ndarray, stepped: bool) -> dict[str, np.ndarray]:
        """Gymnasium's vector info layout: key -> (N,) values and '_key' -> (N,) mask."""
        if len(ids) == 0:
            return {}
        info = self.pool.info(ids)
        if not stepped:
            step_keys = self.pool.step_info_keys
            info = {k: v for k, v in info.items() if k not in step_keys}
        out: dict[str, np.ndarray] = {}
        for key, value in info.items():
            full = np.zeros((self.num_envs, *value.shape[1:]), value.dtype)
            full[ids] = value
            mask = np.zeros(self.num_envs, bool)
            mask[ids] = True
            out[key], out["_" + key] = full, mask
        return out

    @staticmethod
    def _merge(a: dict, b: dict) -> dict:
        for key, value in b.items():
            if key.startswith("_"):
                continue
            mask = b["_" + key]
            if key in a:
                a[key][mask] = value[mask]
                a["_" + key] |= mask
            else:
                a[key], a["_" + key] = value, mask
        return a

    def close_extras(self, **kwargs: Any) -> None:
        self.pool.close()

    def __repr__(self) -> str:
        return f"VectorEnv({self.pool.task_id}, num_envs={self.num_envs})"


def make_vec(
    task_id: str,
    num_envs: int,
    threads: int | None = None,
    max_episode_steps: int | None = None,
    **task_kwargs: Any,
) -> VectorEnv:
    """A Gymnasium VectorEnv of num_envs simulations of task_id (TimeLimit: the task's, 1000)."""
    return VectorEnv(make_pool(task_id, num_envs, threads, **task_kwargs), max_episode_steps)


def vector_env(num_envs: int, task_id: str, max_episode_steps: int | None = None, **task_kwargs: Any) -> VectorEnv:
    """The `vector_entry_point` of the registered tasks: `gymnasium.make_vec(id, n,
    vectorization_mode="vector_entry_point")` builds our batched `VectorEnv`."""
    task_kwargs.pop("render_mode", None)  # the batched env draws nothing
    return make_vec(task_id, num_envs, max_episode_steps=max_episode_steps, **task_kwargs)


class SingleEnv(gymnasium.Env):
    """A `gymnasium.Env` over one simulation of a task, for `gymnasium.register`.

    `gymnasium.register("han/X-v0", entry_point=SingleEnv, kwargs={"task_id": "han/X-v0"},
    max_episode_steps=1000)` makes `gymnasium.make("han/X-v0", **task_kwargs)` work; TimeLimit comes
    from the registration, as for Gymnasium's own envs. `render_mode="rgb_array"` draws frames with
    MuJoCo's offscreen renderer (EGL or OSMesa, as MUJOCO_GL says), so `RecordVideo` works.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self, task_id: str, render_mode: str | None = None, width: int = 480, height: int = 320, **task_kwargs: Any
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'; got {render_mode!r}")
        self.pool = make_pool(task_id, 1, threads=1, **task_kwargs)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.pool.obs_dim,), np.float64)
        self.action_space = spaces.Box(self.pool.action_low, self.pool.action_high, dtype=np.float32)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.pool.dt))}
        self._frame_size = (int(width), int(height))
        self._renderer = None

    def render(self):
        """The current frame as an (height, width, 3) uint8 array (render_mode "rgb_array")."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from .rendering import FrameRenderer

            self._renderer = FrameRenderer(self.pool.models[0], *self._frame_size)
        sims = self.pool.sims
        return self._renderer.frame(sims.qpos[0], sims.qvel[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.pool.reset([seed]).copy()
        info = self.pool.info()
        extras = self.pool.step_info_keys
        return obs[0], {k: v[0] for k, v in info.items() if k not in extras}

    def step(self, action):
        action = np.asarray(action)
        if action.shape != (self.pool.act_dim,):
            raise ValueError(f"action must have shape ({self.pool.act_dim},), got {action.shape}")
        obs, reward, terminated = self.pool.step(action[None])
        info = {k: v[0] for k, v in self.pool.info().items()}
        return obs[0].copy(), float(reward[0]), bool(terminated[0]), False, info

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.pool.close()


def register_gymnasium(task_id: str, max_episode_steps: int | None = None) -> None:
    """Register a task with Gymnasium under its task_id, through `SingleEnv`."""
    cls = task_class(task_id)
    if task_id not in gymnasium.registry:
        gymnasium.register(
            id=task_id,
            entry_point=SingleEnv,
            vector_entry_point=vector_env,
            kwargs={"task_id": task_id},
            max_episode_steps=max_episode_steps or cls.max_episode_steps,
        )


def attach_vector_entry_points(task_ids) -> None:
    """Give Gymnasium's own registrations of the v5 tasks we implement our batched VectorEnv as their
    `vector_entry_point` (bit-identical to its sync vectorization); their single envs stay Gymnasium's."""
    for task_id in task_ids:
        spec = gymnasium.registry.get(task_id)
        if spec is not None and spec.vector_entry_point is None:
            spec.vector_entry_point = functools.partial(vector_env, task_id=task_id)
