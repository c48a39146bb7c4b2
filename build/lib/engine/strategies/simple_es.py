"""``simple-es``: the paper's adaptive ES (as evosax's SimpleES), per-dimension step sizes.

Each generation:

    x_i      = mean + sigma * N(0, I)                               (sigma per dimension)
    elite    = the n_elite best x_i, n_elite = max(1, floor(elite_ratio * population_size))
    mean'    = mean + c_mu * (average(elite) - mean)                (equal weights)
    sigma'   = (1 - c_sigma) * sigma + c_sigma * sqrt(average((elite - mean')^2))   (per dim)

Defaults follow the paper: sigma_init 0.5, elite_ratio 0.1, c_mu 1.0, c_sigma 0.1. The initial
mean defaults to zeros; the paper draws Hebbian coefficients U(-1, 1) and the engine passes that
draw as ``init_mean``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from engine.strategies.base import Hyperparameters, Strategy, StrategyState, hyperparameter


@dataclasses.dataclass(kw_only=True)
class SimpleESState(StrategyState):
    sigma: np.ndarray  # (num_dims,) per-dimension standard deviation


@dataclasses.dataclass(frozen=True)
class SimpleESParams(Hyperparameters):
    sigma_init: float = hyperparameter(0.5, 0.0, low_open=True)
    """Initial standard deviation of every dimension."""
    elite_ratio: float = hyperparameter(0.1, 0.0, 1.0, low_open=True)
    """Fraction of the population that is averaged into the new mean (floor, at least one)."""
    c_mu: float = hyperparameter(1.0, 0.0, 1.0, low_open=True)
    """Step of the mean towards the elite average."""
    c_sigma: float = hyperparameter(0.1, 0.0, 1.0)
    """Step of each dimension's sigma towards the elite's spread."""


class SimpleES(Strategy):
    """The paper's adaptive ES: truncation selection, equal weights, per-dimension sigma."""

    name = "simple-es"
    Params = SimpleESParams

    def _configure(self) -> None:
        # floor, not round: 10 % of 128 selects 12, as evosax does.
        self.num_elite = max(1, int(self.params.elite_ratio * self.population_size))

    def _initial_state(self, mean: np.ndarray) -> SimpleESState:
        return SimpleESState(
            mean=mean,
            best_solution=mean.copy(),
            sigma=np.full(self.num_dims, self.params.sigma_init),
        )

    def _ask(self) -> np.ndarray:
        noise = self.rng.standard_normal((self.population_size, self.num_dims))
        return self.state.mean + self.state.sigma * noise

    def _tell(self, solutions: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> None:
        elite = solutions[order[: self.num_elite]]
        state = self.state
        new_mean = state.mean + self.params.c_mu * (elite.mean(axis=0) - state.mean)
        elite_spread = np.sqrt(np.mean((elite - new_mean) ** 2, axis=0))
        c_sigma = self.params.c_sigma
        state.sigma = (1.0 - c_sigma) * state.sigma + c_sigma * elite_spread
        state.mean = new_mean

    @property
    def sigma_mean(self) -> float:
        return float(np.mean(self.state.sigma))
