"""SplitPool: one pool's API over parts of their own, the same numbers as one pool, bit for bit,
whichever thread steps a part."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import envs
from envs.simulators import IdleThreads


def _split(task_id: str, sizes, info: bool = False) -> envs.SplitPool:
    return envs.SplitPool([envs.make_pool(task_id, n, threads=1, variants=np.arange(n), info=info) for n in sizes])


def _parts_step_counts(split: envs.SplitPool, monkeypatch) -> list[set[int]]:
    """Per part, the threads that stepped its simulations (recorded from now on)."""
    stepped_by: list[set[int]] = [set() for _ in split.parts]
    for part, threads in zip(split.parts, stepped_by):
        real = part.sims.step

        def recording(ids, nstep, _real=real, _threads=threads):
            _threads.add(threading.get_ident())
            return _real(ids, nstep)

        monkeypatch.setattr(part.sims, "step", recording)
    return stepped_by


@pytest.mark.parametrize("task_id", ["HalfCheetah-v5", "Hopper-v5"])
def test_a_split_pool_steps_as_one_pool(task_id):
    # every simulation, subsets across the parts' edge, resets of some ids, episodes ended by a
    # non-finite action; the variants (a simulation's index) and seeds drawn anew each run
    rng = np.random.default_rng()
    n, sizes = 11, (4, 7)
    whole = envs.make_pool(task_id, n, threads=1, variants=np.concatenate([np.arange(4), np.arange(7)]), info=True)
    split = _split(task_id, sizes, info=True)
    with whole, split:
        assert (split.num_envs, split.obs_dim, split.act_dim, split.dt) == (n, whole.obs_dim, whole.act_dim, whole.dt)
        seeds = rng.integers(0, 2**31, n)
        assert split.reset(seeds).tobytes() == whole.reset(seeds).tobytes()
        for t in range(25):
            actions = rng.uniform(-1, 1, (n, whole.act_dim)).astype(np.float32)
            ids = None if t % 3 else np.sort(rng.choice(n, int(rng.integers(1, n)), replace=False))
            if t == 7:
                actions[5, 0] = np.nan
            chosen = actions if ids is None else actions[ids]
            expected = [a.copy() for a in whole.step(chosen, ids)]
            got = split.step(chosen, ids)
            for a, b in zip(got, expected):
                assert a.tobytes() == b.tobytes(), t
            if t % 5 == 4:
                ended = np.sort(rng.choice(n, 3, replace=False))
                assert split.reset(None, ids=ended).tobytes() == whole.reset(None, ids=ended).tobytes()
        for key, value in whole.info().items():
            assert split.info()[key].tobytes() == value.tobytes(), key
        picked = np.array([1, 3, 4, 9])
        for key, value in whole.info(picked).items():
            assert split.info(picked)[key].tobytes() == value.tobytes(), key
        out = np.empty((n, whole.obs_dim))
        actions = rng.uniform(-1, 1, (n, whole.act_dim)).astype(np.float32)
        assert split.step(actions, out=out)[0] is out
        assert out.tobytes() == whole.step(actions)[0].tobytes()


def test_a_waiting_thread_steps_parts_and_the_bits_stay(monkeypatch):
    rng = np.random.default_rng()
    n, sizes, steps = 12, (6, 6), 20
    seeds = rng.integers(0, 2**31, n)
    actions = rng.uniform(-1, 1, (steps, n, 6)).astype(np.float32)
    whole = envs.make_pool("HalfCheetah-v5", n, threads=1, variants=np.tile(np.arange(6), 2), info=False)
    split = _split("HalfCheetah-v5", sizes)
    idle = IdleThreads()
    assert split.share_idle_threads(idle)
    with whole, split:
        expected = [whole.reset(seeds).copy()] + [np.concatenate(whole.step(a)[:2], axis=None) for a in actions]
        first = split.reset(seeds).copy()
        stepped_by = _parts_step_counts(split, monkeypatch)
        idle.start(2)
        helper = threading.Thread(target=idle.finish_and_help)  # a lane that has finished
        helper.start()
        while idle.waiting == 0:
            helper.join(0.001)
        got = [np.concatenate(split.step(a)[:2], axis=None) for a in actions]
        idle.finish_and_help()
        helper.join(5)
        assert not helper.is_alive() and idle.waiting == 0
        # the caller starts with the first part; the helper took the second at least once
        assert threading.get_ident() in stepped_by[0] and helper.ident in stepped_by[1]
        assert first.tobytes() == expected[0].tobytes()
        for a, b in zip(got, expected[1:]):
            assert a.tobytes() == b.tobytes()


def test_split_pool_rejects_mismatched_parts_and_bad_shapes():
    with pytest.raises(ValueError, match="at least one part"):
        envs.SplitPool([])
    cheetah, hopper = envs.make_pool("HalfCheetah-v5", 2, threads=1), envs.make_pool("Hopper-v5", 2, threads=1)
    with pytest.raises(ValueError, match="same task"):
        envs.SplitPool([cheetah, hopper])
    split = envs.SplitPool([cheetah, envs.make_pool("HalfCheetah-v5", 3, threads=1)])
    with split:
        with pytest.raises(ValueError, match=r"actions must have shape \(5, 6\)"):
            split.step(np.zeros((4, 6)))
        with pytest.raises(ValueError, match="seeds must be a sequence of 5 ints"):
            split.reset([1, 2])
    hopper.close()
