"""engine.compiled against the numpy code it replaced, bit for bit, on fresh random inputs."""

from __future__ import annotations

import numpy as np
import pytest

from engine import compiled
from engine.normalization import RunningNorm


def _spread(rng: np.random.Generator, shape, decades: float = 3.0) -> np.ndarray:
    return rng.standard_normal(shape) * 10.0 ** rng.uniform(-decades, decades, shape)


def test_accumulate_deviations_is_numpys_three_updates():
    rng = np.random.default_rng()
    n, d = 37, 11
    obs, shift = _spread(rng, (n, d)), _spread(rng, (n, d))
    s1, s2 = _spread(rng, (n, d)), np.abs(_spread(rng, (n, d)))
    counts = rng.integers(0, 100, n)
    want1, want2, want_counts = s1.copy(), s2.copy(), counts.copy()
    dev = obs - shift
    want1 += dev
    want2 += dev * dev
    want_counts += 1
    assert compiled.accumulate_deviations(obs, shift, s1, s2, counts)
    assert s1.tobytes() == want1.tobytes() and s2.tobytes() == want2.tobytes()
    assert np.array_equal(counts, want_counts)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_accumulate_deviations_leaves_everything_alone_on_a_non_finite_deviation(bad):
    rng = np.random.default_rng()
    obs, shift = rng.standard_normal((5, 4)), rng.standard_normal((5, 4))
    obs[int(rng.integers(5)), int(rng.integers(4))] = bad
    s1, s2, counts = np.ones((5, 4)), np.ones((5, 4)), np.zeros(5, np.int64)
    assert not compiled.accumulate_deviations(obs, shift, s1, s2, counts)
    assert (s1 == 1).all() and (s2 == 1).all() and (counts == 0).all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("clip", [None, 10.0, 0.3])
def test_normalize_into_is_running_norm_normalize(dtype, clip):
    rng = np.random.default_rng()
    d = 17
    norm = RunningNorm(d)
    norm.update(_spread(rng, (500, d), 2.0))
    obs = _spread(rng, (64, d), 2.0)
    obs[0, :3] = [np.nan, np.inf, -np.inf]
    want = np.empty(obs.shape, dtype)
    norm.normalize(obs, clip=clip, out=want)
    got = np.empty(obs.shape, dtype)
    bound = np.inf if clip is None else clip
    compiled.normalize_into(obs, norm.mean, norm.std, np.array([-bound, bound], dtype), got)
    assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("bound", [1.0, 0.7])
def test_clip_in_place_is_np_clip(dtype, bound):
    rng = np.random.default_rng()
    values = (rng.standard_normal((50, 6)) * 2).astype(dtype)
    values[0, :4] = [np.nan, np.inf, -np.inf, -0.0]
    want = np.clip(values, -bound, bound)
    compiled.clip_in_place(values, np.array([-bound, bound], dtype))
    assert values.tobytes() == want.tobytes()
