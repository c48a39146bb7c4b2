"""One parser for the quantities of the command line: `50kg`, `-500N`, `10s`, `500ms`, `1.2 m`, `20`.

    parse_quantity("500ms", "time", "--seconds")   -> 0.5      (seconds)
    parse_quantity("-1.5kN", "force", "--force")   -> -1500.0  (newtons)
    parse_quantities("16.6s,33.3s", "time", "--at") -> [16.6, 33.3]

A plain number is in the base unit (s, kg, N, m). Every refusal is a `QuantityError` (a ValueError)
with one line of the same wording: the option, what it must be, an example, and what was given.
"""

from __future__ import annotations

import math
import re

__all__ = ["KINDS", "QuantityError", "parse_quantities", "parse_quantity"]

#: kind -> (base unit, {unit: factor to the base unit}, example)
KINDS = {
    "time": ("s", {"s": 1.0, "ms": 1e-3, "min": 60.0}, "10s or 500ms"),
    "mass": ("kg", {"kg": 1.0, "g": 1e-3}, "50kg"),
    "force": ("N", {"n": 1.0, "kn": 1e3}, "-500N"),
    "length": ("m", {"m": 1.0, "cm": 1e-2, "mm": 1e-3}, "133m"),
}
_NUMBER = re.compile(r"^\s*([+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*$")


class QuantityError(ValueError):
    """A quantity that does not parse or is out of range: one line naming the option."""


def parse_quantity(text, kind: str, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """`text` (a string with an optional unit, or a number) in the base unit of `kind`."""
    base, units, example = KINDS[kind]
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
    else:
        match = _NUMBER.match(str(text))
        unit = match.group(2).lower() if match else None
        if unit == "":
            unit = base.lower()
        if match is None or unit not in units:
            allowed = ", ".join(units if kind != "force" else ("N", "kN"))
            raise QuantityError(f"{name} must be a {kind} such as {example} (units {allowed}); got {text!r}")
        value = float(match.group(1)) * units[unit]
    if not math.isfinite(value):
        raise QuantityError(f"{name} must be a finite {kind} such as {example}; got {text!r}")
    if positive and not value > 0:
        raise QuantityError(f"{name} must be a positive {kind} such as {example}; got {text!r}")
    if nonnegative and value < 0:
        raise QuantityError(f"{name} must be a {kind} >= 0 such as {example}; got {text!r}")
    return value


def parse_quantities(text, kind: str, name: str, *, increasing: bool = True, positive: bool = True) -> list[float]:
    """A comma-separated list of quantities (or a list), e.g. switch times '16.6s,33.3s'."""
    parts = list(text) if isinstance(text, (list, tuple)) else str(text).split(",")
    values = [parse_quantity(p, kind, name, positive=positive) for p in parts if str(p).strip()]
    if not values:
        raise QuantityError(f"{name} must name at least one {kind}, e.g. {KINDS[kind][2]}; got {text!r}")
    if increasing and any(b <= a for a, b in zip(values[:-1], values[1:])):
        raise QuantityError(f"{name} must be increasing, e.g. 16.6s,33.3s; got {text!r}")
    return values
