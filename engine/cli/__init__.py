"""Commands of `run.py`, one module per command family, each with `register(cli)`."""

import sys

import click


def fail(message: str, code: int = 2) -> "NoReturn":  # noqa: F821
    """Print one line to stderr and exit: bad input never produces a traceback."""
    click.echo(f"error: {message}", err=True)
    sys.exit(code)
