"""Evolution end to end: Swimmer learns, the grid, the baselines."""

import json

import numpy as np
import pytest

from engine import config as cfg
from engine import runs
from engine.evolve import evolve
from tests.helpers import run_cli

pytestmark = pytest.mark.slow  # subprocesses / long end-to-end runs: `pytest -m "not slow"` skips them


def small_config(**overrides):
    options = {"generations": 3, "repeats": 1, "threads": 1, "strategy": {"population": 8}, "task": {"steps": 40}}
    for key, value in overrides.items():
        if isinstance(value, dict):
            options.setdefault(key, {}).update(value)
        else:
            options[key] = value
    return cfg.resolve(
        task=options.pop("task_id", "Swimmer-v5"), condition=options.pop("condition", "E"), options=options
    )


def test_swimmer_learns_within_a_few_generations(tmp_path):
    config = small_config(generations=12, threads=0, strategy={"population": 32}, task={"steps": 200})
    evolve(config, tmp_path / "run")
    log = runs.read_log(tmp_path / "run")
    early = np.mean([row["mean_fitness"] for row in log[:2]])
    late = np.mean([row["mean_fitness"] for row in log[-2:]])
    assert late > early + 10, (early, late)


def test_tiny_grid_writes_table_and_heatmap(tmp_path):
    out = tmp_path / "grid"
    result = run_cli(
        "evolve",
        "--grid",
        "--task",
        "Swimmer-v5",
        "--condition",
        "E",
        "--generations",
        "2",
        "--population",
        "16",
        "--repeats",
        "1",
        "--steps",
        "30",
        "--threads",
        "1",
        "--grid-windows",
        "1,10",
        "--grid-hz",
        "5,25",
        "--out",
        str(out),
        "--quiet",
    )
    assert result.returncode == 0, result.stderr
    cells = json.loads((out / "grid.json").read_text())["cells"]
    assert len(cells) == 4 and all((out / c["run_dir"] / "summary.json").exists() for c in cells)
    taus = {c["hebb_hz"]: runs.read_config(out / c["run_dir"]).policy.hebb_hz for c in cells}
    assert taus == {5.0: 5.0, 25.0: 25.0}
    table = (out / "grid.csv").read_text().splitlines()
    assert table[0] == "window,5Hz,25Hz" and len(table) == 3
    assert "| M \\ f_hebb |" in (out / "grid.md").read_text()
    assert (out / "heatmap.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("condition", ["static", "static-bias", "gru"])
def test_baselines_evolve_end_to_end(condition, tmp_path):
    summary = evolve(small_config(condition=condition, generations=2), tmp_path / condition)
    assert summary["finished"] and summary["best_fitness"] is not None
