"""Checks of a task's keyword arguments against the types of its Config dataclass.

A task's keyword arguments arrive from TOML files, `--set task.kwargs...` and `gymnasium.make`; a
string where a weight belongs, NaN, or a negative noise scale would otherwise fail deep inside
numpy or MuJoCo, or worse, run and produce meaningless returns. Each value is checked against its
field's annotation, once, when the task is made:

    float                   a finite number (ints accepted)
    int                     a whole number
    bool                    true or false
    str                     a string
    tuple[float, float]     two numbers, low <= high, not NaN (inf allowed: Gymnasium's open ranges)
    float | Sequence[float] a finite number or a list of them
    Sequence[str] | None    a list of strings or none
    int | str               a whole number or a string

and a field named in POSITIVE or NONNEGATIVE (or ending in `_noise_scale`) must also be > 0 / >= 0.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Sequence
from typing import Any

#: Fields that must be > 0 (a step count, a time step, a physical size).
POSITIVE = frozenset(
    {"frame_skip", "sim_dt", "ctrl_dt", "pendulum_mass", "pendulum_length", "shin_fraction", "tracking_sigma"}
)
#: Fields that must be >= 0 (half-widths of uniform draws at reset).
NONNEGATIVE = frozenset({"reset_noise_scale", "reset_xy_range", "reset_yaw_range", "reset_base_velocity_range"})


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_keywords(task_id: str, config_class: type, kwargs: dict[str, Any]) -> None:
    """ValueError (one line, naming the keyword and what it allows) for the first bad value."""
    hints = typing.get_type_hints(config_class)
    for name, value in kwargs.items():
        problem = _problem(name, value, hints.get(name))
        if problem is not None:
            raise ValueError(f"{task_id} keyword {name} must be {problem}; got {value!r}")


def _problem(name: str, value: Any, hint: Any) -> str | None:
    """What the value should have been, or None when it is fine."""
    text = str(hint)
    if hint is float or hint is int:
        whole = hint is int
        if not _is_number(value) or not math.isfinite(value) or (whole and float(value) != int(value)):
            return "a whole number" if whole else "a finite number"
        if name in POSITIVE and not value > 0:
            return "a number > 0"
        if (name in NONNEGATIVE or name.endswith("_noise_scale")) and not value >= 0:
            return "a number >= 0"
        return None
    if hint is bool:
        return None if isinstance(value, bool) else "true or false"
    if hint is str:
        return None if isinstance(value, str) else "a string"
    if text.startswith("tuple[float, float]"):
        if not (
            isinstance(value, Sequence)
            and not isinstance(value, str)
            and len(value) == 2
            and all(_is_number(v) and not math.isnan(v) for v in value)
            and value[0] <= value[1]
        ):
            return "a range [low, high] of two numbers with low <= high"
        return None
    if "Sequence[float]" in text:  # a number or a list of them
        values = value if isinstance(value, Sequence) and not isinstance(value, str) else [value]
        ok = len(values) > 0 and all(_is_number(v) and math.isfinite(v) for v in values)
        return None if ok else "a finite number or a list of finite numbers"
    if "Sequence[str]" in text:
        ok = value is None or (
            isinstance(value, Sequence) and not isinstance(value, str) and all(isinstance(v, str) for v in value)
        )
        return None if ok else "a list of names"
    if text == "int | str":
        ok = isinstance(value, str) or (_is_number(value) and float(value) == int(value))
        return None if ok else "a body index or name"
    return None  # a type this checker does not know: the task checks it itself
