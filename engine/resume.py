"""Resuming a run: read the latest checkpoint, best.npz and the log, check them against the config
and each other, and say what to repair (a cut log row, a lost best.npz) or refuse in one line."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import config as cfg
from engine import runs, sizing
from engine.checkpoint import load_checkpoint, save_checkpoint, unflatten_state
from engine.normalization import RunningNorm

RunFolderError = runs.RunFolderError


@dataclass
class Start:
    """Where the loop starts: generation 0, or what the latest checkpoint holds."""

    generation: int = 0
    obs_norm: RunningNorm | None = None
    best_fitness: float = -np.inf
    best_genome: np.ndarray | None = None
    best_arrays: dict | None = None
    """The best genome's best.npz arrays (genome and observation statistics)."""
    best_generation: int = 0
    env_steps_total: int = 0
    wall_total: float = 0.0
    log: list = dataclasses.field(default_factory=list)
    rebuild_best: bool = False
    rewrite_log: bool = False

    def apply_repairs(self, out: Path) -> None:
        if self.rewrite_log:
            runs.write_log(out, self.log)
        if self.rebuild_best:
            save_checkpoint(
                out / runs.BEST, self.best_arrays, {"fitness": self.best_fitness, "generation": self.best_generation}
            )


#: Settings that may differ between a checkpoint and the config that resumes it.
RESUMABLE_CHANGES = ("generations", "threads")


def stored_settings(config: cfg.EvolveConfig) -> dict:
    from engine.files import jsonable

    data = cfg.to_dict(config)
    for key in RESUMABLE_CHANGES:
        data.pop(key)
    return jsonable(data)


def _changes(old: dict, new: dict) -> list[str]:
    """'key: old -> new' for each differing dotted key."""

    def value(data: dict, key: str):
        for part in key.split("."):
            data = data.get(part) if isinstance(data, dict) else None
        return data

    return [f"{key}: {value(old, key)!r} -> {value(new, key)!r}" for key in cfg.differing_keys(old, new)]


def restore(out: Path, config: cfg.EvolveConfig, shape: sizing.RunShape, strategy, notes) -> Start:
    """Read and check the latest checkpoint, best.npz and the log against the config; writes nothing
    (the repairs are applied by the caller). RunFolderError with what to do when they disagree."""
    latest = out / runs.LATEST
    redo = f"or move {out / 'checkpoints'} away to redo the run from generation 0 (it gives the same log)"
    rows, cut = runs.read_log_checked(out)
    cut_note = f"the last line of {out / 'log.jsonl'} was cut short; it is left out and redone"
    if not runs.checkpoint_exists(latest):
        if cut:
            notes(cut_note)
        if len(rows) > 1:
            notes(f"{out} has no checkpoint: its {len(rows)} logged generations are redone from generation 0")
        return Start(log=[], rewrite_log=bool(rows) or cut)
    try:
        arrays, meta = load_checkpoint(latest)
    except ValueError as error:
        raise RunFolderError(f"{error}; restore it, {redo}") from None
    try:
        start = _start_from(arrays, meta, config, shape, strategy)
    except (KeyError, ValueError, TypeError, IndexError) as error:
        raise RunFolderError(f"{latest}.npz does not fit this run ({error}); restore it, {redo}") from None
    stored = meta.get("config")
    if stored is not None:
        changed = _changes(stored, stored_settings(config))
        if changed:
            raise RunFolderError(
                f"{out / 'config.json'} differs from the config its checkpoint was made with "
                f"({'; '.join(changed[:3])}); restore config.json, or start a new run in another --out"
            )
    done = start.generation
    last_row = meta.get("last_row")
    if len(rows) == done - 1 and isinstance(last_row, dict) and last_row.get("generation") == done:
        rows = [*rows, last_row]  # the checkpoint's own row: the log was cut (or lost) at it
        notes(f"{out / 'log.jsonl'} lacked generation {done}'s row; restored from the checkpoint")
        cut, mended = False, True
    else:
        mended = False
    if len(rows) < done or any(row.get("generation") != i + 1 for i, row in enumerate(rows[:done])):
        raise RunFolderError(
            f"{out / 'log.jsonl'} holds {min(len(rows), done)} of the {done} generations the checkpoint has "
            f"done, in order; restore log.jsonl, {redo}"
        )
    # A kill between the log write and the checkpoint leaves one extra line: drop it, it is redone.
    start.log, start.rewrite_log = rows[:done], len(rows) != done or cut or mended
    if cut and len(rows) <= done:
        notes(cut_note)
    if len(rows) > done + 1:
        notes(f"{out / 'log.jsonl'} ran {len(rows) - done} generations past the checkpoint; those are redone")
    if start.best_genome is not None:
        try:
            best_meta = load_checkpoint(out / runs.BEST)[1]
            usable = float(best_meta["fitness"]) >= start.best_fitness
        except (FileNotFoundError, ValueError, KeyError, TypeError):
            usable = False
        if not usable:
            start.rebuild_best = True
            how = "" if "best/genome" in arrays else " (with the latest observation statistics: an older checkpoint)"
            notes(f"{out / runs.BEST}.npz was missing or damaged; rebuilt from the latest checkpoint{how}")
    return start


def _start_from(arrays: dict, meta: dict, config, shape, strategy) -> Start:
    """The loop's start from a loaded checkpoint; KeyError/ValueError when its contents do not fit."""
    population, genome = config.strategy.population, shape.genome_size
    for key, expected in (
        ("population", (population, genome)),
        ("fitness", (population,)),
        ("best_genome", (genome,)),
        ("obs_norm/mean", (shape.obs_dim,)),
        ("obs_norm/m2", (shape.obs_dim,)),
    ):
        if arrays[key].shape != expected:
            raise ValueError(f"{key} has shape {arrays[key].shape}, the run needs {expected}")
    generation = int(meta["generation"])
    if generation < 1:
        raise ValueError(f"generation {generation}")
    strategy.load_state_dict(unflatten_state("strategy", arrays, meta["scalars"]))
    obs_norm = runs.obs_norm_from(arrays, shape.obs_dim)
    best_fitness = float(meta["best_fitness"])
    best_genome = arrays["best_genome"] if np.isfinite(best_fitness) else None
    if "best/genome" in arrays:
        best_arrays = {key.removeprefix("best/"): value for key, value in arrays.items() if key.startswith("best/")}
    else:  # written before the best's observation statistics were kept in latest.npz
        best_arrays = {"genome": arrays["best_genome"], **runs.obs_norm_arrays(obs_norm)}
    return Start(
        generation=generation,
        obs_norm=obs_norm,
        best_fitness=best_fitness,
        best_genome=best_genome,
        best_arrays=best_arrays if best_genome is not None else None,
        best_generation=int(meta.get("best_generation", generation)),
        env_steps_total=int(meta["env_steps_total"]),
        wall_total=float(meta["wall_total"]),
    )
