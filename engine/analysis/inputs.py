"""What every analysis command reads: run folders, genome choices, quantities from the command line.

Bad input raises `AnalysisError` with a one-line message (the command line turns it into exit code 2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from engine import deploy as dep
from engine.units import QuantityError, parse_quantities, parse_quantity

from .dynamics import convergence_verdict, total_plasticity

__all__ = [
    "AnalysisError",
    "default_rho",
    "check_pca_layers",
    "genome_choice",
    "pca_description",
    "is_plastic",
    "load",
    "out_dir",
    "parse_mass",
    "parse_seconds",
    "parse_times",
    "policy_summary",
    "require_plastic",
    "run_name",
    "run_path",
    "run_tau",
    "select",
    "task_of",
    "tasks_with",
    "rollout_verdicts",
]


class AnalysisError(ValueError):
    """Bad input to an analysis: a one-line message for the user."""


# --------------------------------------------------------------------------------------------------
# inputs


def load(run):
    """A loaded run (`engine.runs.load_run`) from a run folder; objects with .config pass through."""
    if hasattr(run, "config"):
        return run
    path = Path(run)
    if not path.is_dir():
        raise AnalysisError(f"{str(path)!r} is not a folder")
    if not (path / "config.json").exists():
        raise AnalysisError(f"{str(path)!r} is not a run folder (no config.json)")
    try:
        from engine.runs import load_run
    except ImportError as error:  # the engine's run loader is not there
        raise AnalysisError(f"cannot load runs: {error}") from None
    try:
        loaded = load_run(path)
    except (OSError, ValueError, KeyError) as error:
        raise AnalysisError(f"cannot load run {str(path)!r}: {error}") from None
    if not hasattr(loaded, "path"):
        try:
            loaded.path = path
        except AttributeError:
            pass
    return loaded


def run_path(run) -> Path | None:
    path = getattr(run, "path", None) or getattr(run, "run_dir", None) or getattr(run, "directory", None)
    return Path(path) if path is not None else None


def run_name(run) -> str:
    path = run_path(run)
    return str(path) if path is not None else "run"


def out_dir(out, run, default: str) -> Path:
    """The folder a report goes to: `out` if the user gave one, else RUN/<default>, which must be a
    folder inside the run folder (a link leading elsewhere would have the report overwrite files
    there)."""
    if out is not None:
        folder = Path(out)
    else:
        base = run_path(run)
        if base is None:
            raise AnalysisError("no output folder: give out=... for a run that was not loaded from a folder")
        folder = base / default
        if folder.is_symlink() or (folder.exists() and not folder.resolve().is_relative_to(base.resolve())):
            raise AnalysisError(
                f"{folder} is a link out of the run folder; remove it, or name where the report goes with --out"
            )
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise AnalysisError(f"{folder} exists and is not a folder") from None
    except OSError as error:
        raise AnalysisError(f"cannot make the report folder {folder}: {error.strerror or error}") from None
    return folder


def _quantity(parse, *args, **kwargs):
    try:
        return parse(*args, **kwargs)
    except QuantityError as error:
        raise AnalysisError(str(error)) from None


def parse_mass(text) -> float:
    """'50kg', '50 kg', '500g', '50' (or a number) -> kg; anything else, or a mass <= 0: AnalysisError."""
    return _quantity(parse_quantity, text, "mass", "--pendulum", positive=True)


def parse_times(text) -> list[float]:
    """'16.6s,33.3s' (or '16.6,33.3', '500ms,1s') -> seconds, strictly increasing and > 0."""
    return _quantity(parse_quantities, text, "time", "--at")


def parse_seconds(text, name: str = "--seconds") -> float:
    """'20', '20s', '500ms' -> seconds (> 0)."""
    return _quantity(parse_quantity, text, "time", name, positive=True)


def is_plastic(run) -> bool:
    """The run's policy kind changes its weights during a rollout (see `engine.policies`)."""
    from engine.policies import policy_kind

    return policy_kind(run.config.policy).plastic


def require_plastic(run, command: str) -> None:
    if not is_plastic(run):
        kind = run.config.policy.kind
        raise AnalysisError(f"{command} analyses plastic weights; this run's policy {kind!r} is not plastic")


def check_pca_layers(layers, layer_shapes) -> str:
    """--pca-layers: a layer index or 'all' (one line otherwise)."""
    from .dynamics import pca_layers

    try:
        pca_layers(np.zeros((1, sum(o * i for o, i in layer_shapes))), layer_shapes, layers)
    except ValueError as error:
        raise AnalysisError(f"--pca-layers: {error}") from None
    return str(layers)


def pca_description(layers) -> str:
    return "all layers, flattened" if str(layers) == "all" else f"layer {layers}, flattened"


def genome_choice(genome) -> Any:
    if genome is None or genome == "best":
        return "best"
    try:
        return int(genome)
    except (TypeError, ValueError):
        raise AnalysisError(f"--genome must be an index into the last population or 'best'; got {genome!r}") from None


def select(run, which):
    try:
        return dep.select_genomes(run, which)
    except ValueError as error:
        raise AnalysisError(str(error)) from None


def policy_summary(run) -> dict:
    p = run.config.policy
    return dataclasses.asdict(p) if dataclasses.is_dataclass(p) else dict(vars(p))


def run_tau(run) -> int:
    from engine.config import update_every

    return update_every(run.config.policy, dep.task_dt(run.config.task.id, dict(run.config.task.kwargs)))


def task_of(run):
    """The task class of a run (what the analyses ask about a task: its variants, feet, rho)."""
    import envs

    return envs.task_class(run.config.task.id)


def tasks_with(trait: str) -> list[str]:
    """The registered task ids whose class has a truthy `trait` (for error messages)."""
    import envs

    return sorted(task_id for task_id, cls in envs.TASKS.items() if getattr(cls, trait))


def default_rho(task_id: str) -> float:
    """The paper's rho for the task (0.9 for the Gymnasium table, 0.4 for Go1)."""
    import envs

    return envs.task_class(task_id).convergence_rho


def rollout_verdicts(traj, rho: float, tau: int, rows=None) -> list[dict]:
    out = []
    for i in range(traj.num_rollouts) if rows is None else rows:
        dW = total_plasticity(traj.rollout_weights(i), traj.layer_shapes)
        try:
            out.append(convergence_verdict(dW, rho, update_every=tau))
        except ValueError:  # a rollout that stopped before two updates
            out.append(
                {
                    "fixed_point": False,
                    "ratio": float("nan"),
                    "early_mean": float("nan"),
                    "late_mean": float("nan"),
                    "rho": rho,
                    "too_short": True,
                }
            )
    return out
