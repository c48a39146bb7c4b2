"""`run.py bench evolve`: a real run paired generation by generation with its replayed physics."""

import dataclasses
import json

import pytest

from tests.helpers import run_cli

pytestmark = pytest.mark.slow


def test_the_paired_run_is_the_real_run(tmp_path):
    """Recording and replaying each generation in between must leave the run itself untouched: its
    log is the plain evolve's, and every generation has its replay of as many env-steps."""
    from benchmarks.throughput import evolve_replay
    from benchmarks.throughput.measure import stolen_seconds
    from benchmarks.throughput.ways import engine_config
    from engine import config as cfg
    from engine import runs
    from engine.evolve import comparable_log, evolve

    task, population, steps, generations = "Hopper-v5", 6, 40, 3
    report = evolve_replay.measure(task, population, 2, steps, generations, seed=3, out=tmp_path / "paired")
    config = cfg.validate(engine_config(task, population, 2, steps, seed=3))
    evolve(dataclasses.replace(config, generations=generations), tmp_path / "plain")
    paired, plain = runs.read_log(tmp_path / "paired"), runs.read_log(tmp_path / "plain")
    assert len(plain) == generations
    assert comparable_log(paired) == comparable_log(plain)
    assert [row["generation"] for row in report["rows"]] == [1, 2, 3]
    for row, logged in zip(report["rows"], paired):
        assert row["env_steps"] == logged["env_steps"] == population * steps  # Hopper autoresets: all steps
        for key in ("engine", "replay", "engine_cpu_us", "replay_cpu_us", "ratio", "cpu_ratio"):
            assert row[key] > 0
        # the attribution's parts: the in-lane physics is a real CPU time, the lanes' other work too
        assert row["physics_in_lanes_over_replay"] > -1.0 and row["lanes_rest_over_replay"] > 0
        assert abs(row["outside_lanes_over_replay"]) < 10
        if stolen_seconds() is not None:  # Linux: the host's steal, from /proc/stat
            assert 0 <= row["engine_steal"] < 1 and 0 <= row["replay_steal"] < 1
    assert report["medians_from_generation"] == 2


def test_bench_evolve_command_and_bad_task(tmp_path):
    path = tmp_path / "report.json"
    out = run_cli(
        "bench", "evolve", "--population", "4", "--steps", "20", "--generations", "2", "--threads", "1",
        "--json", str(path),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "median (2-2)" in out.stdout and "host steal: evolve / replay" in out.stdout
    report = json.loads(path.read_text())
    assert report["task"] == "HalfCheetah-v5" and len(report["rows"]) == 2
    # the medians over generation 2 alone: the interval is its own value
    for key in ("ratio", "cpu_ratio"):
        interval = report["intervals"][key]
        assert interval["n"] == 1 and interval["low"] == interval["high"] == report["rows"][1][key]
    assert "distribution-free intervals over generations 2-2" in out.stdout
    bad = run_cli("bench", "evolve", "--task", "Nope-v0")
    assert bad.returncode == 2
    assert bad.stderr.strip().startswith("error: --task must be one of") and "Traceback" not in bad.stderr
