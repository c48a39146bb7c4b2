"""What a deployment recorded (`engine.deploy.deploy` returns one): N rollouts of T steps."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Trajectory"]


@dataclass
class Trajectory:
    """What one deployment recorded; N rollouts of T steps. See the module docstring."""

    task_id: str
    task_kwargs: dict
    dt: float
    seeds: np.ndarray
    """(N,) environment seeds."""
    rewards: np.ndarray
    """(N, T) float64 step rewards; 0 after the first termination in episode mode "stop"."""
    terminated: np.ndarray
    """(N, T) bool: that step ended an episode."""
    alive: np.ndarray
    """(N, T) bool: the step was simulated and counts (False after a termination in mode "stop")."""
    actions: np.ndarray | None = None
    """(N, T, act_dim) float32 clipped actions; NaN where not alive."""
    weights: np.ndarray | None = None
    """(N, T + 1, num_weights) float32 flattened weights; NaN after a rollout stopped."""
    layer_shapes: tuple = ()
    """((out, in), ...) of the network's layers, to split `weights`."""
    info: dict = field(default_factory=dict)
    """key -> (N, T) per-step task info (x_position, x_velocity, pendulum_contact, ...)."""
    final_info: dict = field(default_factory=dict)
    """key -> (N,) task info after the last step (e.g. Go1's episode_mean_air_time)."""
    qpos: np.ndarray | None = None
    """(N, T + 1, nq) float64 joint positions (for rendering)."""
    nonfinite: np.ndarray | None = None
    """(N,) bool: the network's weights or actions turned NaN/inf."""
    weight_seeds: np.ndarray | None = None
    update_every: int | None = None
    freeze_at: int | None = None
    switch_steps: tuple = ()
    push_step: int | None = None

    @property
    def num_rollouts(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def steps(self) -> int:
        return int(self.rewards.shape[1])

    @property
    def step_times(self) -> np.ndarray:
        """(T,) time at the end of each step, s (reward t is earned over ((t) dt, (t + 1) dt])."""
        return (np.arange(self.steps) + 1) * self.dt

    @property
    def weight_times(self) -> np.ndarray:
        """(T + 1,) time of each weight snapshot, s."""
        return np.arange(self.steps + 1) * self.dt

    @property
    def lengths(self) -> np.ndarray:
        """(N,) steps each rollout was alive for."""
        return self.alive.sum(axis=1)

    def returns(self) -> np.ndarray:
        """(N,) summed rewards."""
        return self.rewards.sum(axis=1)

    def rollout_weights(self, i: int) -> np.ndarray:
        """(L + 1, num_weights) weights of rollout i while it was alive (L = its length)."""
        if self.weights is None:
            raise ValueError("this deployment did not record weights")
        return self.weights[i, : int(self.lengths[i]) + 1]
