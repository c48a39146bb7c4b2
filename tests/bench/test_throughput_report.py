"""`run.py bench` (throughput): the report, its JSON, bad options, MuJoCo's counters."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import ROOT, run_cli


@pytest.mark.slow
def test_bench_command_writes_the_report_as_json(tmp_path):
    path = tmp_path / "report.json"
    out = subprocess.run(
        [
            sys.executable,
            "run.py",
            "bench",
            "--populations",
            "4,6",
            "--threads",
            "1,2",
            "--steps",
            "4",
            "--slow-steps",
            "3",
            "--repeats",
            "1",
            "--slow-max-population",
            "4",
            "--no-startup",
            "--json",
            str(path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "b/a" in out.stdout and "command: python run.py bench" in out.stdout
    report = json.loads(path.read_text())
    rows = report["rows"]
    assert [(row["P"], row["threads"]) for row in rows] == [(4, 1), (4, 2), (6, 1), (6, 2)]
    for row in rows:
        for key in (
            "physics",
            "physics_same_actions",
            "engine",
            "b_over_a",
            "b_over_a_same",
            "engine_us_per_individual_step",
        ):
            assert isinstance(row[key], float) and row[key] > 0, (key, row)
        slow = row["P"] <= 4
        for key in ("reference", "older", "b_over_c", "b_over_d"):
            assert (isinstance(row[key], float) and row[key] > 0) if slow else row[key] is None, (key, row)
        split = row["engine_cpu_split"]
        assert {"physics", "pool_obs_reward", "kernel", "setup", "engine_rest", "gil_held", "gil_released"} <= set(
            split
        )
        assert split["physics"] > 0 and split["kernel"] > 0 and split["setup"] > 0, split
        # the lanes' time is all either GIL-held or MuJoCo's own stepping
        assert split["gil_held"] > 0 and split["gil_released"] > 0, split
        assert all(0 < share < 1 for share in split["gil_share_per_lane"]), split
        if sys.platform == "linux":  # the process CPU split by thread (from /proc)
            for kind in ("physics", "replay", "engine"):
                parts = row["cpu_by_thread"][kind]
                # /proc counts in ticks of 10 ms: a 4-step rollout may show none in a thread
                assert set(parts) == {"lanes", "outside_lanes", "ended_threads"}, parts
                assert min(parts.values()) >= 0 and sum(parts.values()) > 0, (kind, parts)
        loop = row["loop_work"]
        assert loop["seconds_first"] > 0 and loop["seconds_late"] > 0 and loop["late_rows"] == 1000, loop
        counters = row["physics_counters"]
        assert set(counters) == {"random", "engine"} and all(c["nefc"] >= 0 for c in counters.values())
        # one round: the interval is that round's ratio itself, of coverage 0
        for key in ("b_over_a_same", "cpu_engine_over_replay"):
            interval = row["intervals"][key]
            assert interval["n"] == 1 and interval["low"] == interval["high"] == pytest.approx(row[key]), interval
    assert [m["P"] for m in report["memory"]] == [4, 6] and all(m["peak_rss_mib"] > 0 for m in report["memory"])
    assert report["process_peak_rss_mib"] > 0 and "VmHWM" in report["memory_method"]
    assert "the medians' distribution-free intervals over the rounds (x(1)..x(1) of 1" in out.stdout
    assert report["startup"] is None
    if sys.platform == "linux":  # the host's steal over the run, from /proc/stat
        assert 0 <= report["host_steal"] < 1 and "host steal: the hypervisor took" in out.stdout
    assert not [p for p in tmp_path.iterdir() if p.name != "report.json"]


@pytest.mark.parametrize("n", [3, 5, 9, 11, 20])
def test_the_median_interval_covers_the_median_as_often_as_it_says(n):
    """Draws of a skewed distribution (a lognormal, median 1): the share of n-draw intervals that hold
    the true median is the coverage claimed, and no interval is narrower than one that claims less."""
    from benchmarks.throughput.measure import median_interval

    rng = np.random.default_rng()
    trials = 4000
    draws = rng.lognormal(0.0, 0.5, (trials, n))
    intervals = [median_interval(row) for row in draws]
    coverage = intervals[0]["coverage"]
    assert all(i["coverage"] == coverage and i["low"] <= i["high"] for i in intervals)
    assert coverage >= 0.9 or intervals[0]["k"] == 1  # the range, where nothing narrower reaches 90 %
    held = np.mean([i["low"] <= 1.0 <= i["high"] for i in intervals])
    # binomial standard error of the share at 4000 trials: <= 0.008
    assert abs(held - coverage) < 0.035, (n, held, coverage)
    assert median_interval([]) is None
    assert median_interval([2.0, 1.0, 3.0]) == {"low": 1.0, "high": 3.0, "coverage": 0.75, "n": 3, "k": 1}


@pytest.mark.slow
def test_bench_kernels_still_runs():
    out = subprocess.run(
        [sys.executable, "run.py", "bench", "kernels", "--populations", "4", "--steps", "2", "--repeats", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "ratio" in out.stdout


@pytest.mark.slow
def test_bench_bad_threads_is_one_line_error():
    out = subprocess.run(
        [sys.executable, "run.py", "bench", "--threads", "0"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2
    assert out.stderr.strip().startswith("error: --threads") and "Traceback" not in out.stderr


@pytest.mark.parametrize("task_id", ["HalfCheetah-v5", "Ant-v5"])  # the batch, DataSimulations
def test_physics_counters_are_mujocos_own(task_id):
    """The bench's contact / constraint / solver-iteration means equal plain MjData stepping."""
    import mujoco

    from benchmarks.throughput.ways import ACTION_BATCHES, Physics, count_physics

    physics = Physics(task_id, 3, 1, 30, seed=5, kwargs={})
    try:
        counts = count_physics(physics)
        pool = physics.split.pools[0]
        pool.reset(np.arange(3) + 5)  # the state count_physics started from
        qpos, qvel = pool.sims.qpos.copy(), pool.sims.qvel.copy()
        model = pool.models[0]
        sums = dict(ncon=0.0, nefc=0.0, solver_niter=0.0)
        for i in range(3):
            data = mujoco.MjData(model)
            data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
            mujoco.mj_forward(model, data)
            for t in range(30):
                data.ctrl[:] = physics.actions[0][t % ACTION_BATCHES][i]
                mujoco.mj_step(model, data, nstep=pool.task.frame_skip)
                sums["ncon"] += data.ncon
                sums["nefc"] += data.nefc
                sums["solver_niter"] += data.solver_niter[0]
    finally:
        physics.close()
    for name, total in sums.items():
        assert counts[name] == pytest.approx(total / 90), name
    assert counts["ncon"] > 0  # the cheetah touches the floor


@pytest.mark.slow
def test_bench_evaluates_an_evolved_population(tmp_path):
    """--genomes-from: (b) rolls out a run's latest population with its observation statistics;
    a folder of another task or population size is refused in one line."""
    from engine import config as cfg
    from engine.evolve import evolve

    run = tmp_path / "run"
    config = cfg.resolve(
        task="Swimmer-v5",
        condition="E",
        options={"generations": 2, "repeats": 1, "threads": 1, "strategy": {"population": 4}, "task": {"steps": 20}},
    )
    evolve(config, run)
    base = [sys.executable, "run.py", "bench", "--task", "Swimmer-v5", "--threads", "1", "--steps", "4"]
    base += ["--repeats", "1", "--slow-max-population", "1", "--no-memory", "--no-startup", "--genomes-from", str(run)]
    path = tmp_path / "report.json"
    out = subprocess.run([*base, "--populations", "4", "--json", str(path)], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert f"the evolved population of {run}" in out.stdout
    report = json.loads(path.read_text())
    assert report["settings"]["genomes_from"] == str(run) and report["rows"][0]["engine"] > 0
    refusals = (
        (["--populations", "6"], "holds 4 genomes"),
        (["--populations", "4", "--task", "Hopper-v5"], "a run of"),
    )
    for extra, expected in refusals:
        command = [*base, *extra]
        bad = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
        lines = bad.stderr.strip().splitlines()
        assert bad.returncode == 2 and len(lines) == 1 and expected in lines[0], bad.stderr


def test_lane_balance_times_every_lane_of_every_evaluation(capsys):
    """benchmarks.lane_balance: a row per evaluation, each lane's wall at least its CPU share of it
    and no longer than the evaluation, the two idle shares within [0, 1)."""
    from benchmarks import lane_balance

    rows = lane_balance.measure("Swimmer-v5", population=6, steps=20, evaluations=2, threads=2)
    assert len(rows) == 2
    for row in rows:
        assert len(row["lanes"]) == 2
        for lane in row["lanes"]:
            assert 0 < lane["cpu"] and 0 < lane["wall"] <= row["wall"]
        assert 0 <= row["idle_at_end"] < 1 and 0 <= row["waiting_in_lanes"] < 1
    lane_balance.main(["--task", "Swimmer-v5", "--population", "4", "--steps", "5", "--evaluations", "1"])
    out = capsys.readouterr().out
    assert "evaluation 1:" in out and "lane 1:" in out and "idle at the end" in out


def test_physics_threads_pairs_the_same_evaluations_in_every_lane_layout(capsys):
    """benchmarks.physics_threads: every layout's evaluator timed every evaluation (lanes of 150
    split into two pools by default, one pool on one or two threads otherwise), the paired ratios'
    medians inside their ranges, the warm-up left out."""
    from benchmarks import physics_threads

    result = physics_threads.measure("Hopper-v5", population=150, repeats=2, steps=6, evaluations=3, threads=2)
    assert result["lanes"] == [150, 150]
    assert result["pools"] == {"parts": [(2, 1)] * 2, "one": [(1, 1)] * 2, "two": [(1, 2)] * 2}
    assert all(len(t) == 3 and min(min(x) for x in t) > 0 for t in result["times"].values())
    s = physics_threads.summary(result["times"])
    assert s["pairs"] == 2 and np.allclose(s["parts"]["ratio"], 1.0)
    for key in ("one", "two"):
        assert np.all(s[key]["low"] <= s[key]["ratio"]) and np.all(s[key]["ratio"] <= s[key]["high"])
    physics_threads.main(["--task", "Swimmer-v5", "--population", "4", "--steps", "5", "--evaluations", "2"])
    out = capsys.readouterr().out
    assert "over the default, 1 pair:" in out and "returns identical" in out


def test_lane_profile_sections_add_up_to_the_lane(capsys):
    """benchmarks.lane_profile: every section non-negative, physics and the kernel present, the
    sections summing to the lane's whole run, the warm kernel timed, also after each idle gap, and
    `_get_obs` after the physics and again; main prints every section."""
    from benchmarks import lane_profile

    # a task on the hooks (the Gymnasium tasks' fused steps leave _get_obs and _get_reward untimed)
    result = lane_profile.measure("han/VelocityCheetah-v0", sims=4, steps=30, rounds=1, kernel_steps=8)
    s = result["sections"]
    assert set(s) == {key for key, _ in lane_profile.SECTIONS} | {"all"}
    assert s["physics"] > 0 and s["kernel"] > 0 and s["observation"] > 0 and s["reward"] > 0
    assert all(s[key] >= 0 for key in s), s
    parts = sum(s[key] for key, _ in lane_profile.SECTIONS)
    assert abs(parts - s["all"]) <= 1e-6 * s["all"]
    assert 0 < result["lane_steps"] <= 30 and result["kernel_warm"] > 0
    assert tuple(result["kernel_after_gap"]) == lane_profile.GAPS_MS
    assert all(us > 0 for us in result["kernel_after_gap"].values())
    assert result["observation_after_physics"] > 0 and result["observation_again"] > 0
    lane_profile.main(["--task", "Swimmer-v5", "--sims", "2", "--steps", "5", "--rounds", "1", "--kernel-steps", "4"])
    out = capsys.readouterr().out
    assert all(label in out for _, label in lane_profile.SECTIONS) and "warm caches" in out and "idle gaps" in out
    assert "repeated at once" in out


def test_lane_interference_measures_every_variant(capsys):
    """benchmarks.lane_interference: a positive physics CPU per env-step for the one-batch way, both
    model layouts and each kind of lane-B work, with their ranges; main prints them all."""
    from benchmarks import lane_interference

    result = lane_interference.measure("Hopper-v5", sims=4, steps=6, rounds=2, work_us=50)
    names = ["one batch, 2 threads (process CPU)", "two lanes, own models", "two lanes, one model"]
    names += [f"lane B: {kind}" for kind in lane_interference.WORK_KINDS]
    assert set(result) == set(names) | {"ranges"} and set(result["ranges"]) == set(names)
    for name in names:
        low, high = result["ranges"][name]
        assert 0 < low <= result[name] <= high, name
    lane_interference.main(["--task", "Swimmer-v5", "--sims", "2", "--steps", "3", "--rounds", "1", "--work-us", "10"])
    out = capsys.readouterr().out
    assert all(name in out for name in names)


def test_evaluator_build_times_each_lane_count(capsys):
    """benchmarks.evaluator_build: one positive time per requested lane count, each evaluator built
    with that many lanes."""
    from benchmarks import evaluator_build

    seconds = evaluator_build.main(["--task", "Hopper-v5", "--individuals", "2", "--lanes", "1,2"])
    assert len(seconds) == 2 and all(s > 0 for s in seconds)
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(": ")[1].split(" lanes")[0] for line in lines] == ["1", "2"]


def test_paired_segments_pair_the_same_steps_of_the_same_simulations(tmp_path, capsys):
    """benchmarks.paired_segments: one pair per segment of every rollout (Hopper autoresets in the
    bench's config: every step runs), each replaying exactly as many env-steps as the engine's
    segment took, positive ratios; main prints the report and writes it as JSON; bad options are a
    one-line error."""
    import json

    from benchmarks import paired_segments

    report = paired_segments.measure("Hopper-v5", population=6, threads=2, steps=30, segment=7, rollouts=2)
    pairs = report["pairs"]
    assert [p["segment"] for p in pairs] == [0, 1, 2, 3, 4] * 2
    assert [p["engine_steps"] for p in pairs] == [42, 42, 42, 42, 12] * 2
    assert all(p["replay_steps"] == p["engine_steps"] for p in pairs)
    assert all(p["cpu_ratio"] > 0 and p["b_over_a_same"] > 0 and p["lanes_rest_over_replay"] > 0 for p in pairs)
    assert all(p["physics_in_lanes_over_replay"] > -1 for p in pairs)
    assert all(0 < p["engine_busy"] < 1.5 and 0 < p["replay_busy"] < 1.5 for p in pairs)
    # each lane's segment lies inside the engine's segment: this segment's, not a stale one
    assert all(0 <= p["engine_outside_lanes"] < 1 for p in pairs)
    for p in pairs:  # the other work's parts: positive, adding up to it
        assert p["pool_over_replay"] > 0 and p["kernel_over_replay"] > 0, p
        parts = p["pool_over_replay"] + p["kernel_over_replay"] + p["rest_over_replay"]
        assert parts == pytest.approx(p["lanes_rest_over_replay"], rel=1e-9, abs=1e-12), p
    for key, interval in report["intervals"].items():
        assert interval["n"] == 10 and interval["low"] <= report["median"][key] <= interval["high"], key
    assert report["setup_cpu_us_per_simulation"] > 0
    path = tmp_path / "paired.json"
    out = run_cli(
        "bench", "paired", "--task", "Swimmer-v5", "--population", "4", "--steps", "10", "--segment", "5",
        "--rollouts", "1", "--json", str(path),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "process CPU per env-step, engine over replay" in out.stdout and "(2 pairs)" in out.stdout
    assert len(json.loads(path.read_text())["pairs"]) == 2
    paired_segments.main(
        ["--task", "Swimmer-v5", "--population", "4", "--steps", "4", "--segment", "4", "--rollouts", "1"]
    )  # fmt: skip
    assert "(1 pairs)" in capsys.readouterr().out
    not_a_run = run_cli("bench", "paired", "--genomes-from", str(tmp_path), "--population", "4", "--steps", "4")
    assert not_a_run.returncode == 2 and not_a_run.stderr.startswith(f"error: --genomes-from {tmp_path}: ")
    assert "Traceback" not in not_a_run.stderr
