"""Commands of `run.py`, one module per command family, each with `register(cli)`."""

import sys

import click


def int_option(name: str, default: int, help: str, minimum: int = 1, **kwargs):
    """A click option taking a whole number >= minimum, its default shown."""
    return click.option(name, type=click.IntRange(min=minimum), default=default, show_default=True, help=help, **kwargs)


def fail(message: str, code: int = 2) -> "NoReturn":  # noqa: F821
    """Print one line to stderr and exit: bad input never produces a traceback."""
    click.echo(f"error: {message}", err=True)
    sys.exit(code)
