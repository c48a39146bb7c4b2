"""``cma-es``: CMA-ES (Hansen 2016 tutorial) with a separable mode (sep-CMA-ES, Ros & Hansen 2008).

Why not pycma: pycma keeps its state spread over many Python objects and draws from numpy's
*global* ``np.random`` (its option ``randn``). Its only checkpoint route is pickle, and any other
use of ``np.random`` in the process changes its trajectory. This compact implementation keeps
all of its state in a few arrays and its own Generator. It follows the tutorial's default
parameters (positive recombination weights only, no active update).

Modes: full covariance for ``num_dims <= diagonal_threshold`` (default 1000: a d x d matrix and
an eigendecomposition every few generations), otherwise the separable variant, which adapts only
the diagonal of C with learning rates scaled by (d + 2) / 3. ``diagonal=True``/``False`` forces
a mode.

Per generation (lambda = population_size, mu = lambda // 2, log weights w_1..w_mu, sum 1):

    y_i   = (x_i - m) / sigma,   y_w = sum_i w_i y_{i:lambda}   (best first)
    m    += sigma * y_w
    p_s   = (1 - c_s) p_s + sqrt(c_s (2 - c_s) mu_eff) C^(-1/2) y_w
    h_s   = |p_s| / sqrt(1 - (1 - c_s)^(2 (g + 1))) < (1.4 + 2 / (d + 1)) E|N(0, I)|
    p_c   = (1 - c_c) p_c + h_s sqrt(c_c (2 - c_c) mu_eff) y_w
    C     = (1 - c_1 - c_mu + (1 - h_s) c_1 c_c (2 - c_c)) C + c_1 p_c p_c^T
            + c_mu sum_i w_i y_{i:lambda} y_{i:lambda}^T              (only the diagonal if sep)
    sigma *= exp(c_s / d_s (|p_s| / E|N(0, I)| - 1))
"""

from __future__ import annotations

import dataclasses

import numpy as np

from engine.strategies.base import Hyperparameters, Strategy, StrategyState, hyperparameter

# Eigenvalues below this times the largest are raised to it, so C^(-1/2) stays finite.
_MIN_CONDITION_RATIO = 1e-14


@dataclasses.dataclass(kw_only=True)
class CMAESState(StrategyState):
    sigma: float
    path_sigma: np.ndarray  # p_s, conjugate evolution path (d,)
    path_cov: np.ndarray  # p_c, evolution path of C (d,)
    cov: np.ndarray  # C: (d, d) full, (d,) diagonal in separable mode
    eig_basis: np.ndarray  # B: (d, d) eigenvectors of C; (0, 0) in separable mode
    eig_sqrt: np.ndarray  # D: (d,) square roots of the eigenvalues (sqrt(diag C) if separable)
    eigen_generation: int = 0  # generation at which B and D were last computed


@dataclasses.dataclass(frozen=True)
class CMAESParams(Hyperparameters):
    sigma_init: float = hyperparameter(0.5, 0.0, low_open=True)
    """Initial global step size."""
    diagonal: bool | None = hyperparameter(None, choices=(True, False, None))
    """true: separable (diagonal) mode, false: full covariance, unset: by diagonal_threshold."""
    diagonal_threshold: int = hyperparameter(1000, 1, integer=True)
    """With diagonal = null, genomes with more dimensions than this use the separable mode."""


class CMAES(Strategy):
    """CMA-ES with full covariance for small genomes and sep-CMA-ES for large ones."""

    name = "cma-es"
    Params = CMAESParams

    def _configure(self) -> None:
        p = self.params
        self.diagonal = bool(self.num_dims > p.diagonal_threshold) if p.diagonal is None else p.diagonal
        self._set_parameters(self.num_dims, self.population_size)

    def _set_parameters(self, dims: int, lam: int) -> None:
        """Default strategy parameters of Hansen's tutorial (Table 1), sep scaling of Ros & Hansen."""
        mu = max(1, lam // 2)
        raw = np.log((lam + 1) / 2.0) - np.log(np.arange(1, mu + 1))
        self.weights = raw / raw.sum()
        self.mu_eff = 1.0 / np.sum(self.weights**2)
        mu_eff, n = self.mu_eff, float(dims)
        self.c_sigma = (mu_eff + 2.0) / (n + mu_eff + 5.0)
        self.d_sigma = 1.0 + 2.0 * max(0.0, np.sqrt((mu_eff - 1.0) / (n + 1.0)) - 1.0) + self.c_sigma
        self.c_c = (4.0 + mu_eff / n) / (n + 4.0 + 2.0 * mu_eff / n)
        c_1 = 2.0 / ((n + 1.3) ** 2 + mu_eff)
        c_mu = 2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((n + 2.0) ** 2 + mu_eff)
        if self.diagonal:
            # Only d parameters to learn instead of d^2/2: learn (d + 2) / 3 times faster.
            c_1 *= (n + 2.0) / 3.0
            c_mu *= (n + 2.0) / 3.0
        self.c_1 = min(c_1, 1.0)
        self.c_mu = min(c_mu, 1.0 - self.c_1)
        self.chi_n = np.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
        # Decompose C every few generations only: O(d^3) work amortised to about O(d^2) per sample.
        self.eigen_interval = max(1, int(lam / ((self.c_1 + self.c_mu) * n * 10.0)))

    def _initial_state(self, mean: np.ndarray) -> CMAESState:
        d = self.num_dims
        if self.diagonal:
            cov, basis = np.ones(d), np.zeros((0, 0))
        else:
            cov, basis = np.eye(d), np.eye(d)
        return CMAESState(
            mean=mean,
            best_solution=mean.copy(),
            sigma=self.params.sigma_init,
            path_sigma=np.zeros(d),
            path_cov=np.zeros(d),
            cov=cov,
            eig_basis=basis,
            eig_sqrt=np.ones(d),
        )

    @property
    def sigma(self) -> float:
        """Global step size."""
        return self.state.sigma

    @property
    def sigma_mean(self) -> float:
        """sigma times the mean per-coordinate standard deviation sqrt(diag C)."""
        diag = self.state.cov if self.diagonal else np.diag(self.state.cov)
        return float(self.state.sigma * np.mean(np.sqrt(diag)))

    def _ask(self) -> np.ndarray:
        state = self.state
        z = self.rng.standard_normal((self.population_size, self.num_dims))
        y = z * state.eig_sqrt
        if not self.diagonal:
            y = y @ state.eig_basis.T  # rows: B D z
        return state.mean + state.sigma * y

    def _whiten(self, vector: np.ndarray) -> np.ndarray:
        """C^(-1/2) vector, from the current (possibly slightly stale) decomposition."""
        state = self.state
        if self.diagonal:
            return vector / state.eig_sqrt
        return state.eig_basis @ ((state.eig_basis.T @ vector) / state.eig_sqrt)

    def _tell(self, solutions: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> None:
        state = self.state
        n = self.num_dims
        selected = (solutions[order[: len(self.weights)]] - state.mean) / state.sigma
        y_w = self.weights @ selected
        state.mean = state.mean + state.sigma * y_w

        state.path_sigma = (1.0 - self.c_sigma) * state.path_sigma + np.sqrt(
            self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff
        ) * self._whiten(y_w)
        norm_ps = float(np.linalg.norm(state.path_sigma))
        generations = state.generation + 1
        h_sigma = (
            norm_ps / np.sqrt(1.0 - (1.0 - self.c_sigma) ** (2 * generations)) < (1.4 + 2.0 / (n + 1.0)) * self.chi_n
        )
        state.path_cov = (1.0 - self.c_c) * state.path_cov + float(h_sigma) * np.sqrt(
            self.c_c * (2.0 - self.c_c) * self.mu_eff
        ) * y_w

        # Without h_sigma the rank-one term loses variance; this compensates (tutorial eq. 47).
        decay = 1.0 - self.c_1 - self.c_mu + (0.0 if h_sigma else self.c_1 * self.c_c * (2.0 - self.c_c))
        if self.diagonal:
            rank_mu = self.weights @ (selected**2)
            state.cov = decay * state.cov + self.c_1 * state.path_cov**2 + self.c_mu * rank_mu
        else:
            rank_mu = (selected * self.weights[:, None]).T @ selected
            state.cov = decay * state.cov + self.c_1 * np.outer(state.path_cov, state.path_cov) + self.c_mu * rank_mu

        state.sigma = float(state.sigma * np.exp((self.c_sigma / self.d_sigma) * (norm_ps / self.chi_n - 1.0)))
        self._update_decomposition(generations)

    def _update_decomposition(self, generations: int) -> None:
        state = self.state
        if self.diagonal:
            state.cov = np.maximum(state.cov, _MIN_CONDITION_RATIO * state.cov.max())
            state.eig_sqrt = np.sqrt(state.cov)
            return
        if generations - state.eigen_generation < self.eigen_interval:
            return
        state.eigen_generation = generations
        # Symmetrize: the rank updates are symmetric in exact arithmetic, not in floating point.
        state.cov = np.triu(state.cov) + np.triu(state.cov, 1).T
        eigenvalues, basis = np.linalg.eigh(state.cov)
        eigenvalues = np.maximum(eigenvalues, _MIN_CONDITION_RATIO * max(eigenvalues.max(), 0.0) + 1e-300)
        state.eig_sqrt = np.sqrt(eigenvalues)
        state.eig_basis = basis
