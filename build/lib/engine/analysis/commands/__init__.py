"""The analysis commands as functions, one module each: deploy, compute, draw, write a `Report`.

Each takes run folders (or already loaded runs) and options, writes its output folder and returns
its summary dict; bad input raises `engine.analysis.inputs.AnalysisError` (one line).
"""

from .analyze import analyze
from .gait import gait
from .grid_report import grid_report
from .morph import morph
from .perturb import perturb
from .render import NoGLBackend, render
from .switch import switch
from .table import table

__all__ = ["NoGLBackend", "analyze", "gait", "grid_report", "morph", "perturb", "render", "switch", "table"]
