"""Evolution strategies: one small module each, a shared base, a registry.

``make("simple-es", num_dims=..., population_size=..., seed=..., **hyperparameters)`` builds a
registered strategy; ``make("package.module:ClassName", ...)`` builds a user's own subclass of
``Strategy``. Fitness is maximized everywhere (see ``engine.strategies.base``).
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from engine.strategies.base import Hyperparameters, Strategy, StrategyState, centered_ranks, fitness_order
from engine.strategies.cma_es import CMAES
from engine.strategies.openai_es import OpenAIES
from engine.strategies.simple_es import SimpleES

__all__ = [
    "REGISTRY",
    "Strategy",
    "StrategyState",
    "SimpleES",
    "OpenAIES",
    "CMAES",
    "make",
    "resolve",
    "check_hyperparameters",
    "hyperparameter_names",
    "Hyperparameters",
    "fitness_order",
    "centered_ranks",
]

REGISTRY: dict[str, type[Strategy]] = {cls.name: cls for cls in (SimpleES, OpenAIES, CMAES)}

_CONSTRUCTOR_ARGS = ("self", "num_dims", "population_size", "seed", "init_mean")


def _one_line(text: object) -> str:
    lines = str(text).strip().splitlines()
    return lines[0] if lines else ""


def _unknown(name: str, why: str) -> ValueError:
    registered = ", ".join(sorted(REGISTRY))
    return ValueError(f"strategy: {why} {name!r}; registered: {registered}; or give 'package.module:ClassName'")


def resolve(name_or_path: str) -> type[Strategy]:
    """The strategy class for a registered name or a ``"package.module:ClassName"`` path.

    Raises a one-line ``ValueError`` naming the ``strategy`` field and the registered names.
    Importing a path runs that module's code: it is meant for the user's own strategies.
    """
    if not isinstance(name_or_path, str):
        raise _unknown(repr(name_or_path), "expected a name, got")
    if name_or_path in REGISTRY:
        return REGISTRY[name_or_path]
    if ":" not in name_or_path:
        raise _unknown(name_or_path, "unknown strategy")
    module_name, _, class_name = name_or_path.partition(":")
    if not module_name or not class_name:
        raise _unknown(name_or_path, "malformed strategy path")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # any import-time failure of user code is a config error here
        raise ValueError(
            f"strategy: cannot import module {module_name!r} for {name_or_path!r} "
            f"({type(exc).__name__}: {_one_line(exc)})"
        ) from None
    target: Any = module
    for part in class_name.split("."):
        target = getattr(target, part, None)
        if target is None:
            raise ValueError(f"strategy: module {module_name!r} has no attribute {class_name!r}")
    if not (inspect.isclass(target) and issubclass(target, Strategy)) or target is Strategy:
        raise ValueError(f"strategy: {name_or_path!r} is not a subclass of engine.strategies.Strategy")
    return target


def hyperparameter_names(cls: type[Strategy]) -> list[str] | None:
    """Hyperparameters ``cls`` accepts: the fields of its ``Params`` (or, for a strategy without
    one, its keyword arguments); None if it takes arbitrary ``**kwargs``."""
    if cls.declares_params():
        return cls.Params.names()
    names = []
    for parameter in inspect.signature(cls.__init__).parameters.values():
        if parameter.kind is inspect.Parameter.VAR_KEYWORD:
            return None
        if parameter.name in _CONSTRUCTOR_ARGS or parameter.kind is inspect.Parameter.VAR_POSITIONAL:
            continue
        names.append(parameter.name)
    return names


def check_hyperparameters(name_or_path: str, hyperparameters: dict) -> None:
    """Validate a strategy's hyperparameters without building it (a one-line ValueError naming the
    offending one): what a run config checks up front."""
    cls = resolve(name_or_path)
    if cls.declares_params():
        cls.Params.create(cls.name or name_or_path, hyperparameters)
    else:
        _check_keywords(cls, name_or_path, hyperparameters)


def _check_keywords(cls: type[Strategy], name_or_path: str, hyperparameters: dict) -> None:
    """For a strategy without Params: the keyword arguments its __init__ names."""
    allowed = hyperparameter_names(cls)
    unknown = sorted(set(hyperparameters) - set(allowed)) if allowed is not None else []
    if unknown:
        raise ValueError(
            f"strategy: unknown hyperparameter(s) {', '.join(unknown)} for {name_or_path!r}; "
            f"allowed: {', '.join(allowed) or '(none)'}"
        )


def make(
    name_or_path: str,
    num_dims: int,
    population_size: int,
    seed: int,
    init_mean: Any = None,
    **hyperparameters: Any,
) -> Strategy:
    """Build a strategy by registered name or ``"package.module:ClassName"``.

    Unknown hyperparameters raise a one-line ``ValueError`` listing the allowed ones; values out
    of range raise the strategy's own ``ValueError`` naming the hyperparameter.
    """
    cls = resolve(name_or_path)
    if not cls.declares_params():  # Params.create checks the others in the constructor
        _check_keywords(cls, name_or_path, hyperparameters)
    return cls(num_dims, population_size, seed, init_mean, **hyperparameters)
