"""The run folder: its files, determinism, a killed run resumed, the length changed on resume."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from engine import config as cfg
from engine import runs
from engine.evolve import comparable_log, evolve
from tests.helpers import ROOT, run_cli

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


# -- runs ------------------------------------------------------------------------------------------
def test_a_config_with_an_infinite_range_reads_back(tmp_path):
    # Hopper's preset has healthy_z_range = [0.7, inf]: config.json stores inf in the one JSON
    # convention of engine.files, and every command that opens the folder reads it back as inf
    from engine.files import write_json

    config = cfg.resolve(task="Hopper-v5", condition="E")
    assert config.task.kwargs["healthy_z_range"][1] == float("inf")
    (tmp_path / "run").mkdir()
    write_json(tmp_path / "run" / "config.json", runs.config_json(config))
    assert "Infinity" not in (tmp_path / "run" / "config.json").read_text()
    assert runs.read_config(tmp_path / "run") == config


def test_run_folder_contents_and_determinism(tmp_path):
    config = small_config()
    first = evolve(config, tmp_path / "a")
    evolve(config, tmp_path / "b")
    log_a, log_b = runs.read_log(tmp_path / "a"), runs.read_log(tmp_path / "b")
    assert len(log_a) == 3
    for key in (
        "generation",
        "best_fitness",
        "mean_fitness",
        "median_fitness",
        "best_so_far",
        "sigma_mean",
        "env_steps",
        "wall_s",
        "env_steps_per_s",
    ):
        assert key in log_a[0]
    assert comparable_log(log_a) == comparable_log(log_b)
    run = runs.load_run(tmp_path / "a")
    np.testing.assert_array_equal(run.best_genome, runs.load_run(tmp_path / "b").best_genome)
    assert run.best_fitness == first["best_fitness"] == max(r["best_fitness"] for r in log_a)
    assert run.population.shape == (8, 5 * (8 * 16 + 16 * 2)) and run.obs_norm.count > 0
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["finished"]
    other = evolve(small_config(seed=1), tmp_path / "c")
    assert other["best_fitness"] != first["best_fitness"]


def test_existing_run_folder_needs_resume(tmp_path):
    evolve(small_config(generations=1), tmp_path / "run")
    result = run_cli("evolve", "--out", str(tmp_path / "run"), "--generations", "1", timeout=120)
    assert result.returncode == 2 and "--resume" in result.stderr


def test_sigkill_then_resume_matches_an_uninterrupted_run(tmp_path):
    args = [
        "evolve",
        "--task",
        "Swimmer-v5",
        "--condition",
        "E",
        "--generations",
        "8",
        "--population",
        "16",
        "--repeats",
        "1",
        "--steps",
        "150",
        "--threads",
        "1",
        "--quiet",
    ]
    reference = run_cli(*args, "--out", str(tmp_path / "whole"))
    assert reference.returncode == 0, reference.stderr
    killed_dir = tmp_path / "killed"
    process = subprocess.Popen(
        [sys.executable, "run.py", *args, "--out", str(killed_dir)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while len(runs.read_log(killed_dir)) < 3 and time.time() < deadline and process.poll() is None:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    done = len(runs.read_log(killed_dir))
    assert 3 <= done < 8, f"the run was not killed mid-way ({done} generations logged)"
    resumed = run_cli(*args, "--out", str(killed_dir), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert comparable_log(runs.read_log(killed_dir)) == comparable_log(runs.read_log(tmp_path / "whole"))
    np.testing.assert_array_equal(runs.load_run(killed_dir).best_genome, runs.load_run(tmp_path / "whole").best_genome)


def test_resume_may_lengthen_or_shorten_a_run(tmp_path):
    import dataclasses

    config = small_config(generations=2)
    evolve(config, tmp_path / "run")
    longer = evolve(dataclasses.replace(config, generations=4), tmp_path / "run", resume=True)
    assert longer["generations"] == 4 and len(runs.read_log(tmp_path / "run")) == 4
    assert runs.read_config(tmp_path / "run").generations == 4
    shorter = evolve(dataclasses.replace(config, generations=3), tmp_path / "run", resume=True)
    assert shorter["finished"] and len(runs.read_log(tmp_path / "run")) == 4  # nothing is undone
    evolve(dataclasses.replace(config, generations=4), tmp_path / "whole")
    assert comparable_log(runs.read_log(tmp_path / "run")) == comparable_log(runs.read_log(tmp_path / "whole"))


def test_run_folders_record_what_made_them_and_are_readable_by_the_group(tmp_path):
    import json
    import os
    from importlib import metadata

    from engine.evolve import evolve

    config = small_config(generations=1)
    evolve(config, tmp_path / "run")
    stored = json.loads((tmp_path / "run" / "config.json").read_text())["provenance"]
    assert stored["versions"]["mujoco"] == metadata.version("mujoco")
    assert stored["versions"]["taichi"] == metadata.version("taichi")
    assert stored["threads"] == 1 and stored["cpus"] >= 1
    assert stored["git_commit"] is None or len(stored["git_commit"]) == 40
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["provenance"]["versions"] == stored["versions"]
    assert runs.read_config(tmp_path / "run") == config  # provenance is a record, not a setting
    umask = os.umask(0)
    os.umask(umask)
    for path in (tmp_path / "run").rglob("*"):
        if path.is_file():
            assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path
