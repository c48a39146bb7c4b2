"""The run folder: what `run.py evolve` writes and what the analyses read back.

    DIR/config.json              resolved config
    DIR/log.jsonl                one JSON line per generation
    DIR/checkpoints/latest.npz   everything needed to resume (+ latest.json, a readable copy)
    DIR/checkpoints/best.npz     the best genome so far and the observation statistics
    DIR/summary.json             written when the run finishes
    DIR/.lock                    held (flock) by the one process running in the folder

All files are written atomically, JSON with `engine.files`' convention for non-finite numbers.
Reading a run folder never imports code it names (a user strategy is imported only when the user
names it again: see `engine.config.from_dict`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import config as cfg
from engine.checkpoint import checkpoint_exists, load_checkpoint
from engine.files import atomic_write_text, decode, dumps, read_json
from engine.normalization import RunningNorm

LATEST, BEST = "checkpoints/latest", "checkpoints/best"
LOCK = ".lock"


class RunFolderError(ValueError):
    """A run folder that cannot be started, resumed or read as asked (one-line message)."""


def read_config(run_dir: Path) -> cfg.EvolveConfig:
    """The folder's config (validated; a user strategy it names is not imported)."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.json)")
    try:
        data = read_json(path)
    except (ValueError, UnicodeDecodeError) as error:
        raise RunFolderError(f"{path} is not valid JSON ({error})") from None
    if not isinstance(data, dict):
        raise RunFolderError(f"{path} does not hold a config (a JSON object)")
    data.pop("provenance", None)  # what made the run, not a setting
    try:
        return cfg.from_dict(data)
    except cfg.ConfigError as error:
        raise cfg.ConfigError(f"{path}: {error}") from None


def config_json(config: cfg.EvolveConfig, provenance: dict | None = None) -> dict:
    """What config.json holds: the resolved config and, under "provenance", what made the run."""
    data = cfg.to_dict(config)
    if provenance is not None:
        data["provenance"] = provenance
    return data


def stored_provenance(run_dir: Path) -> dict | None:
    return read_json(Path(run_dir) / "config.json").get("provenance")


def read_log(run_dir: Path) -> list[dict]:
    """The generation rows of log.jsonl ([] when there is none). A last line cut short (a copy
    interrupted half way) is left out; any other line that is not a JSON row is an error."""
    return read_log_checked(run_dir)[0]


def read_log_checked(run_dir: Path) -> tuple[list[dict], bool]:
    """(rows, whether a cut-short last line was left out)."""
    path = Path(run_dir) / "log.jsonl"
    if not path.exists():
        return [], False
    try:
        lines = [line for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    except UnicodeDecodeError:
        raise RunFolderError(f"{path} is not a text file") from None
    rows = []
    for number, line in enumerate(lines, 1):
        try:
            row = decode(json.loads(line))
        except ValueError:
            row = None
        if not isinstance(row, dict):
            if number == len(lines):
                return rows, True
            raise RunFolderError(f"{path}: line {number} is not a JSON row")
        rows.append(row)
    return rows, False


def write_log(run_dir: Path, rows: list[dict]) -> None:
    atomic_write_text(Path(run_dir) / "log.jsonl", "".join(dumps(row) + "\n" for row in rows))


def obs_norm_from(arrays: dict, dim: int) -> RunningNorm:
    norm = RunningNorm(dim)
    norm.load_state_dict(
        {"count": int(arrays["obs_norm/count"]), "mean": arrays["obs_norm/mean"], "m2": arrays["obs_norm/m2"]}
    )
    return norm


def obs_norm_arrays(norm: RunningNorm) -> dict[str, np.ndarray]:
    state = norm.state_dict()
    return {"obs_norm/count": np.array(state["count"]), "obs_norm/mean": state["mean"], "obs_norm/m2": state["m2"]}


@dataclass
class Run:
    """A finished or running run, as deployments and analyses need it."""

    path: Path
    config: cfg.EvolveConfig
    best_genome: np.ndarray
    """(d,) the best genome found so far (by its evaluated fitness)."""
    best_fitness: float
    population: np.ndarray
    """(P, d) the last evaluated generation's genomes."""
    fitness: np.ndarray
    """(P,) their fitness (-inf: diverged)."""
    obs_norm: RunningNorm
    """Observation statistics, to be used frozen at deployment."""
    generation: int
    """Generations completed."""


def load_run(run_dir) -> Run:
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    if not checkpoint_exists(run_dir / LATEST):
        raise FileNotFoundError(f"{run_dir} has no checkpoint yet ({LATEST}.npz)")
    arrays, meta = load_checkpoint(run_dir / LATEST)
    best_arrays, best_meta = load_checkpoint(run_dir / BEST)
    return Run(
        path=run_dir,
        config=config,
        best_genome=best_arrays["genome"],
        best_fitness=float(best_meta["fitness"]),
        population=arrays["population"],
        fitness=arrays["fitness"],
        obs_norm=obs_norm_from(arrays, arrays["obs_norm/mean"].shape[0]),
        generation=int(meta["generation"]),
    )


class RunLock:
    """One process per run folder: an advisory lock (flock) on DIR/.lock, held for the run's life.

    The kernel drops the lock when its process ends, however it ends, so a killed run never
    leaves a stale lock behind. The file holds the owner's pid, for the refusal's message.
    """

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / LOCK
        self._handle = None

    def acquire(self) -> RunLock:
        handle = open(self.path, "a+")
        try:
            _lock_file(handle)
        except BlockingIOError:
            handle.seek(0)
            owner = handle.read().strip() or "another process"
            handle.close()
            raise RunFolderError(
                f"{self.path.parent} is in use by {'process ' * owner.isdigit()}{owner} (a run or resume in progress); "
                "wait for it to finish or stop it first"
            ) from None
        handle.seek(0)
        handle.truncate()
        # inside the private Ray namespaces (engine.isolation) our pid means nothing outside them
        from engine.isolation import is_isolated

        handle.write("a --backend ray run\n" if is_isolated() else f"{os.getpid()}\n")
        handle.flush()
        self._handle = handle
        return self

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()  # closing the descriptor drops the lock
            self._handle = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _lock_file(handle) -> None:
    try:
        import fcntl
    except ImportError:  # Windows: a byte-range lock does the same
        import msvcrt

        try:
            msvcrt.locking(handle.fileno(), msvcrt.LK_NBLCK, 1)
        except OSError:
            raise BlockingIOError from None
        return
    fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
