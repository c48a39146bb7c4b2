"""Shared base for evolution strategies (evosax-style ask/tell, state as plain data).

Conventions for every strategy:

- Fitness is MAXIMIZED. Higher is better everywhere; a strategy wrapping a minimizer negates.
- Non-finite fitness (NaN, +inf, -inf: a diverged controller) ranks LAST, never crashes and
  never enters an update as a number. Ties keep population order (stable sort), so runs are
  deterministic. If a whole generation is non-finite the distribution is left unchanged and
  only the generation counter advances (the next ``ask`` draws fresh samples).
- ``ask()`` returns a ``(population_size, num_dims)`` float64 array; ``tell(solutions, fitness)``
  takes those (possibly modified, e.g. clipped) rows and their fitness. The asked population is
  not part of the state: checkpoint after ``tell``.
- All randomness comes from one ``numpy.random.Generator`` (PCG64) seeded by ``seed``.
- ``state_dict()`` holds only numpy arrays, ints, floats, strings (and the nested RNG dict), so
  ``engine.checkpoint`` can store it as .npz + JSON without pickle; ``load_state_dict`` of it
  continues bit-identically.

A subclass defines ``name``; ``Params``, a frozen `Hyperparameters` dataclass of its
hyperparameters (defaults and allowed ranges, a line of doc each); ``_initial_state`` returning its
state dataclass (a subclass of ``StrategyState``); ``_ask``; ``_tell``; ``sigma_mean``; and, if it
needs them, ``_configure`` (constants derived from ``self.params``) and ``check_population``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from engine.checkpoint import rng_from_state, rng_state

__all__ = ["Strategy", "StrategyState", "fitness_order", "centered_ranks"]


@dataclasses.dataclass(kw_only=True)
class StrategyState:
    """Fields common to every strategy. Only numpy float64 arrays, ints and floats."""

    mean: np.ndarray
    generation: int = 0
    best_solution: np.ndarray
    best_fitness: float = -np.inf


def sanitize_fitness(fitness: np.ndarray) -> np.ndarray:
    """Copy of ``fitness`` as float64 with every non-finite value replaced by -inf (worst)."""
    fitness = np.array(fitness, dtype=np.float64)
    fitness[~np.isfinite(fitness)] = -np.inf
    return fitness


def fitness_order(fitness: np.ndarray) -> np.ndarray:
    """Indices from best to worst (maximization); non-finite last; ties keep index order."""
    fitness = sanitize_fitness(fitness)
    return np.argsort(-fitness, kind="stable")


def centered_ranks(fitness: np.ndarray) -> np.ndarray:
    """Ranks mapped linearly onto [-0.5, 0.5]: best gets 0.5, worst -0.5 (non-finite lowest)."""
    count = len(fitness)
    if count == 1:
        return np.zeros(1)
    order = fitness_order(fitness)  # best first
    ranks = np.empty(count, dtype=np.float64)
    ranks[order] = np.arange(count - 1, -1, -1, dtype=np.float64)  # best -> count-1
    return ranks / (count - 1) - 0.5


def hyperparameter(
    default: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
    choices: tuple | None = None,
) -> Any:
    """A field of a strategy's `Hyperparameters` with its allowed values: a number in the range from
    low to high (open ends with low_open/high_open; integer: whole numbers), or one of `choices`."""
    bounds = dict(low=low, high=high, low_open=low_open, high_open=high_open, integer=integer, choices=choices)
    return dataclasses.field(default=default, metadata={"bounds": bounds})


@dataclasses.dataclass(frozen=True)
class Hyperparameters:
    """Base of a strategy's hyperparameters: a frozen dataclass, one `hyperparameter` field each,
    with a line of doc per field. `create` is the one place they are validated: by `make`, by the
    strategy's constructor and by the run config (the keys of strategy.params are its fields)."""

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def create(cls, strategy: str, values: Mapping[str, Any]) -> Hyperparameters:
        """Validated hyperparameters from `values` (missing ones take their defaults)."""
        names = cls.names()
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(
                f"strategy: unknown hyperparameter(s) {', '.join(unknown)} for {strategy!r}; "
                f"allowed: {', '.join(names) or '(none)'}"
            )
        checked = {}
        for field in dataclasses.fields(cls):
            value = values.get(field.name, field.default)
            bounds = field.metadata.get("bounds")
            if bounds is None:
                checked[field.name] = value
            elif bounds["choices"] is not None:
                value = value.item() if isinstance(value, np.generic) else value
                # by type too: 1 == True in Python, but 1 is no answer to a yes/no question
                if not any(type(value) is type(choice) and value == choice for choice in bounds["choices"]):
                    allowed = ", ".join("unset" if c is None else str(c).lower() for c in bounds["choices"])
                    raise ValueError(f"{strategy} hyperparameter {field.name} must be one of {allowed}, got {value!r}")
                checked[field.name] = value
            else:
                numeric = {k: v for k, v in bounds.items() if k != "choices"}
                checked[field.name] = check_hyperparameter(strategy, field.name, value, **numeric)
        return cls(**checked)


class Strategy:
    """Base class: ask/tell evolution strategy with plain-data, checkpointable state.

    Fitness is maximized. Construct with ``Strategy(num_dims, population_size, seed,
    init_mean=None, **hyperparameters)``; ``init_mean=None`` means zeros (the engine passes
    its own draw, e.g. U(-1, 1) Hebbian coefficients as in the paper). The hyperparameters are the
    fields of the class's ``Params`` (a `Hyperparameters` dataclass), validated once and kept as
    ``self.params``. (A strategy without a ``Params`` of its own may instead take keyword
    arguments in its ``__init__`` and pass them on; they are then not validated here.)
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type[Hyperparameters]] = Hyperparameters

    @classmethod
    def check_population(cls, population_size: int) -> None:
        """Raise ValueError if the strategy cannot use this population size (e.g. odd for antithetic
        sampling); the base accepts every size >= 2."""

    @classmethod
    def declares_params(cls) -> bool:
        """Whether the class validates its hyperparameters through a `Params` of its own."""
        return cls.Params is not Hyperparameters

    def __init__(
        self,
        num_dims: int,
        population_size: int,
        seed: int,
        init_mean: np.ndarray | None = None,
        **hyperparameters: Any,
    ) -> None:
        if isinstance(num_dims, bool) or not isinstance(num_dims, (int, np.integer)) or num_dims < 1:
            raise ValueError(f"num_dims must be an integer >= 1, got {num_dims!r}")
        if (
            isinstance(population_size, bool)
            or not isinstance(population_size, (int, np.integer))
            or population_size < 2
        ):
            raise ValueError(f"population_size must be an integer >= 2, got {population_size!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.num_dims = int(num_dims)
        self.population_size = int(population_size)
        self.seed = int(seed)
        self.check_population(self.population_size)
        if self.declares_params():
            self.params = self.Params.create(self.name, hyperparameters)
            self.hyperparameters: dict[str, Any] = dataclasses.asdict(self.params)
        else:
            self.hyperparameters = dict(hyperparameters)
        if init_mean is None:
            mean = np.zeros(self.num_dims)
        else:
            mean = np.array(init_mean, dtype=np.float64).reshape(-1)
            if mean.shape != (self.num_dims,):
                raise ValueError(f"init_mean must have {self.num_dims} entries, got shape {np.shape(init_mean)}")
            if not np.all(np.isfinite(mean)):
                raise ValueError("init_mean must be finite")
        self.rng = np.random.default_rng(self.seed)
        self._configure()
        self.state = self._initial_state(mean)

    # ------------------------------------------------------------------ subclass hooks
    def _configure(self) -> None:
        """Derive constants from ``self.params`` (and the sizes), before the initial state is made."""

    def _initial_state(self, mean: np.ndarray) -> StrategyState:
        raise NotImplementedError

    def _ask(self) -> np.ndarray:
        raise NotImplementedError

    def _tell(self, solutions: np.ndarray, fitness: np.ndarray, order: np.ndarray) -> None:
        """Update ``self.state`` in place. ``fitness`` is sanitized (non-finite -> -inf) and at
        least one entry is finite; ``order`` lists indices best first. Do not touch
        ``generation`` or the best-so-far fields: the base handles them."""
        raise NotImplementedError

    # ------------------------------------------------------------------ public API
    def ask(self) -> np.ndarray:
        """Sample a population: ``(population_size, num_dims)`` float64."""
        solutions = np.asarray(self._ask(), dtype=np.float64)
        assert solutions.shape == (self.population_size, self.num_dims)
        return solutions

    def tell(self, solutions: np.ndarray, fitness: np.ndarray) -> None:
        """Update the search distribution from evaluated ``solutions`` (higher fitness is better)."""
        solutions = np.asarray(solutions, dtype=np.float64)
        fitness = np.asarray(fitness, dtype=np.float64).reshape(-1)
        if solutions.shape != (self.population_size, self.num_dims):
            raise ValueError(
                f"solutions must have shape ({self.population_size}, {self.num_dims}), got {solutions.shape}"
            )
        if fitness.shape != (self.population_size,):
            raise ValueError(f"fitness must have {self.population_size} entries, got {fitness.shape[0]}")
        fitness = sanitize_fitness(fitness)
        order = np.argsort(-fitness, kind="stable")
        best = order[0]
        if np.isfinite(fitness[best]):
            if fitness[best] > self.state.best_fitness:
                self.state.best_fitness = float(fitness[best])
                self.state.best_solution = solutions[best].copy()
            self._tell(solutions, fitness, order)
        self.state.generation += 1

    @property
    def mean(self) -> np.ndarray:
        """Centre of the search distribution (the current best guess), a copy."""
        return self.state.mean.copy()

    @property
    def sigma_mean(self) -> float:
        """Mean step size, one float for logs."""
        raise NotImplementedError

    @property
    def generation(self) -> int:
        """Number of completed ``tell`` calls."""
        return self.state.generation

    @property
    def best_solution(self) -> np.ndarray:
        """Best solution told so far (the initial mean before any finite fitness), a copy."""
        return self.state.best_solution.copy()

    @property
    def best_fitness(self) -> float:
        """Best fitness told so far (-inf before any finite one)."""
        return self.state.best_fitness

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Plain-data snapshot: arrays (copied), ints, floats, strings, and the RNG state."""
        fields: dict[str, Any] = {}
        for field in dataclasses.fields(self.state):
            value = getattr(self.state, field.name)
            if isinstance(value, np.ndarray):
                fields[field.name] = value.copy()
            elif isinstance(value, (bool, np.bool_)):
                fields[field.name] = bool(value)
            elif isinstance(value, (int, np.integer)):
                fields[field.name] = int(value)
            else:
                fields[field.name] = float(value)
        return {
            "strategy": self.name,
            "num_dims": self.num_dims,
            "population_size": self.population_size,
            "state": fields,
            "rng": rng_state(self.rng),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a ``state_dict()`` taken from a strategy built with the same settings."""
        for key, expected in (
            ("strategy", self.name),
            ("num_dims", self.num_dims),
            ("population_size", self.population_size),
        ):
            if state.get(key) != expected:
                raise ValueError(f"state_dict {key} is {state.get(key)!r}, this strategy has {expected!r}")
        saved = state["state"]
        values: dict[str, Any] = {}
        for field in dataclasses.fields(self.state):
            if field.name not in saved:
                raise ValueError(f"state_dict of {self.name} lacks field {field.name!r}")
            current = getattr(self.state, field.name)
            value = saved[field.name]
            if isinstance(current, np.ndarray):
                value = np.array(value, dtype=current.dtype)
                if value.shape != current.shape:
                    raise ValueError(f"state field {field.name!r} has shape {value.shape}, expected {current.shape}")
            else:
                value = type(current)(value)
            values[field.name] = value
        self.state = type(self.state)(**values)
        self.rng = rng_from_state(state["rng"])

    def __repr__(self) -> str:
        params = ", ".join(f"{key}={value!r}" for key, value in self.hyperparameters.items())
        return (
            f"{type(self).__name__}(num_dims={self.num_dims}, population_size={self.population_size}, "
            f"seed={self.seed}{', ' + params if params else ''})"
        )


def check_hyperparameter(
    strategy: str,
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> float:
    """Validate a numeric hyperparameter; ``ValueError`` naming it and the allowed range."""
    bounds = (
        ("(" if low_open else "[")
        + ("-inf" if low is None else f"{low:g}")
        + ", "
        + ("inf" if high is None else f"{high:g}")
        + (")" if high_open else "]")
    )
    kind = "an integer" if integer else "a number"
    allowed = f"{strategy} hyperparameter {name} must be {kind} in {bounds}, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(allowed)
    if integer and not float(value).is_integer():
        raise ValueError(allowed)
    number = float(value)
    if not np.isfinite(number):
        raise ValueError(allowed)
    if low is not None and (number < low or (low_open and number == low)):
        raise ValueError(allowed)
    if high is not None and (number > high or (high_open and number == high)):
        raise ValueError(allowed)
    return int(number) if integer else number
