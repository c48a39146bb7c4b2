"""The analysis commands as functions (re-exported from `engine.analysis.commands` and
`engine.analysis.inputs`, where they live)."""

from .commands import NoGLBackend, analyze, gait, grid_report, morph, perturb, render, switch
from .inputs import AnalysisError, load, parse_mass, parse_seconds, parse_times

__all__ = [
    "AnalysisError",
    "NoGLBackend",
    "analyze",
    "gait",
    "grid_report",
    "load",
    "morph",
    "parse_mass",
    "parse_seconds",
    "parse_times",
    "perturb",
    "render",
    "switch",
]
