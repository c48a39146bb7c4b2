"""The evolution engine end to end: configs, evaluation semantics, determinism, kill-and-resume, grid."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from engine import config as cfg
from engine import runs
from engine.evaluate import Evaluator
from engine.evolve import comparable_log, evolve
from engine.normalization import RunningNorm

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "run.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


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


# -- configs -----------------------------------------------------------------------------------
def test_presets_resolve_to_the_paper_conditions():
    expected = {"A": ("none", 1, 1), "B": ("max", 1, 1), "C": ("max", 1, 4), "D": ("max", 10, 1), "E": ("max", 10, 4)}
    for name, (normalization, window, tau) in expected.items():
        policy = cfg.resolve(task="HalfCheetah-v5", condition=name).policy
        assert (policy.normalization, policy.window, policy.update_every) == (normalization, window, tau)
    config = cfg.resolve(task="HalfCheetah-v5", condition="E")
    assert (config.strategy.population, config.repeats, config.task.steps, config.generations) == (128, 4, 1000, 1000)
    assert cfg.resolve(task="Swimmer-v5").generations == 500
    assert cfg.resolve(task="Ant-v5").strategy.name == "openai-es"
    assert cfg.resolve(task="Ant-v5").strategy.population == 512


def test_hebb_hz_sets_update_every_from_the_control_rate():
    policy = cfg.PolicyConfig(hebb_hz=5.0)
    assert cfg.update_every(policy, dt=0.05) == 4  # HalfCheetah: 20 Hz / 5 Hz
    assert cfg.update_every(cfg.PolicyConfig(hebb_hz=20.0), dt=0.05) == 1
    assert cfg.update_every(cfg.PolicyConfig(hebb_hz=3.0), dt=0.05) == 6  # floor(6.67)
    assert cfg.update_every(cfg.PolicyConfig(update_every=7), dt=0.05) == 7


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--set", "policy.windw=3"], "policy.windw"),
        (["--set", "policy.window=abc"], "policy.window"),
        (["--set", "policy.window=0"], "policy.window"),
        (["--condition", "Z"], "condition"),
        (["--task", "Nope-v1"], "task.id"),
        (["--strategy", "no-such-es"], "strategy"),
        (["--set", "task.episode=forever"], "task.episode"),
        (["--population", "1"], "strategy.population"),
        (["--set", "policy.init_weight_range=0"], "policy.init_weight_range"),
    ],
)
def test_bad_config_is_one_line_and_exit_code_2(args, needle, tmp_path):
    result = run_cli("evolve", "--out", str(tmp_path / "run"), *args, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_init_weight_range_reaches_the_evaluated_policies():
    """policy.init_weight_range (the paper's switching runs train from U(-1, 1)) sets every rollout's W0."""
    from engine.policies import build_policy
    from kernels._common import initial_weights

    wide = small_config(policy={"init_weight_range": 1.0})
    net = build_policy(wide.policy, 8, 2, 3, threads=1)
    net.reset(seed=[4, 5, 6])
    expected = initial_weights(net.layer_shapes, 3, [4, 5, 6], 1.0)
    for w, e in zip(net.weights(), expected):
        np.testing.assert_allclose(w, e, rtol=1e-6)
    assert max(np.abs(w).max() for w in net.weights()) > 0.1
    genomes = np.random.default_rng(3).uniform(-1, 1, (4, Evaluator(small_config(), 4, threads=1).genome_size))
    returns = {}
    for r in (0.1, 1.0):
        evaluator = Evaluator(small_config(policy={"init_weight_range": r}), 4, threads=1)
        returns[r] = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim)).returns
        evaluator.close()
    assert not np.array_equal(returns[0.1], returns[1.0])


# -- evaluation ----------------------------------------------------------------------------------
def test_stop_and_reset_episode_modes():
    """Random Hopper controllers fall: "stop" simulates fewer steps than "reset", which keeps going."""
    counts = {}
    for mode in ("stop", "reset"):
        config = small_config(task_id="Hopper-v5", task={"steps": 150, "episode": mode})
        evaluator = Evaluator(config, 8, threads=1)
        genomes = np.random.default_rng(0).uniform(-1, 1, (8, evaluator.genome_size))
        result = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim))
        counts[mode] = result.env_steps
        assert result.obs_delta[0] == result.env_steps  # one observation per step, before it
        evaluator.close()
    assert counts["reset"] == 8 * 150
    assert counts["stop"] < counts["reset"]


def test_same_seed_same_returns_and_repeats_differ():
    config = small_config(repeats=2)
    evaluator = Evaluator(config, 4, threads=1)
    genomes = np.random.default_rng(1).uniform(-1, 1, (4, evaluator.genome_size))
    norm = RunningNorm(evaluator.obs_dim)
    first = evaluator.evaluate(genomes, 3, norm)
    second = evaluator.evaluate(genomes, 3, norm)
    np.testing.assert_array_equal(first.returns, second.returns)
    assert not np.array_equal(first.returns[:, 0], first.returns[:, 1])  # repeats see other noise
    shard = evaluator.evaluate(genomes, 3, norm)  # the same individuals as their own shard
    evaluator.close()
    part = Evaluator(config, 2, threads=1)
    half = part.evaluate(genomes[2:], 3, norm, individuals=np.array([2, 3]))
    part.close()
    np.testing.assert_array_equal(half.returns, shard.returns[2:])


def test_diverging_individuals_rank_last_without_nan():
    config = small_config(condition="A", policy={"normalization": "oja"}, task={"steps": 200})
    evaluator = Evaluator(config, 4, threads=1)
    genomes = np.random.default_rng(2).uniform(-1, 1, (4, evaluator.genome_size))
    eta_blocks = [(5 * 8 * 16 - 8 * 16, 5 * 8 * 16), (5 * 8 * 16 + 4 * 32, 5 * 8 * 16 + 5 * 32)]
    for start, stop in eta_blocks:
        genomes[:, start:stop] = 0.05  # Oja's decay with a small positive rate stays bounded
        genomes[1, start:stop] = -60.0  # a large negative rate overflows float32
    result = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim))
    evaluator.close()
    assert result.nonfinite.tolist() == [False, True, False, False]
    assert result.fitness[1] == -np.inf and np.isfinite(result.fitness[[0, 2, 3]]).all()
    assert np.isfinite(result.returns).all() and np.isfinite(result.obs_delta[1]).all()


# -- runs ------------------------------------------------------------------------------------------
def test_a_config_with_an_infinite_range_reads_back(tmp_path):
    # Hopper's preset has healthy_z_range = [0.7, inf]: config.json stores inf in the one JSON
    # convention of engine.files, and every command that opens the folder reads it back as inf
    from engine.evolve import prepare_run_dir

    config = cfg.resolve(task="Hopper-v5", condition="E")
    assert config.task.kwargs["healthy_z_range"][1] == float("inf")
    prepare_run_dir(tmp_path / "run", config, resume=False)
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


@pytest.mark.parametrize(
    "task,obs,act,static_bias,gru",
    [("Swimmer-v5", 8, 2, 805, 782), ("Hopper-v5", 11, 3, 1113, 1137), ("HalfCheetah-v5", 17, 6, 1830, 1893)],
)
def test_baseline_presets_match_the_papers_parameter_counts(task, obs, act, static_bias, gru):
    from engine.policies import genome_size

    han = genome_size(cfg.resolve(task=task, condition="E").policy, obs, act)
    assert genome_size(cfg.resolve(task=task, condition="static").policy, obs, act) == han
    assert genome_size(cfg.resolve(task=task, condition="static-bias").policy, obs, act) == static_bias
    assert genome_size(cfg.resolve(task=task, condition="gru").policy, obs, act) == gru


@pytest.mark.parametrize("condition", ["static", "static-bias", "gru"])
def test_baselines_evolve_end_to_end(condition, tmp_path):
    summary = evolve(small_config(condition=condition, generations=2), tmp_path / condition)
    assert summary["finished"] and summary["best_fitness"] is not None


@pytest.mark.parametrize("kind", ["hebbian", "static", "gru"])
def test_every_policy_kind_is_registered_and_builds_the_genome_size_it_reports(kind):
    from engine.policies import POLICY_KINDS, build_policy, genome_size

    assert set(POLICY_KINDS) == {"hebbian", "static", "gru"}
    for bias in (False, True):
        policy = cfg.PolicyConfig(kind=kind, hidden=0, bias=bias)
        net = build_policy(policy, 11, 3, population=2, threads=1)
        try:
            assert net.genome_size == genome_size(policy, 11, 3)
            assert net.genome_size == POLICY_KINDS[kind].count_parameters(policy, tuple(net.sizes))
        finally:
            net.close()
