"""RunningNorm: Chan's merge against numpy, worker deltas, non-finite rows, normalize, state round trips."""

import numpy as np
import pytest

from engine.checkpoint import flatten_state, load_checkpoint, save_checkpoint, unflatten_state
from engine.normalization import RunningNorm


@pytest.fixture
def rng():
    """Fresh data every run; the seed is printed on failure so a failure can be replayed."""
    seed = np.random.SeedSequence().entropy
    print(f"data seed: {seed}")
    return np.random.default_rng(seed)


def random_batches(rng, dim, count):
    """Batches of random sizes (some empty) with offsets and scales that differ per dimension."""
    offset = rng.normal(0, 100, dim)
    scale = rng.lognormal(0, 2, dim)
    return [offset + scale * rng.standard_normal((int(rng.integers(0, 60)), dim)) for _ in range(count)]


def test_update_matches_numpy_for_random_splits(rng):
    dim = 7
    batches = random_batches(rng, dim, 12)
    everything = np.concatenate(batches)
    for _ in range(5):
        norm = RunningNorm(dim)
        for index in rng.permutation(len(batches)):
            norm.update(batches[index])
        assert norm.count == len(everything)
        np.testing.assert_allclose(norm.mean, everything.mean(axis=0), rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(norm.var, everything.var(axis=0), rtol=1e-9)


def test_deltas_from_workers_merge_like_one_pass(rng):
    dim = 5
    batches = random_batches(rng, dim, 9)
    everything = np.concatenate(batches)
    driver = RunningNorm(dim)
    deltas = [driver.delta_from(batch) for batch in batches]  # "remote" statistics
    assert driver.count == 0, "delta_from must not change the normalizer"
    for index in rng.permutation(len(deltas)):
        count, mean, m2 = deltas[index]
        driver.merge(count, mean, m2)
    np.testing.assert_allclose(driver.mean, everything.mean(axis=0), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(driver.var, everything.var(axis=0), rtol=1e-9)


def test_merge_is_associative(rng):
    dim = 4
    parts = []
    for batch in random_batches(rng, dim, 3):
        part = RunningNorm(dim)
        part.update(batch)
        parts.append(part)
    a, b, c = parts

    left = a.copy()
    left.merge_from(b)
    left.merge_from(c)
    bc = b.copy()
    bc.merge_from(c)
    right = a.copy()
    right.merge_from(bc)
    assert left.count == right.count
    np.testing.assert_allclose(left.mean, right.mean, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(left.m2, right.m2, rtol=1e-10)


def test_initial_state_is_identity_and_empty_updates_are_noops():
    norm = RunningNorm(3)
    x = np.array([[0.5, -2.0, 3.0]])
    np.testing.assert_allclose(norm.normalize(x), x, rtol=1e-7)
    np.testing.assert_allclose(norm.normalize(x, clip=1.0), [[0.5, -1.0, 1.0]], rtol=1e-7)
    assert norm.update(np.zeros((0, 3))) == 0
    norm.merge(0, np.zeros(3), np.zeros(3))
    assert norm.count == 0
    np.testing.assert_array_equal(norm.var, np.ones(3))


def test_constant_dimension_does_not_explode():
    norm = RunningNorm(2)
    data = np.column_stack([np.linspace(-1, 1, 100), np.full(100, 4.0)])
    norm.update(data)
    assert norm.var[1] == 0.0
    out = norm.normalize(np.array([0.0, 5.0]))
    # Floor 1e-2 -> std >= 0.1: a unit jump on the frozen dim becomes ~10, not ~1e4.
    assert 9.0 < out[1] < 10.5
    assert RunningNorm(2, var_floor=0.0).normalize(np.zeros(2)).tolist() == [0.0, 0.0]


def test_normalize_shapes_out_and_dtype(rng):
    norm = RunningNorm(3)
    norm.update(rng.normal(2.0, 3.0, (200, 3)))
    x = rng.normal(size=(4, 5, 3))
    expected = (x - norm.mean) / np.sqrt(np.maximum(norm.var, 1e-2) + 1e-8)
    np.testing.assert_allclose(norm.normalize(x), expected, rtol=1e-12)
    buffer = np.empty(x.shape, dtype=np.float32)
    result = norm.normalize(x, out=buffer)
    assert result is buffer
    np.testing.assert_allclose(buffer, expected, rtol=1e-5)
    in_place = x.copy()
    norm.normalize(in_place, clip=0.5, out=in_place)
    np.testing.assert_allclose(in_place, np.clip(expected, -0.5, 0.5), rtol=1e-12)
    with pytest.raises(ValueError):
        norm.normalize(np.zeros(4))


def test_mask_and_non_finite_rows_are_excluded(rng):
    norm = RunningNorm(2)
    obs = rng.normal(size=(3, 10, 2))  # (population, steps, dim)
    alive = np.ones((3, 10), dtype=bool)
    alive[1, 6:] = False  # episode of member 1 ended at step 6
    obs[2, 3, 0] = np.nan  # a diverged step
    used = norm.update(obs, mask=alive)
    keep = alive.copy()
    keep[2, 3] = False
    assert used == keep.sum()
    np.testing.assert_allclose(norm.mean, obs[keep].mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(norm.var, obs[keep].var(axis=0), rtol=1e-12)


def test_state_round_trip_through_checkpoint(tmp_path, rng):
    norm = RunningNorm(6)
    norm.update(rng.normal(size=(50, 6)))
    arrays, scalars = flatten_state("obs_norm", norm.state_dict())
    save_checkpoint(tmp_path / "c", arrays, {"state": scalars})
    loaded_arrays, meta = load_checkpoint(tmp_path / "c")
    restored = RunningNorm(6)
    restored.load_state_dict(unflatten_state("obs_norm", loaded_arrays, meta["state"]))
    batch = rng.normal(size=(30, 6))
    norm.update(batch)
    restored.update(batch)
    assert restored.count == norm.count
    np.testing.assert_array_equal(restored.mean, norm.mean)
    np.testing.assert_array_equal(restored.m2, norm.m2)
    with pytest.raises(ValueError):
        RunningNorm(5).load_state_dict(norm.state_dict())


def test_bad_arguments():
    with pytest.raises(ValueError):
        RunningNorm(0)
    with pytest.raises(ValueError):
        RunningNorm(3).update(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        RunningNorm(3).merge(-1, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError):
        RunningNorm(3).merge_from(RunningNorm(2))
