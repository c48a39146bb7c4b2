"""Experiment suites: specs, cells, scaling, dry runs, a killed suite skipped and resumed, Ray."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from engine import runs
from engine import suite as st
from engine.evolve import comparable_log
from tests.helpers import ON_THE_RAY_WORKER, ROOT, run_cli

SPEC = """
name = "tiny"
tasks = ["Swimmer-v5"]
controllers = ["E", { name = "E-abcd", condition = "E", set = ["policy.rule=\\"abcd\\""] }]
seeds = [3, 4]
set = ["threads=1"]
[budget]
generations = 4
population = 8
repeats = 1
steps = 60
[axes]
"policy.window" = [1, 10]
"""


def write_spec(tmp_path, text=SPEC):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_cells_are_the_product_and_each_config_is_its_preset_with_the_overrides(tmp_path):
    cells = st.plan(st.load_spec(write_spec(tmp_path)), tmp_path / "out")
    assert len(cells) == 1 * 2 * 2 * 2
    labels = [c.label for c in cells]
    assert labels[0] == "Swimmer-v5 E window=1 s3" and labels[-1] == "Swimmer-v5 E-abcd window=10 s4"
    cell = cells[-1]
    assert cell.path == tmp_path / "out" / "Swimmer-v5" / "E-abcd" / "window=10" / "s4"
    c = cell.config
    assert (c.policy.rule, c.policy.window, c.seed, c.generations, c.strategy.population) == ("abcd", 10, 4, 4, 8)
    assert c.init_weights == "per-slot" and c.task.episode == "reset"  # the Swimmer preset underneath
    assert cell.env_steps == 4 * 8 * 1 * 60
    # the budget cut for small machines: a factor (generations and seeds) or caps
    halved = st.plan(st.load_spec(write_spec(tmp_path)), tmp_path / "out", st.Scale.parse("0.5"))
    assert len(halved) == 4 and {c.config.generations for c in halved} == {2} and {c.seed for c in halved} == {3}
    capped = st.plan(st.load_spec(write_spec(tmp_path)), tmp_path / "out", st.Scale.parse("generations=3,seeds=1"))
    assert {c.config.generations for c in capped} == {3} and {c.seed for c in capped} == {3}


@pytest.mark.parametrize(
    "text,needle",
    [
        ('tasks = ["Swimmer-v5"]\ncontrollers = ["E"]\nseedz = 2', "seedz"),
        ('tasks = ["Swimmer-v5"]\ncontrollers = ["Z"]', "condition must be one of"),
        ('tasks = ["Nope-v5"]\ncontrollers = ["E"]', "task.id"),
        ('tasks = ["Swimmer-v5"]\ncontrollers = ["E"]\nseeds = 0', "seeds"),
        ('tasks = ["Swimmer-v5"]\ncontrollers = ["E"]\n[budget]\ngenerationz = 3', "budget"),
        ('tasks = ["Swimmer-v5"]\ncontrollers = ["E"]\nset = ["policy.windw=3"]', "policy.windw"),
        ("tasks = [", "not valid TOML"),
    ],
)
def test_a_bad_spec_is_one_line_and_exit_code_2(tmp_path, text, needle):
    result = run_cli("suite", str(write_spec(tmp_path, text)), "--out", str(tmp_path / "out"), "--dry-run")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in result.stderr


def test_bad_scale_is_one_line():
    for bad in ("0", "1.5", "generations=0", "steps=3", "generatoins=3"):
        with pytest.raises(st.SuiteError):
            st.Scale.parse(bad)


@pytest.mark.slow
def test_a_killed_suite_skips_finished_cells_and_resumes_the_unfinished_one(tmp_path):
    spec = write_spec(tmp_path)
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert run_cli("suite", str(spec), "--out", str(whole), "--quiet").returncode == 0
    dry = run_cli("suite", str(spec), "--out", str(whole), "--dry-run")
    assert dry.returncode == 0 and dry.stdout.count(" done ") == 8 and "0:00:00 left" in dry.stdout
    cells = st.plan(st.load_spec(spec), killed)
    process = subprocess.Popen(
        [sys.executable, "run.py", "suite", str(spec), "--out", str(killed), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    victim = cells[2].path  # kill while the third cell is half-way
    deadline = time.time() + 240
    while len(runs.read_log(victim)) < 2 and time.time() < deadline and process.poll() is None:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert 2 <= len(runs.read_log(victim)) < 4, "the suite was not killed inside its third cell"
    finished = {c.path: (c.path / "log.jsonl").stat().st_mtime_ns for c in cells[:2]}
    assert [st.cell_state(c) for c in cells[:4]] == ["done", "done", "started", "new"]
    again = run_cli("suite", str(spec), "--out", str(killed))
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("skip (done)") == 2 and again.stdout.count(": resume ->") == 1
    for path, mtime in finished.items():
        assert (path / "log.jsonl").stat().st_mtime_ns == mtime  # not run again
    for cell in cells:
        mirror = whole / cell.path.relative_to(killed)
        assert comparable_log(runs.read_log(cell.path)) == comparable_log(runs.read_log(mirror)), cell.label
        np.testing.assert_array_equal(runs.load_run(cell.path).best_genome, runs.load_run(mirror).best_genome)
    index = json.loads((killed / "suite.json").read_text())
    assert len(index["cells"]) == 8 and index["cells"][2]["path"] == "Swimmer-v5/E/window=10/s3"
    # shorter is fine (every cell is done), other settings in the same folder are refused in one line
    shorter = run_cli("suite", str(spec), "--out", str(killed), "--scale", "generations=2")
    assert shorter.returncode == 0 and shorter.stdout.count("skip (done)") == 8
    other = write_spec(tmp_path, SPEC.replace("population = 8", "population = 6"))
    refused = run_cli("suite", str(other), "--out", str(killed))
    assert refused.returncode == 2 and "strategy.population" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@ON_THE_RAY_WORKER
def test_ray_runs_the_cells_concurrently_with_the_local_logs(tmp_path):
    pytest.importorskip("ray")
    spec = write_spec(tmp_path)
    local = run_cli("suite", str(spec), "--out", str(tmp_path / "local"), "--scale", "seeds=1", "--quiet")
    assert local.returncode == 0, local.stderr
    result = run_cli(
        "suite", str(spec), "--out", str(tmp_path / "ray"), "--scale", "seeds=1", "--backend", "ray", timeout=600
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("done Swimmer-v5") == 4
    for cell in st.plan(st.load_spec(spec), tmp_path / "ray", st.Scale.parse("seeds=1")):
        mirror = tmp_path / "local" / cell.path.relative_to(tmp_path / "ray")
        assert comparable_log(runs.read_log(cell.path)) == comparable_log(runs.read_log(mirror)), cell.label
