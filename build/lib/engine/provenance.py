"""What made a run: package versions, the checkout's commit, the machine's CPUs and the threads.

Results are bit-exact only for the same versions (a new MuJoCo rounds differently), so every run
folder records them: `config.json` when the run starts, `summary.json` when a call of it ends.
`constraints.txt` at the top of the checkout pins the versions the README's numbers were made with.
"""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["PACKAGES", "provenance"]

#: The packages whose versions decide the numbers of a run.
PACKAGES = ("han", "mujoco", "taichi", "numpy", "gymnasium", "scikit-learn")

_CHECKOUT = Path(__file__).resolve().parents[1]


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(_CHECKOUT), *args], capture_output=True, text=True, timeout=5, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def provenance(threads: int) -> dict:
    """Versions, commit (None outside a git checkout; "dirty" when it has uncommitted changes), CPUs."""
    commit = _git("rev-parse", "HEAD") if (_CHECKOUT / ".git").exists() else None
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no")) if commit else None
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "versions": {"python": platform.python_version(), **{p: _version(p) for p in PACKAGES}},
        "git_commit": commit,
        "git_dirty": dirty,
        "cpus": cpus,
        "threads": threads or cpus,
        "machine": platform.machine(),
    }
