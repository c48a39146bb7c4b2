"""What several test modules share: the checkout and running its command line in a subprocess."""

import subprocess
import sys
from pathlib import Path

import pytest

#: The tests that start Ray run on one pytest-xdist worker, one after another: one of them counts
#: the machine's listening ports and Ray processes, which another Ray beside it would add to.
ON_THE_RAY_WORKER = pytest.mark.xdist_group("ray")

#: The checkout's root (run.py lives there).
ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args, timeout=300, **kwargs) -> subprocess.CompletedProcess:
    """`python run.py ARGS...` in the checkout; stdout and stderr captured as text."""
    return subprocess.run(
        [sys.executable, "run.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, **kwargs
    )
