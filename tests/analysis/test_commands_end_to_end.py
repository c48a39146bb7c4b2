"""The analysis commands end to end on tiny run folders this module evolves itself (in-process CLI)."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import run as run_py

pytestmark = pytest.mark.slow  # subprocesses / long end-to-end runs: `pytest -m "not slow"` skips them

EVOLVE = [
    "evolve",
    "--condition",
    "E",
    "--generations",
    "1",
    "--population",
    "4",
    "--repeats",
    "1",
    "--steps",
    "10",
    "--threads",
    "1",
    "--quiet",
]


def invoke(*args, env=None):
    return CliRunner().invoke(run_py.cli, [str(a) for a in args], env=env, catch_exceptions=False)


def ok(*args, env=None):
    result = invoke(*args, env=env)
    assert result.exit_code == 0, result.output
    return result


def one_line_error(*args, env=None) -> str:
    result = invoke(*args, env=env)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    made = {}
    for name, extra in {
        "cheetah": ["--task", "HalfCheetah-v5"],
        "vel2": ["--task", "han/VelocityCheetah-v0", "--set", "task.kwargs.target_velocity=2"],
        "vel6": ["--task", "han/VelocityCheetah-v0", "--set", "task.kwargs.target_velocity=6"],
        "ant": ["--task", "Ant-v5"],
        "go1": ["--task", "han/Go1Walk-v0"],
    }.items():
        ok(*EVOLVE, *extra, "--out", base / name)
        made[name] = base / name
    ok(*EVOLVE, "--grid", "--grid-windows", "1,10", "--grid-hz", "5", "--grid-seeds", "0", "--out", base / "grid")
    made["grid"] = base / "grid"
    return made


def check_outputs(folder: Path, json_name: str) -> dict:
    """The JSON parses (strict: no NaN), every figure it names is a PNG, index.html shows them all."""
    summary = json.loads((folder / json_name).read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert summary["figures"]
    html = (folder / "index.html").read_text()
    for name in summary["figures"]:
        data = (folder / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
        assert f"src='{name}'" in html
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
    return summary


def test_deploy_run_reproduces_the_engines_fitness(runs):
    from engine import deploy as dep
    from engine.evaluate import rollout_seeds
    from engine.normalization import RunningNorm
    from engine.runs import load_run

    run = load_run(runs["cheetah"])
    P = len(run.population)
    env_seeds = rollout_seeds(run.config.seed, 0, np.arange(P), 1, 0)
    # the Gymnasium presets fix the initial weights per population slot (no generation in the seed)
    weight_generation = 0 if run.config.init_weights == "per-rollout" else None
    weight_seeds = rollout_seeds(run.config.seed, weight_generation, np.arange(P), 1, 1)
    # generation 1 ran with the statistics from before it: none yet
    run.obs_norm = RunningNorm(run.obs_norm.dim)
    traj = dep.deploy_run(run, run.population, seeds=env_seeds, weight_seeds=weight_seeds)
    assert traj.steps == 10
    assert np.allclose(traj.returns(), run.fitness, rtol=1e-9, atol=1e-9)


def test_analyze(runs):
    out = ok(
        "analyze",
        runs["cheetah"],
        "--seconds",
        "2",
        "--rollouts",
        "2",
        "--members",
        "2",
        "--init-seeds",
        "2",
        "--threads",
        "1",
    )
    assert "written" in out.output
    folder = runs["cheetah"] / "analysis"
    s = check_outputs(folder, "summary.json")
    assert set(s["figures"]) == {
        "weights.png",
        "plasticity.png",
        "pca.png",
        "spectra.png",
        "freeze.png",
        "self_distance.png",
        "sensitivity.png",
        "convergence.png",
    }
    assert s["steps"] == 40 and s["dt"] == pytest.approx(0.05) and s["update_every"] == 4
    assert isinstance(s["verdict"]["fixed_point"], bool) and s["verdict"]["rho"] == 0.9
    assert len(s["plotted_weights"]) == 10 and len(s["fourier"]["weight_indices"]) == 30
    assert s["convergence"]["rollouts"] == 2 and s["convergence"]["members"] == 2
    assert 0 <= s["convergence"]["fraction_fixed_point"] <= 1
    assert s["freeze"]["freeze_step"] == 20 and s["freeze"]["max_dW_after_freeze"] == 0
    assert len(s["pca"]["explained_variance_ratio"]) == 2
    assert s["self_distance"]["snapshots"] == 41
    # the same rollout count: the deployment reuses the network built above
    ok(
        "analyze",
        runs["cheetah"],
        "--genome",
        "3",
        "--seconds",
        "1",
        "--rollouts",
        "2",
        "--members",
        "2",
        "--init-seeds",
        "2",
        "--rho",
        "0.4",
        "--freeze-at",
        "0.5s",
        "--out",
        runs["cheetah"] / "analysis3",
    )
    s3 = json.loads((runs["cheetah"] / "analysis3" / "summary.json").read_text())
    assert s3["genome"] == 3 and s3["verdict"]["rho"] == 0.4 and s3["freeze"]["freeze_step"] == 10
    assert "outside the last population" in one_line_error("analyze", runs["cheetah"], "--genome", "99")
    assert "no config.json" in one_line_error("analyze", runs["cheetah"] / "checkpoints")
    assert "--freeze-at" in one_line_error("analyze", runs["cheetah"], "--seconds", "1", "--freeze-at", "5")


def test_perturb(runs):
    ok("perturb", "--pendulum", "50 kg", runs["cheetah"], "--seconds", "3", "--pendulum-x", "-1.0", "--threads", "1")
    folder = runs["cheetah"] / "perturb"
    s = check_outputs(folder, "perturb.json")
    assert s["task"] == "han/PendulumCheetah-v0" and s["pendulum_mass_kg"] == 50.0 and s["pendulum_x"] == -1.0
    assert s["steps"] == 60 and isinstance(s["hit"], bool)
    if s["hit"]:
        for key in (
            "collision_time_s",
            "reward_drop",
            "typical_step_distance",
            "return_distance",
            "weights_return",
            "distance_before_after",
        ):
            assert key in s
    # a push instead of the pendulum: the perturbation is the push step
    ok("perturb", runs["cheetah"], "--force", "-1500", "--push-at", "1s", "--seconds", "2", "--out", folder / "push")
    p = json.loads((folder / "push" / "perturb.json").read_text())
    assert p["task"] == "HalfCheetah-v5" and p["push"]["step"] == 20 and p["hit"] and p["collision_step"] == 20
    assert "recovery_time_s" in p and "weights_return" in p
    assert "50kg" in one_line_error("perturb", "--pendulum", "heavy", runs["cheetah"])
    assert "HalfCheetah" in one_line_error("perturb", "--pendulum", "50kg", runs["ant"])


def test_switch(runs):
    ok("switch", runs["vel2"], runs["vel6"], runs["vel2"], "--at", "0.5s,1s", "--seconds", "1.5", "--threads", "1")
    s = check_outputs(runs["vel2"] / "switch", "summary.json")
    assert s["switch_steps"] == [10, 20] and s["steps"] == 30
    assert [p["target_velocity"] for p in s["phases"]] == [2.0, 6.0, 2.0]
    assert len(s["distance_between_phase_end_weights"]) == 2
    assert "2 switch times" in one_line_error("switch", runs["vel2"], runs["vel6"], runs["vel2"], "--at", "1s")
    assert "increasing" in one_line_error("switch", runs["vel2"], runs["vel6"], runs["vel2"], "--at", "5s,1s")


def test_grid_report(runs):
    ok("grid-report", runs["grid"], "--members", "2", "--rollouts", "2", "--seconds", "0.5", "--threads", "1")
    s = check_outputs(runs["grid"] / "report", "summary.json")
    assert s["windows"] == [1, 10] and s["hebb_hz"] == [5.0]
    assert len(s["table"]) == 2 and all(row["evaluations"] == 4 for row in s["table"])
    assert np.shape(s["fraction_fixed_point"]) == (2, 1)
    assert "grid.json" in one_line_error("grid-report", runs["cheetah"])


def test_morph(runs):
    ok("morph", runs["ant"], "--seeds", "2", "--seconds", "0.25", "--threads", "1")
    s = check_outputs(runs["ant"] / "morph", "morph.json")
    assert [v["leg"] for v in s["variants"]] == ["none", "FR", "FL", "RL", "RR"]
    assert [v["seen"] for v in s["variants"]] == [True, False, False, False, False]
    assert all(v["n"] == 2 and v["ci_low"] <= v["mean"] <= v["ci_high"] for v in s["variants"])
    assert s["task_kwargs"]["include_cfrc_ext_in_observation"] is False  # the run's settings carried over
    assert "Ant" in one_line_error("morph", runs["cheetah"])


def test_gait(runs, tmp_path):
    ok("gait", runs["go1"], "--rollouts", "2", "--seconds", "0.5", "--out", tmp_path / "gait", "--threads", "1")
    s = check_outputs(tmp_path / "gait", "summary.json")
    (entry,) = s["runs"]
    assert entry["attractor"] in ("fixed point", "limit cycle") and entry["mean_air_time"] is not None
    assert s["rho"] == 0.4
    # the paper's classification: sustained locomotion (the majority of rollouts at >= half the target)
    walking = entry["walking_rollouts"] > 1
    assert entry["sustained_locomotion"] == walking and entry["target_velocity"] == 1.5
    (counts,) = s["counts"].values()
    assert counts["runs"] == 1 and counts["sustained_locomotion"] == int(walking)
    assert counts["fixed_point"] + counts["limit_cycle"] == counts["sustained_locomotion"]
    assert "Go1" in one_line_error("gait", runs["cheetah"])


def test_render(runs, tmp_path):
    gif = tmp_path / "gait.gif"
    result = invoke("render", runs["cheetah"], "--out", gif, "--seconds", "0.5", "--width", "64", "--height", "48")
    if result.exit_code == 0:
        info = json.loads(result.stdout.strip().splitlines()[-1])
        assert info["frames"] == 11 and gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    else:  # a machine without EGL and OSMesa
        assert result.exit_code == 2 and "no OpenGL backend" in result.stderr
    env = {"MUJOCO_GL": "glfw", "DISPLAY": None, "WAYLAND_DISPLAY": None, "PYOPENGL_PLATFORM": None}
    line = one_line_error("render", runs["cheetah"], "--out", tmp_path / "x.gif", "--seconds", "0.2", env=env)
    assert "no OpenGL backend" in line
    assert ".gif" in one_line_error("render", runs["cheetah"], "--out", tmp_path / "x.png")


def _run_spec(tmp_path, name: str, controllers: str, axes: str = ""):
    from engine import suite as st

    spec = tmp_path / f"{name}.toml"
    spec.write_text(
        f'tasks = ["HalfCheetah-v5"]\ncontrollers = {controllers}\nseeds = 1\nset = ["threads=1"]\n'
        "[budget]\ngenerations = 2\npopulation = 6\nrepeats = 1\nsteps = 40\n" + axes
    )
    parsed = st.load_spec(spec)
    cells = st.plan(parsed, tmp_path / name)
    st.write_index(tmp_path / name, parsed, cells, st.Scale(), spec)
    st.run_suite(cells)
    return cells


def test_grid_report_reads_a_suite_over_window_and_hebb_hz(tmp_path):
    cells = _run_spec(tmp_path, "suite", '["E"]', '[axes]\n"policy.window" = [1, 10]\n"policy.hebb_hz" = [5]\n')
    ok("grid-report", tmp_path / "suite", "--members", "1", "--rollouts", "2", "--seconds", "1", "--threads", "1")
    s = check_outputs(tmp_path / "suite" / "report", "summary.json")
    assert s["windows"] == [1, 10] and s["hebb_hz"] == [5.0] and s["fitness_statistic"] == "final"
    assert [row["paper_fraction_fixed_point"] for row in s["table"]] == [0.644, 0.944]
    finals = [json.loads((c.path / "log.jsonl").read_text().splitlines()[-1])["best_fitness"] for c in cells]
    assert s["fitness"] == [[pytest.approx(finals[0])], [pytest.approx(finals[1])]]


def test_grid_report_reads_a_suite_of_conditions_as_their_window_and_frequency(tmp_path):
    """Conditions B and E are M 1 at f_hebb = f_NN and M 10 at f_NN / 4: the same runs as those axes."""
    cells = _run_spec(tmp_path, "conditions", '["B", "E"]')
    axes = _run_spec(
        tmp_path,
        "axes",
        '["E"]',
        '[axes]\n"policy.window" = [1, 10]\n"policy.hebb_hz" = [20, 5]\n',
    )
    timings = ("wall_s", "env_steps_per_s", "eta_s")

    def records(cell):
        return [
            {k: v for k, v in json.loads(line).items() if k not in timings}
            for line in (cell.path / "log.jsonl").read_text().splitlines()
        ]

    by_condition = {c.controller: records(c) for c in cells}
    by_axes = {(dict(c.axes)["policy.window"], dict(c.axes)["policy.hebb_hz"]): records(c) for c in axes}
    assert by_condition["B"] == by_axes[1, 20] and by_condition["E"] == by_axes[10, 5]
    assert by_condition["B"] != by_condition["E"]
    ok("grid-report", tmp_path / "conditions", "--members", "1", "--rollouts", "2", "--seconds", "1", "--threads", "1")
    s = check_outputs(tmp_path / "conditions" / "report", "summary.json")
    assert s["windows"] == [1, 10] and s["hebb_hz"] == [5.0, 20.0]
    assert [(row["window"], row["hebb_hz"]) for row in s["table"]] == [(1, 20.0), (10, 5.0)]
    # each cell's verdicts stay in its folder: the report is remade once the checkpoints are gone
    import shutil

    for cell in cells:
        shutil.rmtree(cell.path / "checkpoints")
    ok("grid-report", tmp_path / "conditions", "--members", "1", "--rollouts", "2", "--seconds", "1", "--threads", "1")
    again = check_outputs(tmp_path / "conditions" / "report", "summary.json")
    assert again["table"] == s["table"] and again["fraction_fixed_point"] == s["fraction_fixed_point"]


def test_grid_report_refuses_a_suite_of_conditions_that_differ_elsewhere(tmp_path):
    _run_spec(tmp_path, "mixed", '["A", "B"]')
    line = one_line_error("grid-report", tmp_path / "mixed", "--members", "1", "--rollouts", "2")
    assert "policy.normalization" in line and "M x f_hebb" in line


def test_morph_aggregates_over_runs(runs, tmp_path):
    import shutil

    from engine.files import write_json

    copies = []
    for seed in (5, 6):
        copy = tmp_path / f"ant-s{seed}"
        shutil.copytree(runs["ant"], copy, ignore=shutil.ignore_patterns("morph"))
        data = json.loads((copy / "config.json").read_text())
        data["seed"] = seed
        write_json(copy / "config.json", data)
        copies.append(copy)
    ok("morph", *copies, "--seeds", "2", "--seconds", "0.25", "--threads", "1", "--out", tmp_path / "m")
    s = check_outputs(tmp_path / "m", "morph.json")
    (controller,) = s["aggregate"]
    group = s["aggregate"][controller]
    assert group["runs"] == 2 and [v["leg"] for v in group["variants"]] == ["none", "FR", "FL", "RL", "RR"]
    for k, v in enumerate(group["variants"]):
        per_run = [r["variants"][k]["mean"] for r in s["runs"]]
        assert v["n"] == 2 and v["mean"] == pytest.approx(np.mean(per_run))
