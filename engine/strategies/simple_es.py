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

from engine.strategies.base import Strategy, StrategyState, check_hyperparameter


@dataclasses.dataclass(kw_only=True)
class SimpleESState(StrategyState):
    sigma: np.ndarray  # (num_dims,) per-dimension standard deviation


class SimpleES(Strategy):
    """The paper's adaptive ES: truncation selection, equal weights, per-dimension sigma."""

    name = "simple-es"

    def __init__(
        self,
        num_dims: int,
        population_size: int,
        seed: int,
        init_mean: np.ndarray | None = None,
        *,
        sigma_init: float = 0.5,
        elite_ratio: float = 0.1,
        c_mu: float = 1.0,
        c_sigma: float = 0.1,
    ) -> None:
        self.sigma_init = check_hyperparameter(self.name, "sigma_init", sigma_init, 0.0, low_open=True)
        self.elite_ratio = check_hyperparameter(self.name, "elite_ratio", elite_ratio, 0.0, 1.0, low_open=True)
        self.c_mu = check_hyperparameter(self.name, "c_mu", c_mu, 0.0, 1.0, low_open=True)
        self.c_sigma = check_hyperparameter(self.name, "c_sigma", c_sigma, 0.0, 1.0)
        super().__init__(
            num_dims,
            population_size,
            seed,
            init_mean,
            sigma_init=self.sigma_init,
            elite_ratio=self.elite_ratio,
            c_mu=self.c_mu,
            c_sigma=self.c_sigma,
        )
        # floor, not round: 10 % of 128 selects 12, as evosax does.
        self.num_elite = max(1, int(self.elite_ratio * self.population_size))

    def _initial_state(self, mean: np.ndarray) -> SimpleESState:
        return SimpleESState(
            mean=mean,
            best_solution=mean.copy(),
            sigma=np.full(self.num_dims, self.sigma_init),
        )

    def _ask(self) -> np.ndarray:
        noise = self.rng.standard_normal((self.population_size, self.num_dims))
        return self.state.mean + self.state.sigma * noise

    def _tell(self, solutions: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> None:
        elite = solutions[order[: self.num_elite]]
        state = self.state
        new_mean = state.mean + self.c_mu * (elite.mean(axis=0) - state.mean)
        elite_spread = np.sqrt(np.mean((elite - new_mean) ** 2, axis=0))
        state.sigma = (1.0 - self.c_sigma) * state.sigma + self.c_sigma * elite_spread
        state.mean = new_mean

    @property
    def sigma_mean(self) -> float:
        return float(np.mean(self.state.sigma))
