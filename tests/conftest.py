"""Taichi starts once per process: start it here with every core, so that whichever test runs first
cannot pin the whole session to one thread (and the serial-vs-parallel kernel tests always run).

`pytest -q` runs the tests in pytest-xdist workers (pyproject's addopts; `-n 0` runs them in this
process). Each module's tests stay on one worker, so module-scoped fixtures (the tiny runs the
analysis tests evolve, a Ray cluster) are built once; the tests that start Ray share one group,
`xdist_group("ray")`, because one of them counts the machine's listening ports and Ray processes.
"""

import os

import pytest

import kernels

kernels.init()

#: Workers for `-n auto`: one per core, at most 8 (a module stays on one worker, so beyond a few
#: workers the longest module, tests/engine/test_evaluation.py, sets the time anyway).
MAX_WORKERS = 8


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook; unknown where xdist is not loaded
def pytest_xdist_auto_num_workers(config):
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, min(cores, MAX_WORKERS))


def pytest_collection_modifyitems(items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
