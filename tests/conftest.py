"""Taichi starts once per process: start it here with every core, so that whichever test runs first
cannot pin the whole session to one thread (and the serial-vs-parallel kernel tests always run).

`pytest -q` runs the tests in pytest-xdist workers (pyproject's addopts; `-n 0` runs them in this
process). The tests of a module with module-scoped fixtures (the tiny runs the analysis tests
evolve, a Ray cluster) stay on one worker, so those are built once, and every other test goes to
whichever worker is free; the tests that start Ray share one (`tests.helpers.ON_THE_RAY_WORKER`).
"""

import pytest

import kernels
from envs.simulators import resolve_threads

kernels.init()

#: Workers for `-n auto`: one per core, at most 8 (each starts Taichi and compiles or loads the
#: kernels its tests use; beyond 8 the modules that stay on one worker set the time anyway).
MAX_WORKERS = 8


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook; unknown where xdist is not loaded
def pytest_xdist_auto_num_workers(config):
    return resolve_threads(None, MAX_WORKERS)  # this process's CPUs, at most MAX_WORKERS


def pytest_collection_modifyitems(items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None and _shares_a_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


def _shares_a_module_fixture(item) -> bool:
    """Whether the test uses a fixture built once per module (or class, or package): such a
    module's tests stay on one worker; every other test goes wherever a worker is free."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return True
    return any(d.scope in ("module", "class", "package") for defs in info.name2fixturedefs.values() for d in defs)
