"""Taichi start-up shared by every kernel in this package."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

# Taichi prints a banner at import unless told not to; users of a plasticity backend don't want it.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")

import taichi as ti  # noqa: E402

_state: dict = {"initialized": False, "threads": None, "arch": None}


def cache_dir() -> Path:
    """Per-user folder for Taichi's offline kernel cache."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "han" / "taichi"


def init(threads: int | None = None, arch: str = "cpu", verbose: bool = False) -> None:
    """Start Taichi once per process; later calls are no-ops.

    threads: CPU threads for Taichi's parallel loops (None: all cores).
    arch: "cpu" (the only backend the engine is tuned for) or "gpu"/"cuda"/"vulkan".
    A second call with different settings raises, because Taichi cannot be re-initialized without
    invalidating every field that already exists.
    """
    if arch not in ("cpu", "gpu", "cuda", "vulkan"):
        raise ValueError(f"arch must be one of cpu, gpu, cuda, vulkan; got {arch!r}")
    if threads is not None and (not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be a positive integer or None; got {threads!r}")
    if _state["initialized"]:
        same = _state["arch"] == arch and (threads is None or threads == _state["threads"])
        if not same:
            raise RuntimeError(
                f"kernels.init already ran with threads={_state['threads']}, arch={_state['arch']!r}; "
                "Taichi can be initialized only once per process"
            )
        return
    resolved_threads = threads or os.cpu_count() or 1
    kwargs = dict(
        arch=getattr(ti, arch),
        offline_cache=True,
        offline_cache_file_path=str(cache_dir()),
        log_level=ti.INFO if verbose else ti.WARN,
    )
    if arch == "cpu":
        kwargs["cpu_max_num_threads"] = resolved_threads
    cache_dir().mkdir(parents=True, exist_ok=True)
    sink = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(io.StringIO())
    with sink:
        ti.init(**kwargs)
    _state.update(initialized=True, threads=resolved_threads, arch=arch)


def is_initialized() -> bool:
    return _state["initialized"]


def threads() -> int:
    """Threads Taichi was started with (starting it with defaults if it was not yet)."""
    init()
    return _state["threads"]
