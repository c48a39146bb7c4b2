"""Run configs: the presets are the paper's conditions, bad keys and values are one line, policy kinds."""

import numpy as np
import pytest

from engine import config as cfg
from tests.helpers import run_cli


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


@pytest.mark.slow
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


def test_task_presets_train_as_the_authors_did():
    for task, generations in (
        ("Swimmer-v5", 500),
        ("Hopper-v5", 1000),
        ("HalfCheetah-v5", 1000),
        ("Walker2d-v5", 1000),
    ):
        c = cfg.resolve(task=task, condition="E")
        assert (c.task.episode, c.init_weights, c.repeats, c.task.steps) == ("reset", "per-slot", 4, 1000), task
        assert (c.strategy.name, c.strategy.population, c.generations) == ("simple-es", 128, generations), task
    # --set task.episode=stop gives the standard episodic return back
    assert cfg.resolve(task="Hopper-v5", assignments=("task.episode=stop",)).task.episode == "stop"
    for task, generations in (("Ant-v5", 1000), ("han/Go1Walk-v0", 500), ("han/AntMutilated-v0", 500)):
        c = cfg.resolve(task=task, condition="E20")
        assert (c.init_weights, c.strategy.name, c.strategy.population, c.generations) == (
            "per-rollout",
            "openai-es",
            512,
            generations,
        ), task
        assert (c.policy.window, c.policy.update_every) == (20, 10)
    mutilated = cfg.resolve(task="han/AntMutilated-v0")
    assert (
        mutilated.task.steps == 500
        and mutilated.repeats == 12
        and mutilated.task.kwargs["legs"] == ["none", "FR", "FL"]
    )
    velocity = cfg.resolve(task="han/VelocityCheetah-v0", condition="E")
    assert velocity.generations == 1000 and velocity.policy.init_weight_range == 1.0


def test_hidden_widths_as_lists_match_the_appendix_network_sizes():
    # the appendix's HalfCheetah sizes (constant-eta ABCD rule: 4 evolved numbers per weight)
    from engine.policies import genome_size, policy_sizes

    sizes = {2: 184, 4: 368, 8: 736, 16: 1472, 32: 2944, (32, 32): 7040, (64, 32): 13312}
    sizes.update({(32, 32, 32, 32): 15232, (128, 32): 25856})
    for hidden, count in sizes.items():
        widths = list(hidden) if isinstance(hidden, tuple) else hidden
        policy = cfg.resolve(task="HalfCheetah-v5", condition="E", assignments=(f"policy.hidden={widths}",)).policy
        policy.rule = "abcd"
        assert genome_size(policy, 17, 6) == count, hidden
        assert policy_sizes(policy, 17, 6)[1:-1] == (tuple(hidden) if isinstance(hidden, tuple) else (hidden,))
    static = cfg.resolve(task="HalfCheetah-v5", condition="static", assignments=("policy.hidden=[64, 32]",)).policy
    assert genome_size(static, 17, 6) == 17 * 64 + 64 * 32 + 32 * 6
    for bad in ("policy.hidden=[16, 0]", "policy.hidden=[]", "policy.hidden=[1.5]"):
        with pytest.raises(cfg.ConfigError, match="policy.hidden"):
            cfg.resolve(assignments=(bad,))
    with pytest.raises(cfg.ConfigError, match="gru"):
        cfg.resolve(condition="gru", assignments=("policy.hidden=[8, 8]",))


def test_a_two_hidden_layer_han_evaluates():
    from engine.evaluate import Evaluator
    from engine.normalization import RunningNorm

    config = cfg.resolve(
        task="Swimmer-v5",
        condition="E",
        options={"repeats": 1, "threads": 1, "task": {"steps": 10}, "strategy": {"population": 4}},
        assignments=("policy.hidden=[4, 3]",),
    )
    evaluator = Evaluator(config, 4)
    try:
        assert evaluator.genome_size == 5 * (8 * 4 + 4 * 3 + 3 * 2)
        assert [lane.policy.sizes for lane in evaluator.lanes] == [(8, 4, 3, 2)]
        genomes = np.random.default_rng(0).uniform(-1, 1, (4, evaluator.genome_size))
        result = evaluator.evaluate(genomes, 0, RunningNorm(8))
        assert np.isfinite(result.fitness).all() and result.env_steps == 40
    finally:
        evaluator.close()


def test_missing_presets_fail_loudly(tmp_path, monkeypatch):
    # an installation without its package data (configs/) must not silently run "condition custom"
    monkeypatch.setattr(cfg, "CONFIG_DIR", tmp_path)
    with pytest.raises(cfg.ConfigError, match="presets .* are missing"):
        cfg.resolve(task="HalfCheetah-v5", condition="E")
