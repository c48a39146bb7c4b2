"""IdleThreads: threads whose own part has ended step chunks of other one-MjData pools."""

from __future__ import annotations

import threading

import mujoco
import numpy as np
import pytest

import envs
from envs.simulators import IdleThreads


def _ant_pool(n: int) -> envs.Pool:
    return envs.make_pool("Ant-v5", n, threads=1, info=False)


def test_a_finished_thread_steps_the_other_pools_chunks_and_the_bits_stay(monkeypatch):
    rng = np.random.default_rng()
    n, steps = 12, 30
    seeds = rng.integers(0, 2**31, n)
    actions = rng.uniform(-1, 1, (steps, n, 8)).astype(np.float32)
    alone, shared, other = _ant_pool(n), _ant_pool(n), _ant_pool(2)
    idle = IdleThreads()
    assert shared.sims.share_idle_threads(idle) and other.sims.share_idle_threads(idle)
    stepped_by: set[int] = set()
    real_step = mujoco.mj_step

    def recording_step(model, data, nstep=1):
        stepped_by.add(threading.get_ident())
        real_step(model, data, nstep)

    with alone, shared, other:
        expected = [alone.reset(seeds).copy()] + [np.concatenate(alone.step(a)[:2], axis=None) for a in actions]
        first = shared.reset(seeds).copy()
        idle.start(2)
        helper = threading.Thread(target=idle.finish_and_help)  # a part that had nothing to do
        monkeypatch.setattr(mujoco, "mj_step", recording_step)
        helper.start()
        while idle.waiting == 0:  # it waits for chunks before the other part steps
            helper.join(0.001)
        got = [np.concatenate(shared.step(a)[:2], axis=None) for a in actions]
        idle.finish_and_help()  # the last part: the helper leaves
        helper.join(5)
        assert not helper.is_alive() and idle.waiting == 0
        monkeypatch.setattr(mujoco, "mj_step", real_step)
        assert helper.ident in stepped_by and threading.get_ident() in stepped_by
        assert first.tobytes() == expected[0].tobytes()
        for a, b in zip(got, expected[1:]):
            assert a.tobytes() == b.tobytes()
        assert shared.sims.qpos.tobytes() == alone.sims.qpos.tobytes()
        # nobody waits now: a call runs alone, as before
        shared.step(actions[0])
        alone.step(actions[0])
        assert shared.sims.qpos.tobytes() == alone.sims.qpos.tobytes()


def test_an_error_in_a_helpers_chunk_reaches_the_caller_after_every_chunk_ended():
    idle = IdleThreads()
    idle.start(2)
    helper = threading.Thread(target=idle.finish_and_help)
    helper.start()
    while idle.waiting == 0:
        helper.join(0.001)
    ran = []

    def run_chunk(chunk):
        ran.append(int(chunk[0]))
        if chunk[0] == 3:
            raise ValueError("chunk 3")

    with pytest.raises(ValueError, match="chunk 3"):
        idle.run([np.array([k]) for k in range(8)], run_chunk)
    assert sorted(ran) == list(range(8))
    idle.run([np.array([9])], run_chunk)  # the next call runs as usual
    idle.finish_and_help()
    helper.join(5)
    assert not helper.is_alive()


def test_the_evaluator_shares_idle_threads_on_the_one_mjdata_path_only():
    from engine.evaluate import Evaluator
    from engine.normalization import RunningNorm
    from tests.engine.test_evaluation import small_config

    config = small_config(task_id="Ant-v5", task={"steps": 30})
    evaluator = Evaluator(config, 6, threads=2)
    try:
        assert evaluator._idle is not None
        genomes = np.random.default_rng().uniform(-1, 1, (6, evaluator.genome_size))
        norm = RunningNorm(evaluator.obs_dim)
        shared = evaluator.evaluate(genomes, 0, norm)
        evaluator._idle = None
        plain = evaluator.evaluate(genomes, 0, norm)
        assert shared.returns.tobytes() == plain.returns.tobytes()
        for a, b in zip(shared.obs_delta, plain.obs_delta):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    finally:
        evaluator.close()
    for task_id, threads in (("Hopper-v5", 2), ("Ant-v5", 1)):
        evaluator = Evaluator(small_config(task_id=task_id), 4, threads=threads)
        try:
            assert evaluator._idle is None, task_id  # a batch balances itself; one lane has no one to help
        finally:
            evaluator.close()
