"""Where a generation's rollouts run: `LocalBackend` (this process, the default) or `RayBackend`
(Ray actors on this machine or a cluster; needs `pip install -e ".[ray]"`).

Both split the population into `config.backend.shards` shards and combine them the same way, so
the same config and seed give the same log on either backend (timing fields aside).
"""

from engine.backends.base import Backend, BackendError, NoWorkersLeft, combine, shard_ranges
from engine.backends.local import LocalBackend

__all__ = ["Backend", "BackendError", "NoWorkersLeft", "LocalBackend", "RayBackend", "combine", "shard_ranges", "make"]

NAMES = ("local", "ray")


def __getattr__(name):
    if name == "RayBackend":  # importing the module does not import Ray; connecting does
        from engine.backends.ray_backend import RayBackend

        return RayBackend
    raise AttributeError(name)


def make(name: str = "local", address: str | None = None, workers: int | None = None) -> Backend:
    """A backend by name; `address` and `workers` are for "ray" only."""
    if name == "local":
        if address is not None or workers is not None:
            raise BackendError("--ray-address and --workers need --backend ray")
        return LocalBackend()
    if name == "ray":
        from engine.backends.ray_backend import RayBackend

        return RayBackend(address=address, workers=workers)
    raise BackendError(f"backend must be one of {', '.join(NAMES)}; got {name!r}")
