"""The run folder: what `run.py evolve` writes and what the analyses read back.

    DIR/config.json              resolved config
    DIR/log.jsonl                one JSON line per generation
    DIR/checkpoints/latest.npz   everything needed to resume (+ latest.json, a readable copy)
    DIR/checkpoints/best.npz     the best genome so far and the observation statistics
    DIR/summary.json             written when the run finishes

All files are written atomically, JSON with `engine.files`' convention for non-finite numbers.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import config as cfg
from engine.checkpoint import checkpoint_exists, load_checkpoint
from engine.files import atomic_write_text, decode, dumps, read_json
from engine.normalization import RunningNorm

LATEST, BEST = "checkpoints/latest", "checkpoints/best"


def read_config(run_dir: Path) -> cfg.EvolveConfig:
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.json)")
    data = read_json(path)
    data.pop("provenance", None)  # what made the run, not a setting
    return cfg.from_dict(data)


def config_json(config: cfg.EvolveConfig, provenance: dict | None = None) -> dict:
    """What config.json holds: the resolved config and, under "provenance", what made the run."""
    data = cfg.to_dict(config)
    if provenance is not None:
        data["provenance"] = provenance
    return data


def stored_provenance(run_dir: Path) -> dict | None:
    return read_json(Path(run_dir) / "config.json").get("provenance")


def read_log(run_dir: Path) -> list[dict]:
    path = Path(run_dir) / "log.jsonl"
    if not path.exists():
        return []
    return [decode(json.loads(line)) for line in path.read_text().splitlines() if line.strip()]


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
