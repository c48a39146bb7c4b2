"""Backends: shard layout, local vs Ray logs, node loss mid-generation, no worker left, bad addresses.

The Ray tests share one multi-node cluster on this machine (`ray.cluster_utils.Cluster`: a head
with no CPUs, so every worker lives on one of two 1-CPU worker nodes) and one local reference run.
"""

import logging
import subprocess
import sys
import time

import numpy as np
import pytest

from engine import config as cfg
from engine import runs
from engine.backends import LocalBackend, shard_ranges
from engine.checkpoint import load_checkpoint
from engine.evolve import comparable_log, evolve
from engine.normalization import RunningNorm
from tests.helpers import ON_THE_RAY_WORKER, ROOT, run_cli

pytestmark = ON_THE_RAY_WORKER

# Rollouts long enough (a shard takes ~1 s here) that a generation is still running when a test
# kills a node.
OPTIONS = {
    "generations": 3,
    "repeats": 1,
    "threads": 1,
    "strategy": {"population": 8},
    "task": {"steps": 2000},
    "backend": {"shards": 2},
}


def run_config(**options):
    merged = {**OPTIONS, **options}
    return cfg.resolve(task="Swimmer-v5", condition="E", options=merged)


def one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


# -- no Ray needed -------------------------------------------------------------------------------
def test_shard_ranges_are_contiguous_and_balanced():
    assert shard_ranges(8, 1) == [(0, 8)]
    assert shard_ranges(64, 3) == [(0, 22), (22, 43), (43, 64)]
    assert shard_ranges(5, 5) == [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]
    with pytest.raises(ValueError):
        shard_ranges(4, 5)
    with pytest.raises(cfg.ConfigError, match="backend.shards"):
        run_config(backend={"shards": 9})


@pytest.mark.slow
def test_local_shards_give_the_same_rollouts(tmp_path):
    """Shards change nothing but the rounding of the merged observation statistics."""
    config = run_config(generations=1, task={"steps": 60})
    results = {}
    for shards in (1, 3):
        backend = LocalBackend()
        backend.start(cfg.merge(config, {"backend": {"shards": shards}}))
        genomes = np.random.default_rng(0).uniform(-1, 1, (8, backend.genome_size))
        results[shards] = backend.evaluate(genomes, 0, RunningNorm(backend.obs_dim))
        backend.close()
    np.testing.assert_array_equal(results[1].returns, results[3].returns)
    assert results[1].obs_delta[0] == results[3].obs_delta[0]
    np.testing.assert_allclose(results[1].obs_delta[1], results[3].obs_delta[1], rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_backend_ray_without_ray_says_how_to_install(tmp_path):
    code = (
        "import runpy, sys; sys.modules['ray'] = None; "
        f"sys.argv = ['run.py', 'evolve', '--backend', 'ray', '--out', {str(tmp_path / 'r')!r}]; "
        "runpy.run_path('run.py', run_name='__main__')"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert 'pip install -e ".[ray]"' in one_line(result.stderr)
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_ray_options_need_the_ray_backend(tmp_path):
    result = run_cli("evolve", "--workers", "2", "--out", str(tmp_path / "r"))
    assert result.returncode == 2 and "--backend ray" in one_line(result.stderr)


@pytest.mark.slow
def test_unreachable_ray_address_is_one_line_and_prompt(tmp_path):
    pytest.importorskip("ray")
    started = time.perf_counter()
    result = run_cli("evolve", "--backend", "ray", "--ray-address", "127.0.0.1:1", "--out", str(tmp_path / "r"))
    assert result.returncode == 2
    assert "127.0.0.1:1" in one_line(result.stderr)
    assert time.perf_counter() - started < 60
    assert not (tmp_path / "r").exists()


# -- on a Ray cluster ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cluster():
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    # Quick node-death detection: the GCS health-checks raylets every 0.5 s.
    system = {"health_check_period_ms": 500, "health_check_failure_threshold": 3}
    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False, "_system_config": system}
    )
    try:
        for _ in range(2):
            cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, logging_level=logging.WARNING, log_to_driver=False)
        yield cluster
    finally:
        ray.shutdown()
        cluster.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The local backend's run of the shared config: log and final checkpoint."""
    out = tmp_path_factory.mktemp("local") / "run"
    evolve(run_config(), out)
    return comparable_log(runs.read_log(out)), load_checkpoint(out / runs.LATEST)[0]


def assert_same_run(out, reference):
    log, arrays = reference
    assert comparable_log(runs.read_log(out)) == log
    mine = load_checkpoint(out / runs.LATEST)[0]
    for key in ("population", "fitness", "obs_norm/mean", "obs_norm/m2", "best_genome"):
        np.testing.assert_array_equal(mine[key], arrays[key], err_msg=key)


@pytest.mark.slow
def test_ray_backend_gives_the_local_log_bit_for_bit(cluster, reference, tmp_path):
    from engine.backends import RayBackend

    backend = RayBackend()
    evolve(run_config(), tmp_path / "ray", backend=backend)
    assert backend.retries == [] and len(runs.read_log(tmp_path / "ray")) == 3
    assert_same_run(tmp_path / "ray", reference)


@pytest.mark.slow
def test_node_killed_mid_generation_costs_a_shard_retry_only(cluster, reference, tmp_path, monkeypatch):
    import ray

    from engine.backends import RayBackend

    victim = next(iter(cluster.worker_nodes))
    armed, real_wait = [], ray.wait

    def kill_during_generation_2(progress):
        if progress.generation == 1:
            armed.append(True)

    def wait(*args, **kwargs):
        # Generation 2's shards are submitted and none is collected yet: the kill lands mid-generation.
        if armed and len(cluster.worker_nodes) == 2:
            cluster.remove_node(victim, allow_graceful=False)
        return real_wait(*args, **kwargs)

    monkeypatch.setattr(ray, "wait", wait)
    backend = RayBackend()
    evolve(run_config(), tmp_path / "ray", on_generation=kill_during_generation_2, backend=backend)
    # Exactly one shard was redone on the survivor. Usually within generation 2 (index 1); if the
    # victim's result was already on its way when the node died, Ray reports the death only at the
    # next call to that actor, in generation 3 (seen once in a clean-clone CI run on a busy machine).
    assert len(backend.retries) == 1 and backend.retries[0].generation in (1, 2), backend.retries
    assert_same_run(tmp_path / "ray", reference)


@pytest.mark.slow
def test_no_worker_left_stops_with_one_line_and_a_resumable_checkpoint(cluster, reference, tmp_path):
    """Through run.py: the last worker node dies; the run stops, then resumes (here locally)."""
    out = tmp_path / "ray"
    process = subprocess.Popen(
        [
            sys.executable,
            "run.py",
            "evolve",
            "--task",
            "Swimmer-v5",
            "--condition",
            "E",
            "--generations",
            "3",
            "--repeats",
            "1",
            "--threads",
            "1",
            "--population",
            "8",
            "--steps",
            "2000",
            "--set",
            "backend.shards=2",
            "--backend",
            "ray",
            "--ray-address",
            cluster.address,
            "--workers",
            "1",
            "--out",
            str(out),
            "--quiet",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not runs.read_log(out) and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert runs.read_log(out), process.communicate(timeout=5)
        for node in list(cluster.worker_nodes):
            cluster.remove_node(node, allow_graceful=False)
        _, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 1
    line = one_line(stderr)
    assert "no Ray worker left" in line and "--resume" in line, line
    done = len(runs.read_log(out))
    assert 1 <= done < 3 and not (out / "summary.json").exists()
    resumed = run_cli("evolve", "--out", str(out), "--resume", "--quiet", timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert_same_run(out, reference)
