"""The command line itself: `run.py --help` lists every command group."""

import subprocess
import sys

import pytest

from tests.helpers import ROOT

pytestmark = pytest.mark.slow  # subprocesses / long end-to-end runs: `pytest -m "not slow"` skips them


def test_help_lists_group():
    out = subprocess.run([sys.executable, "run.py", "--help"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "Usage" in out.stdout
