"""han command line: `python run.py --help` (installed: `han --help`, or `python -m run --help`).

Each command lives in a module of `engine.cli` that exposes `register(cli)`.
"""

from __future__ import annotations

import importlib
import sys

import click

from engine import isolation
from engine.cli import fail, gl_backend_problem

if isolation.is_isolated():  # re-run by isolate_private_ray inside the private namespaces
    isolation.enter()

COMMAND_MODULES = ("engine.cli.evolve", "engine.cli.suite", "engine.cli.bench", "engine.cli.analysis")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="han", message="han %(version)s")
def cli() -> None:
    """han: evolve and analyse Hebbian Attractor Networks on MuJoCo locomotion tasks."""


_gl_problem = gl_backend_problem()
if _gl_problem is not None:
    fail(_gl_problem)

for _module in COMMAND_MODULES:
    try:
        importlib.import_module(_module).register(cli)
    except ModuleNotFoundError as error:
        if error.name != _module:  # a missing dependency inside a command module is a real error
            raise

if __name__ == "__main__":
    sys.exit(cli())
