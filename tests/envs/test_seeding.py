"""Batched seeding and reset draws: the same states and numbers as numpy's and Gymnasium's own."""

import gymnasium
import numpy as np
import pytest

import envs
from envs import gymnasium_terms
from envs.gymnasium_terms import reset_noise, reset_noise_rows
from envs.seeding import int_words, pcg64_states, reseed, sequence_words


def _fresh_seeds(count: int) -> list[int]:
    """Random seeds of every size: small, 32-bit edges, 63-bit (the engine's), beyond the pool's
    four words (numpy's own hash), drawn anew each run."""
    rng = np.random.default_rng()
    seeds = [0, 1, 2**32 - 1, 2**32, 2**64 - 1, 2**64, 2**128 - 1, 2**128, 2**200 + 3]
    seeds += rng.integers(0, 1000, count).tolist() + rng.integers(0, 2**63, count).tolist()
    seeds += [int(rng.integers(0, 2**62)) << int(rng.integers(1, 150)) for _ in range(count)]
    return seeds


def test_pcg64_states_are_numpys():
    seeds = _fresh_seeds(60)
    for seed, (state, inc) in zip(seeds, pcg64_states(seeds), strict=True):
        expected = np.random.PCG64(seed).state["state"]
        assert (state, inc) == (expected["state"], expected["inc"]), seed
    assert pcg64_states([]) == []
    with pytest.raises(ValueError, match="non-negative"):
        pcg64_states([3, -1])


def test_sequence_words_are_seedsequences_state():
    # entropy lists of every length (SeedSequence mixes words beyond its pool of four further),
    # ints of any size among them, drawn anew each run
    rng = np.random.default_rng()
    for length in range(1, 10):
        rows = [[int(rng.integers(0, 2**62)) >> int(rng.integers(0, 62)) for _ in range(length)] for _ in range(12)]
        rows[0] = [0] * length
        rows[1][-1] = 2**70 + int(rng.integers(0, 2**32))
        words = [[w for value in row for w in int_words(value)] for row in rows]
        for width in sorted({len(w) for w in words}):
            chosen = [k for k, w in enumerate(words) if len(w) == width]
            count = int(rng.integers(1, 9))
            got = sequence_words(np.array([words[k] for k in chosen], np.uint32).T, count)
            for column, k in enumerate(chosen):
                expected = np.random.SeedSequence(rows[k]).generate_state(count, np.uint32)
                assert got[:, column].tolist() == expected.tolist(), rows[k]
    with pytest.raises(ValueError, match="non-negative"):
        int_words(-1)


def test_a_reseeded_generator_draws_as_a_new_one():
    seeds = _fresh_seeds(10)
    generators = [np.random.default_rng() for _ in seeds]
    for g in generators:  # a used generator, with a buffered 32-bit half left over
        g.integers(0, 2**32, 3, dtype=np.uint32)
        assert g.bit_generator.state["has_uint32"] == 1
    reseed(generators, seeds)
    for g, seed in zip(generators, seeds):
        fresh = np.random.default_rng(seed)
        words = g.integers(0, 2**32, 5, dtype=np.uint32)
        assert words.tolist() == fresh.integers(0, 2**32, 5, dtype=np.uint32).tolist()
        assert g.standard_normal(9).tobytes() == fresh.standard_normal(9).tobytes()


@pytest.mark.parametrize("composed", [True, False])
@pytest.mark.parametrize("normal_qvel", [False, True])
def test_reset_noise_rows_are_reset_noise_row_by_row(normal_qvel, composed, monkeypatch):
    """Both ways: the batch's arithmetic on unit uniforms (where this numpy's uniform rounds so, as
    here), and one uniform call per row (a build with a fused multiply-add)."""
    if composed and not gymnasium_terms.UNIFORM_FROM_RANDOM:
        pytest.skip("this numpy's uniform rounds apart from the composed arithmetic (the pool does not use it)")
    monkeypatch.setattr(gymnasium_terms, "UNIFORM_FROM_RANDOM", composed)
    rng = np.random.default_rng()
    n, nq, nv = 7, 9, 8
    scale = float(rng.uniform(1e-3, 1.0))
    init_qpos, init_qvel = rng.normal(size=(n, nq)), rng.normal(size=(n, nv))
    seeds = rng.integers(0, 2**63, n).tolist()
    qpos, qvel = reset_noise_rows([np.random.default_rng(s) for s in seeds], init_qpos, init_qvel, scale, normal_qvel)
    for k, seed in enumerate(seeds):
        q, v = reset_noise(np.random.default_rng(seed), init_qpos[k], init_qvel[k], scale, normal_qvel)
        assert qpos[k].tobytes() == q.tobytes() and qvel[k].tobytes() == v.tobytes()


@pytest.mark.parametrize("task_id", ["HalfCheetah-v5", "Hopper-v5", "han/Go1Walk-v0"])
def test_mixed_resets_match_gymnasium(task_id):
    """Re-seeding some envs of a used pool and continuing the others' generators, as env.reset(seed)
    and env.reset() do (Go1 draws its own reset, one simulation at a time)."""
    seeds = np.random.default_rng().integers(0, 2**63, 5).tolist()
    with envs.make_pool(task_id, 3, threads=1) as pool:
        pool.reset(seeds[:3])
        obs = pool.reset([seeds[3], None, seeds[4]]).copy()
        refs = [gymnasium.make(task_id) for _ in range(3)]
        try:
            for env, seed in zip(refs, seeds[:3]):
                env.reset(seed=seed)
            expected = [refs[0].reset(seed=seeds[3])[0], refs[1].reset()[0], refs[2].reset(seed=seeds[4])[0]]
        finally:
            for env in refs:
                env.close()
    for row, want in zip(obs, expected):
        assert row.tobytes() == want.tobytes()
