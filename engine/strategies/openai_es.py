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

from engine.strategies.base import Strategy, StrategyState, centered_ranks, check_hyperparameter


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


class OpenAIES(Strategy):
    """OpenAI-ES: antithetic Gaussian sampling, centred ranks, Adam ascent, decaying sigma/lr."""

    name = "openai-es"

    def __init__(
        self,
        num_dims: int,
        population_size: int,
        seed: int,
        init_mean: np.ndarray | None = None,
        *,
        sigma_init: float = 0.2,
        sigma_decay: float = 0.995,
        sigma_limit: float = 0.01,
        lrate_init: float = 0.1,
        lrate_decay: float = 0.999,
        lrate_limit: float = 1e-3,
        transition_steps: int = 1,
        transition_begin: int = 0,
        beta1: float = 0.9,
        beta2: float = 0.999,
        adam_eps: float = 1e-8,
        weight_decay: float = 0.0,
    ) -> None:
        if isinstance(population_size, (int, np.integer)) and population_size % 2:
            raise ValueError(f"openai-es uses antithetic pairs: population_size must be even, got {population_size}")
        check = lambda key, value, *args, **kw: check_hyperparameter(self.name, key, value, *args, **kw)  # noqa: E731
        self.sigma_init = check("sigma_init", sigma_init, 0.0, low_open=True)
        self.sigma_decay = check("sigma_decay", sigma_decay, 0.0, 1.0, low_open=True)
        self.sigma_limit = check("sigma_limit", sigma_limit, 0.0)
        self.lrate_init = check("lrate_init", lrate_init, 0.0, low_open=True)
        self.lrate_decay = check("lrate_decay", lrate_decay, 0.0, 1.0, low_open=True)
        self.lrate_limit = check("lrate_limit", lrate_limit, 0.0)
        self.transition_steps = check("transition_steps", transition_steps, 1, integer=True)
        self.transition_begin = check("transition_begin", transition_begin, 0, integer=True)
        self.beta1 = check("beta1", beta1, 0.0, 1.0, high_open=True)
        self.beta2 = check("beta2", beta2, 0.0, 1.0, high_open=True)
        self.adam_eps = check("adam_eps", adam_eps, 0.0, low_open=True)
        self.weight_decay = check("weight_decay", weight_decay, 0.0)
        super().__init__(
            num_dims,
            population_size,
            seed,
            init_mean,
            sigma_init=self.sigma_init,
            sigma_decay=self.sigma_decay,
            sigma_limit=self.sigma_limit,
            lrate_init=self.lrate_init,
            lrate_decay=self.lrate_decay,
            lrate_limit=self.lrate_limit,
            transition_steps=self.transition_steps,
            transition_begin=self.transition_begin,
            beta1=self.beta1,
            beta2=self.beta2,
            adam_eps=self.adam_eps,
            weight_decay=self.weight_decay,
        )

    def _initial_state(self, mean: np.ndarray) -> OpenAIESState:
        return OpenAIESState(
            mean=mean,
            best_solution=mean.copy(),
            adam_m=np.zeros(self.num_dims),
            adam_v=np.zeros(self.num_dims),
        )

    @property
    def sigma(self) -> float:
        """Sampling standard deviation of the current generation (same for every dimension)."""
        return exponential_decay(
            self.sigma_init,
            self.sigma_decay,
            self.sigma_limit,
            self.state.generation,
            self.transition_steps,
            self.transition_begin,
        )

    @property
    def learning_rate(self) -> float:
        """Adam step size of the current generation."""
        return exponential_decay(
            self.lrate_init,
            self.lrate_decay,
            self.lrate_limit,
            self.state.generation,
            self.transition_steps,
            self.transition_begin,
        )

    @property
    def sigma_mean(self) -> float:
        return self.sigma

    def _ask(self) -> np.ndarray:
        half = self.rng.standard_normal((self.population_size // 2, self.num_dims))
        noise = np.concatenate([half, -half], axis=0)
        return self.state.mean + self.sigma * noise

    def _tell(self, solutions: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> None:
        state = self.state
        sigma = self.sigma
        # Recover the noise from the told solutions, so a caller may clip or edit them.
        noise = (solutions - state.mean) / sigma
        ranks = centered_ranks(fitness)
        ascent = ranks @ noise / (self.population_size * sigma)
        if self.weight_decay:
            ascent = ascent - self.weight_decay * state.mean
        state.adam_step += 1
        step = state.adam_step
        state.adam_m = self.beta1 * state.adam_m + (1.0 - self.beta1) * ascent
        state.adam_v = self.beta2 * state.adam_v + (1.0 - self.beta2) * ascent**2
        m_hat = state.adam_m / (1.0 - self.beta1**step)
        v_hat = state.adam_v / (1.0 - self.beta2**step)
        state.mean = state.mean + self.learning_rate * m_hat / (np.sqrt(v_hat) + self.adam_eps)
