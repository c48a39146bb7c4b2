"""One rollout step, the same for training evaluation and deployment.

A `Rollout` drives the N simulations of one env pool with one batched policy of population N, one
control step at a time: normalize the observations with frozen statistics, forward pass (the
Hebbian update runs inside it, every tau steps), clip the actions, step the live simulations. After
a termination the episode mode decides what happens to that simulation:

    "stop"    it stops: nothing it does afterwards counts (its later actions are not simulated)
    "reset"   autoreset: its environment restarts (its generator continues), the network goes on,
              plastic weights included, and the rollout keeps summing (the authors' training)
    "ignore"  it keeps being stepped as if nothing happened (deployments only)

The evaluator's lanes (`engine.evaluate`) and the deployments (`engine.deploy`) both loop over
`Rollout.step` and `Rollout.end_episodes`; only what they do with each step differs (sum returns and
observation statistics, or record weights and info). Per step a rollout does a fixed handful of
calls on preallocated buffers: the normalization and the clips in compiled loops (`engine.compiled`),
bit for bit numpy's operations.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np

from . import compiled

__all__ = ["EPISODE_MODES", "TRAINING_EPISODE_MODES", "Rollout", "StepSettings"]


#: What follows a termination (see the module docstring).
EPISODE_MODES = ("stop", "reset", "ignore")
#: The modes a training run may use (task.episode): "ignore" would sum rewards of a fallen body.
TRAINING_EPISODE_MODES = ("stop", "reset")

#: `ndarray.any` without its Python frame (the same reduction)
_any = np.logical_or.reduce


@dataclass(frozen=True)
class StepSettings:
    """What every step of a rollout reads unchanged (the normalizer is frozen meanwhile)."""

    action_clip: float = 1.0
    """Actions are clipped to [-action_clip, action_clip]."""
    episode: str = "stop"
    """After a termination: one of EPISODE_MODES."""
    obs_mean: np.ndarray | None = None
    """Observation mean of the normalization; None: the policy sees raw observations."""
    obs_std: np.ndarray | None = None
    """Its divisor, sqrt(max(var, var_floor) + eps) (`RunningNorm.std`)."""
    obs_clip: float | None = None
    """Normalized observations are clipped to [-obs_clip, obs_clip]; None: not clipped."""

    @classmethod
    def frozen(cls, obs_norm, action_clip: float = 1.0, episode: str = "stop", obs_clip: float | None = None):
        """Settings from a `RunningNorm` (or None for raw observations), its statistics copied now."""
        if episode not in EPISODE_MODES:
            raise ValueError(f"episode must be one of {', '.join(EPISODE_MODES)}; got {episode!r}")
        if obs_norm is None:
            return cls(float(action_clip), episode)
        return cls(float(action_clip), episode, obs_norm.mean, obs_norm.std, obs_clip or None)


class Rollout:
    """The N simulations of `pool` driven by `policy` (population N), one control step at a time.

    `obs` holds each simulation's latest observation, `actions` the last actions sent (clipped, in
    the policy's dtype, as the control cost sees them), `alive` which simulations still count and
    `live` their ids (None while all do). Loop::

        rollout.start(env_seeds, settings)
        for t in range(steps):
            ids, reward, terminated = rollout.step()   # ids None: every simulation, in order
            ...                                        # use reward/terminated (views) now
            if rollout.end_episodes(terminated):
                break                                  # every simulation has stopped
    """

    def __init__(self, pool, policy):
        self.pool, self.policy = pool, policy
        self.n = pool.num_envs
        dtype = getattr(policy, "np_dtype", np.float64)
        self.obs = np.zeros((self.n, pool.obs_dim))
        self.policy_obs = np.zeros((self.n, pool.obs_dim), dtype)
        self.actions = np.zeros((self.n, pool.act_dim), dtype)
        self.alive = np.ones(self.n, bool)
        self.live: np.ndarray | None = None
        self.env_steps = 0
        self.settings = StepSettings()
        # the clip bounds in the buffers' dtypes, as numpy's clip takes a Python float bound
        self._obs_bounds = np.array([-np.inf, np.inf], dtype)
        self._action_bounds = np.array([-1.0, 1.0], dtype)
        # the kernels' policies write into a given buffer; a scripted policy may only return actions
        self._step_into = "out" in inspect.signature(policy.step).parameters

    def start(self, env_seeds, settings: StepSettings) -> np.ndarray:
        """Reset every simulation (one environment seed each) and the episode bookkeeping; returns
        `obs`. The policy's own start (genomes, initial weights) is the caller's."""
        self.settings = settings
        clip = np.inf if settings.obs_clip is None else settings.obs_clip
        self._obs_bounds[...] = (-clip, clip)
        self._action_bounds[...] = (-settings.action_clip, settings.action_clip)
        self.obs[...] = self.pool.reset(env_seeds)
        self.alive.fill(True)
        self.live = None
        self.env_steps = 0
        return self.obs

    def act(self) -> np.ndarray:
        """Normalize `obs`, run the policy on every row (stopped ones too: each row is computed
        alone) and clip; returns `actions`."""
        s, obs, policy_obs, actions = self.settings, self.obs, self.policy_obs, self.actions
        if s.obs_mean is not None:
            # RunningNorm.normalize with the frozen mean and std, and its clip: the same operations
            compiled.normalize_into(obs, s.obs_mean, s.obs_std, self._obs_bounds, policy_obs)
        else:
            np.copyto(policy_obs, obs, casting="same_kind")
        if self._step_into:
            self.policy.step(policy_obs, out=actions)
        else:
            actions[...] = self.policy.step(policy_obs)
        compiled.clip_in_place(actions, self._action_bounds)
        return actions

    def step(self) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """One control step: `act`, then the physics of the live simulations. Returns (ids, reward,
        terminated) of the simulations stepped (ids None: all of them, in order); reward and
        terminated are the pool's buffers, valid until its next call."""
        actions = self.act()
        live = self.live
        if live is None:
            _, reward, terminated = self.pool.step(actions, out=self.obs)
            self.env_steps += self.n
        else:
            obs, reward, terminated = self.pool.step(actions[live], live)
            self.obs[live] = obs
            self.env_steps += len(live)
        return live, reward, terminated

    def end_episodes(self, terminated: np.ndarray) -> bool:
        """Apply the episode mode to the simulations whose episode the last step ended (`terminated`
        as `step` returned it); True once no simulation is left to step."""
        if not _any(terminated):
            return False
        live = self.live
        ended = np.flatnonzero(terminated) if live is None else live[terminated]
        episode = self.settings.episode
        if episode == "reset":
            self.obs[ended] = self.pool.reset(None, ids=ended)  # each env's generator continues
        elif episode == "stop":
            self.alive[ended] = False
            self.live = np.flatnonzero(self.alive)
            return len(self.live) == 0
        return False
