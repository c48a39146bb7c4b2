"""Experiment suites: tasks x controllers x axis values x seeds, each cell an ordinary run folder.

A spec is a TOML file::

    name = "table2"
    description = "Table 2: the Gymnasium benchmarks"
    tasks = ["Swimmer-v5", "Hopper-v5"]          # task ids; each cell starts from the task's preset
    controllers = ["A", "E", "static"]           # condition names, or tables:
                                                 #   { name = "E-abcd", condition = "E", set = ["policy.rule=abcd"] }
    seeds = 16                                   # a count (seeds 0..15) or a list of seeds
    set = ["policy.dtype=float32"]               # --set overrides for every cell (optional)

    [budget]                                     # the presets' budget, replaced (optional):
    generations = 1000                           #   generations, repeats, population, steps
    repeats = 4

    [axes]                                       # one cell per combination of these values (optional)
    "policy.window" = [1, 2, 4, 10, 20]
    "policy.hebb_hz" = [1, 5, 10, 20]

Cells are `DIR/<task>/<controller>[/<axis values>]/s<seed>`. `run_suite` skips finished cells, resumes
a started one from its checkpoint and starts the rest, so a killed suite started again loses at most
the generation that was running. `Scale` caps or scales a spec's budget (generations, repeats,
population, seeds) for smaller machines.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from engine import config as cfg
from engine._toml import tomllib
from engine.files import read_json, write_json

__all__ = ["Cell", "Scale", "SuiteError", "Suite", "load_spec", "plan", "run_suite"]

BUDGET_KEYS = ("generations", "repeats", "population", "steps")
SPEC_KEYS = ("name", "description", "tasks", "controllers", "seeds", "set", "budget", "axes")


class SuiteError(ValueError):
    """A bad spec, scale or suite folder: a one-line message."""


@dataclass(frozen=True)
class Controller:
    """One named controller of a spec: a condition preset plus --set overrides."""

    name: str
    condition: str
    assignments: tuple[str, ...] = ()


@dataclass(frozen=True)
class Suite:
    """A parsed spec."""

    name: str
    description: str
    tasks: tuple[str, ...]
    controllers: tuple[Controller, ...]
    seeds: tuple[int, ...]
    assignments: tuple[str, ...] = ()
    budget: dict = field(default_factory=dict)
    axes: tuple[tuple[str, tuple], ...] = ()


@dataclass(frozen=True)
class Scale:
    """How a spec's budget is cut for a smaller machine: a factor applied to generations and to the
    number of seeds, or caps on generations, repeats, population and seeds."""

    factor: float | None = None
    caps: dict = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str | None) -> Scale:
        """'0.1' (a factor in (0, 1]) or 'generations=100,repeats=1,seeds=3' (caps)."""
        if text is None or not str(text).strip():
            return cls()
        text = str(text).strip()
        try:
            factor = float(text)
        except ValueError:
            factor = None
        if factor is not None:
            if not (0 < factor <= 1):
                raise SuiteError(f"--scale as a factor must be in (0, 1]; got {text!r}")
            return cls(factor=factor)
        caps = {}
        for part in text.split(","):
            key, sep, value = part.partition("=")
            key = key.strip()
            if not sep or key not in (*BUDGET_KEYS, "seeds") or key == "steps":
                raise SuiteError(
                    f"--scale must be a factor in (0, 1] or caps like generations=100,repeats=1,seeds=3 "
                    f"(keys: generations, repeats, population, seeds); got {text!r}"
                )
            try:
                caps[key] = int(value)
            except ValueError:
                raise SuiteError(f"--scale {key} must be a whole number; got {value.strip()!r}") from None
            if caps[key] < 1:
                raise SuiteError(f"--scale {key} must be >= 1; got {caps[key]}")
        return cls(caps=caps)

    def seeds(self, seeds: tuple[int, ...]) -> tuple[int, ...]:
        if self.factor is not None:
            return seeds[: max(1, math.ceil(len(seeds) * self.factor))]
        return seeds[: self.caps.get("seeds", len(seeds))]

    def apply(self, config: cfg.EvolveConfig) -> cfg.EvolveConfig:
        if self.factor is not None:
            return dataclasses.replace(config, generations=max(1, round(config.generations * self.factor)))
        strategy = config.strategy
        if "population" in self.caps:
            strategy = dataclasses.replace(strategy, population=min(strategy.population, self.caps["population"]))
        return cfg.validate(
            dataclasses.replace(
                config,
                generations=min(config.generations, self.caps.get("generations", config.generations)),
                repeats=min(config.repeats, self.caps.get("repeats", config.repeats)),
                strategy=strategy,
            )
        )

    def describe(self) -> str:
        if self.factor is not None:
            return f"x{self.factor:g} (generations and seeds)"
        return ", ".join(f"{k} <= {v}" for k, v in self.caps.items()) or "none"


@dataclass(frozen=True)
class Cell:
    """One run of a suite."""

    task: str
    controller: str
    axes: tuple[tuple[str, Any], ...]
    seed: int
    config: cfg.EvolveConfig
    path: Path

    @property
    def label(self) -> str:
        axes = f" {axes_label(self.axes)}" if self.axes else ""
        return f"{self.task} {self.controller}{axes} s{self.seed}"

    @property
    def env_steps(self) -> int:
        """Env-steps of the whole run (terminations in episode mode "stop" only shorten it)."""
        c = self.config
        return c.generations * c.strategy.population * c.repeats * c.task.steps


def _toml_value(value: Any) -> str:
    """A value as --set writes it (TOML), e.g. [32, 32] or "none"."""
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def axes_label(axes) -> str:
    """'window=10,hebb_hz=5' (the last part of each key; lists as 32x32): a cell's folder name."""
    parts = []
    for key, value in axes:
        shown = (
            "x".join(map(str, value))
            if isinstance(value, list)
            else f"{value:g}"
            if isinstance(value, float)
            else value
        )
        parts.append(f"{key.split('.')[-1]}={shown}")
    return ",".join(parts)


def _strings(spec: dict, key: str, where: str) -> tuple[str, ...]:
    value = spec.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SuiteError(f"{where}: {key} must be a list of strings; got {value!r}")
    return tuple(value)


def parse_spec(spec: dict, where: str = "spec") -> Suite:
    """A Suite from the spec's TOML data; SuiteError naming the key otherwise."""
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise SuiteError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(SPEC_KEYS)}")
    tasks = _strings(spec, "tasks", where)
    if not tasks:
        raise SuiteError(f"{where}: tasks must name at least one task")
    controllers = []
    raw = spec.get("controllers", [])
    if not isinstance(raw, list) or not raw:
        raise SuiteError(f"{where}: controllers must be a non-empty list of conditions or tables")
    for entry in raw:
        if isinstance(entry, str):
            controllers.append(Controller(entry, entry))
        elif isinstance(entry, dict) and set(entry) <= {"name", "condition", "set"} and "condition" in entry:
            sets = _strings(entry, "set", f"{where}: controller {entry.get('name', entry['condition'])!r}")
            controllers.append(Controller(str(entry.get("name", entry["condition"])), str(entry["condition"]), sets))
        else:
            raise SuiteError(f"{where}: a controller is a condition name or {{name, condition, set}}; got {entry!r}")
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise SuiteError(f"{where}: controller names must differ; got {names}")
    seeds = spec.get("seeds", 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
        seeds = tuple(range(seeds))
    elif isinstance(seeds, list) and seeds and all(isinstance(s, int) and s >= 0 for s in seeds):
        seeds = tuple(seeds)
    else:
        raise SuiteError(f"{where}: seeds must be a count >= 1 or a list of seeds >= 0; got {seeds!r}")
    budget = spec.get("budget", {})
    if not isinstance(budget, dict) or set(budget) - set(BUDGET_KEYS):
        raise SuiteError(f"{where}: budget keys are {', '.join(BUDGET_KEYS)}; got {budget!r}")
    axes = spec.get("axes", {})
    if not isinstance(axes, dict) or not all(isinstance(v, list) and v for v in axes.values()):
        raise SuiteError(f"{where}: axes must map config keys to non-empty lists of values; got {axes!r}")
    return Suite(
        name=str(spec.get("name", "suite")),
        description=str(spec.get("description", "")),
        tasks=tasks,
        controllers=tuple(controllers),
        seeds=seeds,
        assignments=_strings(spec, "set", where),
        budget=dict(budget),
        axes=tuple((k, tuple(v)) for k, v in axes.items()),
    )


def load_spec(path: str | Path) -> Suite:
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        raise SuiteError(f"spec {str(path)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise SuiteError(f"spec {str(path)!r} is not valid TOML: {error}") from None
    return parse_spec(data, str(path))


def _folder(text: str) -> str:
    return text.replace("/", "-")


def plan(suite: Suite, out: Path, scale: Scale | None = None, threads: int | None = None) -> list[Cell]:
    """Every cell of the suite, its config resolved (preset, controller, axes, seed, budget, scale)."""
    scale = scale or Scale()
    out = Path(out)
    budget_layer: dict = {}
    for key, value in suite.budget.items():
        if key == "population":
            budget_layer.setdefault("strategy", {})["population"] = value
        elif key == "steps":
            budget_layer.setdefault("task", {})["steps"] = value
        else:
            budget_layer[key] = value
    if threads is not None:
        budget_layer["threads"] = threads
    axis_keys = [k for k, _ in suite.axes]
    combos = list(itertools.product(*(values for _, values in suite.axes))) if suite.axes else [()]
    cells = []
    for task in suite.tasks:
        for controller in suite.controllers:
            for combo in combos:
                axes = tuple(zip(axis_keys, combo))
                axis_sets = tuple(f"{k}={_toml_value(v)}" for k, v in axes)
                for seed in scale.seeds(suite.seeds):
                    try:
                        config = cfg.resolve(
                            task=task,
                            condition=controller.condition,
                            options={**budget_layer, "seed": seed},
                            assignments=suite.assignments + controller.assignments + axis_sets,
                        )
                        config = scale.apply(config)
                    except cfg.ConfigError as error:
                        raise SuiteError(f"{task} {controller.name} {axes_label(axes)}: {error}") from None
                    path = out / _folder(task) / _folder(controller.name)
                    if axes:
                        path = path / axes_label(axes)
                    cells.append(Cell(task, controller.name, axes, seed, config, path / f"s{seed}"))
    return cells


def cell_state(cell: Cell) -> str:
    """ "done", "started" or "new"."""
    if not (cell.path / "config.json").exists():
        return "new"
    summary = cell.path / "summary.json"
    if summary.exists():
        data = read_json(summary)
        if data.get("finished") and data.get("generations", 0) >= cell.config.generations:
            return "done"
    return "started"


def check_cell_folder(cell: Cell) -> None:
    """A started cell's stored config must be the planned one (its length aside)."""
    from engine import runs

    stored = cfg.to_dict(runs.read_config(cell.path))
    planned = cfg.to_dict(cell.config)
    stored.pop("generations"), planned.pop("generations")
    differing = cfg.differing_keys(stored, planned)
    if differing:
        raise SuiteError(
            f"{cell.path} holds a run with other settings ({', '.join(differing)}) than the spec asks for; "
            "use another --out or the spec and --scale it was made with"
        )


def write_index(out: Path, suite: Suite, cells: list[Cell], scale: Scale, spec_path: Path | None) -> None:
    """DIR/suite.json: the spec, the scale and every cell (its folder, labels, budget)."""
    write_json(
        Path(out) / "suite.json",
        {
            "name": suite.name,
            "description": suite.description,
            "spec": None if spec_path is None else str(spec_path),
            "scale": scale.describe(),
            "cells": [
                {
                    "task": c.task,
                    "controller": c.controller,
                    "axes": {k: v for k, v in c.axes},
                    "seed": c.seed,
                    "path": str(c.path.relative_to(out)),
                    "generations": c.config.generations,
                    "env_steps": c.env_steps,
                }
                for c in cells
            ],
        },
    )


def run_suite(
    cells: list[Cell],
    on_cell: Callable[[int, Cell, str], None] | None = None,
    on_generation: Callable[[Cell, Any], None] | None = None,
) -> list[dict]:
    """Run the cells one after the other in this process: finished ones are skipped, a started one
    resumes from its checkpoint. Returns each cell's summary."""
    from engine.evolve import evolve

    for cell in cells:
        if cell_state(cell) != "new":
            check_cell_folder(cell)
    summaries = []
    for index, cell in enumerate(cells):
        state = cell_state(cell)
        if on_cell is not None:
            on_cell(index, cell, state)
        if state == "done":
            summaries.append(read_json(cell.path / "summary.json"))
            continue
        printer = None if on_generation is None else (lambda progress, cell=cell: on_generation(cell, progress))
        summaries.append(evolve(cell.config, cell.path, resume=state == "started", on_generation=printer))
    return summaries


def measured_rates(cells: list[Cell], probe: bool = True) -> dict[str, float]:
    """Env-steps/s per task on this machine: the median over the logs of the suite's started cells,
    else (probe) a short evaluation of that task's first cell (`probe_rate`)."""
    import statistics

    from engine import runs

    rates: dict[str, list[float]] = {}
    for cell in cells:
        if (cell.path / "log.jsonl").exists():
            rows = runs.read_log(cell.path)
            rates.setdefault(cell.task, []).extend(r["env_steps_per_s"] for r in rows[1:] if r.get("env_steps_per_s"))
    out = {task: statistics.median(values) for task, values in rates.items() if values}
    if probe:
        for cell in cells:
            if cell.task not in out:
                out[cell.task] = probe_rate(cell.config)
    return out


def probe_rate(config: cfg.EvolveConfig) -> float:
    """Env-steps/s of one 100-step evaluation of `config`'s population x repeats simulations (at most
    1024 of them), its kernels compiled and its simulations warmed up by a first one."""
    import numpy as np

    from engine.evaluate import Evaluator
    from engine.normalization import RunningNorm

    population = max(2, min(config.strategy.population, 1024 // config.repeats))
    config = dataclasses.replace(config, task=dataclasses.replace(config.task, steps=100))
    evaluator = Evaluator(config, population)
    try:
        genomes = np.random.default_rng(0).uniform(-1, 1, (population, evaluator.genome_size))
        norm = RunningNorm(evaluator.obs_dim)
        evaluator.evaluate(genomes, 0, norm)  # warm
        started = time.perf_counter()
        result = evaluator.evaluate(genomes, 1, norm)
        return result.env_steps / max(time.perf_counter() - started, 1e-9)
    finally:
        evaluator.close()


def _run_cell(config: dict, path: str, threads: int) -> dict:
    """A cell on a Ray worker: start or resume its run folder (a retry after a lost worker resumes)."""
    import kernels
    from engine.evolve import evolve

    if not kernels.is_initialized():
        kernels.init(threads=threads)
    resume = (Path(path) / "config.json").exists()
    return evolve(cfg.from_dict(config), Path(path), resume=resume)


def run_suite_ray(
    cells: list[Cell], address: str | None, threads: int, on_done: Callable[[Cell, dict], None] | None = None
) -> list[dict]:
    """Run the cells concurrently as Ray tasks, each on `threads` CPUs of a worker (as many at once as
    the cluster's CPUs allow). A task whose worker dies is retried and resumes its run folder from the
    last checkpoint, so a lost worker costs its cell's current generation. The run folders must be
    reachable from the workers (this machine, or a shared file system)."""
    from engine.backends import BackendError
    from engine.backends.ray_backend import RayBackend

    backend = RayBackend(address)
    backend.connect()
    ray = backend._ray
    try:
        task = ray.remote(num_cpus=threads, max_retries=3)(_run_cell)
        pending = {task.remote(cfg.to_dict(c.config), str(c.path), threads): c for c in cells}
        summaries = []
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ref)
            try:
                summary = ray.get(ref)
            except ray.exceptions.RayTaskError as error:
                raise error.as_instanceof_cause() from None
            except Exception as error:  # retries exhausted: the worker kept dying
                raise BackendError(f"{cell.label} failed on Ray ({type(error).__name__})") from None
            summaries.append(summary)
            if on_done is not None:
                on_done(cell, summary)
        return summaries
    finally:
        backend.close()
