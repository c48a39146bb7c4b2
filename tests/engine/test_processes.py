"""The local backend's worker processes: the same log as one process, whatever the split."""

import numpy as np
import pytest

from engine import config as cfg
from engine import runs
from engine.backends import BackendError, LocalBackend
from engine.backends.processes import LANES_PER_PROCESS, auto_processes, block_ranges
from engine.checkpoint import load_checkpoint
from engine.evolve import comparable_log, evolve
from engine.normalization import RunningNorm


def run_config(**options):
    base = {"generations": 2, "repeats": 2, "threads": 2, "strategy": {"population": 6}, "task": {"steps": 40}}
    return cfg.resolve(task="HalfCheetah-v5", condition="E", options={**base, **options})


def test_blocks_cover_the_individuals_in_order():
    for n in (1, 2, 5, 8, 129):
        for blocks in (1, 2, 3, 7):
            ranges = block_ranges(n, blocks)
            assert ranges[0][0] == 0 and ranges[-1][1] == n
            assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
            assert len(ranges) == min(n, blocks)
            sizes = [stop - start for start, stop in ranges]
            assert max(sizes) - min(sizes) <= 1


def test_one_process_until_the_gil_limit():
    assert auto_processes(1) == 1
    assert auto_processes(LANES_PER_PROCESS) == 1
    assert auto_processes(LANES_PER_PROCESS + 1) == 2
    assert auto_processes(64) == 64 // LANES_PER_PROCESS


@pytest.mark.parametrize("shards", [1, 2])
def test_processes_give_the_log_of_one_process(tmp_path, shards):
    """2 processes x 1 lane and 1 process x 2 lanes: bit-identical rows (timing aside), and the
    same checkpointed observation statistics."""
    config = run_config(backend={"shards": shards})
    evolve(config, tmp_path / "threads", backend=LocalBackend())
    evolve(config, tmp_path / "processes", backend=LocalBackend(processes=2))
    logs = [comparable_log(runs.read_log(tmp_path / d)) for d in ("threads", "processes")]
    assert logs[0] == logs[1] and len(logs[0]) == 2
    a, _ = load_checkpoint(tmp_path / "threads" / "checkpoints" / "latest.npz")
    b, _ = load_checkpoint(tmp_path / "processes" / "checkpoints" / "latest.npz")
    for key in ("obs_norm/mean", "obs_norm/m2", "population", "fitness"):
        np.testing.assert_array_equal(a[key], b[key])


def test_a_failing_worker_stops_the_run_in_one_line(tmp_path):
    backend = LocalBackend(processes=2)
    config = run_config()
    backend.start(config)
    try:
        with pytest.raises(BackendError, match="worker process"):
            # genomes of the wrong width reach the workers' evaluators, which refuse them
            backend._shard(np.zeros((6, 3)), 0, RunningNorm(backend.obs_dim), 0, 6)
    finally:
        backend.close()


def test_processes_must_be_positive():
    with pytest.raises(BackendError, match="--processes"):
        LocalBackend(processes=0)
