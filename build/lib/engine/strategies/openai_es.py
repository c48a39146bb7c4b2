"""``openai-es``: Salimans et al. (2017) natural-evolution ES with Adam, as evosax's OpenES.

Each generation g (g = number of completed ``tell`` calls, starting at 0):

    sigma_g  = schedule(sigma_init, sigma_decay, sigma_limit, g)
    lr_g     = schedule(lrate_init, lrate_decay, lrate_limit, g)
    eps_i    ~ N(0, I) for i < P/2, eps_{i + P/2} = -eps_i          (antithetic pairs)
    x_i      = mean + sigma_g * eps_i
    f_i      = centred rank of fitness_i in [-0.5, 0.5] (best 0.5; non-finite lowest)
    grad     = sum_i f_i * eps_i / (P * sigma_g) - weight_decay * mean   (ascent direction)
    mean    += lr_g * Adam(grad)   (beta1 0.9, beta2 0.999, eps 1e-8, bias-corrected)

The schedule is an exponential decay with a floor:

    schedule(init, decay, limit, g) = max(limit, init * decay ** (max(0, g - transition_begin)
                                                                   / transition_steps))

so with the defaults (transition_steps 1, transition_begin 0) the value is multiplied by
``decay`` once per generation; transition_steps k spreads one factor of ``decay`` smoothly over
k generations, and transition_begin b holds the initial value for the first b generations.
``weight_decay`` is the L2 coefficient of the OpenAI reference code (gradient of -wd/2 |mean|^2
added to the ascent direction), 0 by default.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from engine.strategies.base import Hyperparameters, Strategy, StrategyState, centered_ranks, hyperparameter


def exponential_decay(
    init: float, decay: float, limit: float, step: int, transition_steps: float, transition_begin: int
) -> float:
    """``max(limit, init * decay ** (max(0, step - transition_begin) / transition_steps))``."""
    elapsed = max(0, step - transition_begin)
    return max(limit, init * decay ** (elapsed / transition_steps))


@dataclasses.dataclass(kw_only=True)
class OpenAIESState(StrategyState):
    adam_m: np.ndarray  # first-moment estimate of the ascent direction
    adam_v: np.ndarray  # second-moment estimate
    adam_step: int = 0  # Adam updates made (differs from generation if a generation was all non-finite)


@dataclasses.dataclass(frozen=True)
class OpenAIESParams(Hyperparameters):
    sigma_init: float = hyperparameter(0.2, 0.0, low_open=True)
    """Sampling standard deviation of the first generation."""
    sigma_decay: float = hyperparameter(0.995, 0.0, 1.0, low_open=True)
    """Its factor per generation (see the schedule)."""
    sigma_limit: float = hyperparameter(0.01, 0.0)
    """Its floor."""
    lrate_init: float = hyperparameter(0.1, 0.0, low_open=True)
    """Adam's step size in the first generation."""
    lrate_decay: float = hyperparameter(0.999, 0.0, 1.0, low_open=True)
    """Its factor per generation."""
    lrate_limit: float = hyperparameter(1e-3, 0.0)
    """Its floor."""
    transition_steps: int = hyperparameter(1, 1, integer=True)
    """Generations over which one factor of the decays is spread."""
    transition_begin: int = hyperparameter(0, 0, integer=True)
    """Generations before the decays begin."""
    beta1: float = hyperparameter(0.9, 0.0, 1.0, high_open=True)
    """Adam's first-moment decay."""
    beta2: float = hyperparameter(0.999, 0.0, 1.0, high_open=True)
    """Adam's second-moment decay."""
    adam_eps: float = hyperparameter(1e-8, 0.0, low_open=True)
    """Adam's epsilon."""
    weight_decay: float = hyperparameter(0.0, 0.0)
    """L2 coefficient on the mean (the OpenAI reference's), 0: none."""


class OpenAIES(Strategy):
    """OpenAI-ES: antithetic Gaussian sampling, centred ranks, Adam ascent, decaying sigma/lr."""

    name = "openai-es"
    Params = OpenAIESParams

    @classmethod
    def check_population(cls, population_size: int) -> None:
        if population_size % 2:
            raise ValueError(f"openai-es uses antithetic pairs: population_size must be even, got {population_size}")

    def _initial_state(self, mean: np.ndarray) -> OpenAIESState:
        return OpenAIESState(
            mean=mean,
            best_solution=mean.copy(),
            adam_m=np.zeros(self.num_dims),
            adam_v=np.zeros(self.num_dims),
        )

    def _scheduled(self, init: float, decay: float, limit: float) -> float:
        """A value of the exponential schedule (see the module docstring) at the current generation."""
        p = self.params
        return exponential_decay(init, decay, limit, self.state.generation, p.transition_steps, p.transition_begin)

    @property
    def sigma(self) -> float:
        """Sampling standard deviation of the current generation (same for every dimension)."""
        return self._scheduled(self.params.sigma_init, self.params.sigma_decay, self.params.sigma_limit)

    @property
    def learning_rate(self) -> float:
        """Adam step size of the current generation."""
        return self._scheduled(self.params.lrate_init, self.params.lrate_decay, self.params.lrate_limit)

    @property
    def sigma_mean(self) -> float:
        return self.sigma

    def _ask(self) -> np.ndarray:
        half = self.rng.standard_normal((self.population_size // 2, self.num_dims))
        noise = np.concatenate([half, -half], axis=0)
        return self.state.mean + self.sigma * noise

    def _tell(self, solutions: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> None:
        state, p = self.state, self.params
        sigma = self.sigma
        # Recover the noise from the told solutions, so a caller may clip or edit them.
        noise = (solutions - state.mean) / sigma
        ranks = centered_ranks(fitness)
        ascent = ranks @ noise / (self.population_size * sigma)
        if p.weight_decay:
            ascent = ascent - p.weight_decay * state.mean
        state.adam_step += 1
        step = state.adam_step
        state.adam_m = p.beta1 * state.adam_m + (1.0 - p.beta1) * ascent
        state.adam_v = p.beta2 * state.adam_v + (1.0 - p.beta2) * ascent**2
        m_hat = state.adam_m / (1.0 - p.beta1**step)
        v_hat = state.adam_v / (1.0 - p.beta2**step)
        state.mean = state.mean + self.learning_rate * m_hat / (np.sqrt(v_hat) + p.adam_eps)
