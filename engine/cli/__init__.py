"""Commands of `run.py`, one module per command family, each with `register(cli)`."""

import math
import os
import platform
import sys

import click


def int_option(name: str, default: int, help: str, minimum: int = 1, **kwargs):
    """A click option taking a whole number >= minimum, its default shown."""
    return click.option(name, type=click.IntRange(min=minimum), default=default, show_default=True, help=help, **kwargs)


class PositiveFloat(click.ParamType):
    """A finite number > 0 (click's FloatRange lets NaN through: every comparison with it is false)."""

    name = "number"

    def convert(self, value, param, ctx):
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(number) or number <= 0:
            self.fail(f"must be a finite number > 0; got {value!r}", param, ctx)
        return number


POSITIVE_FLOAT = PositiveFloat()


def fail(message: str, code: int = 2) -> "NoReturn":  # noqa: F821
    """Print one line to stderr and exit: bad input never produces a traceback."""
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def gl_backend_problem() -> str | None:
    """A one-line complaint about MUJOCO_GL if MuJoCo would refuse it (it raises at `import mujoco`,
    before any command could say what is wrong), else None."""
    value = os.environ.get("MUJOCO_GL", "").lower().strip()
    if value in ("disable", "disabled", "off", "false", "0"):
        return None
    valid = ["enable", "enabled", "on", "true", "1", "glfw", ""]
    valid += {"Linux": ["glx", "egl", "osmesa"], "Windows": ["wgl"], "Darwin": ["cgl"]}.get(platform.system(), [])
    if value in valid:
        return None
    allowed = ", ".join(v for v in valid if v and v not in ("enable", "enabled", "on", "true", "1"))
    return f"MUJOCO_GL must be one of {allowed} (or unset); got {os.environ['MUJOCO_GL']!r}"


def isolate_private_ray(ray_address: str | None) -> None:
    """Before a command starts its own Ray instance: run it again inside private namespaces (only
    loopback, everything killed with it; engine.isolation) and exit with its code. Nothing
    happens for a cluster address, inside the namespaces already, or where Linux cannot isolate (a
    one-line note says so)."""
    from engine import isolation
    from engine.backends import BackendError
    from engine.backends.ray_backend import import_ray

    if ray_address or os.environ.get("RAY_ADDRESS") or isolation.is_isolated():
        return
    try:
        import_ray()  # a missing Ray is said here, not by the copy of this command
    except BackendError as error:
        fail(str(error))
    reason = isolation.unavailable()
    if reason is not None:
        click.echo(
            f"note: the private Ray instance is not isolated here and listens on every interface: {reason}; "
            "pass --ray-address for a cluster you control",
            err=True,
        )
        return
    sys.exit(isolation.run_isolated(sys.argv))
