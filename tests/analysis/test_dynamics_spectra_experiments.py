"""engine.analysis on synthetic signals: plasticity, the fixed-point criterion, spectra, PCA, self-distance,
collision/recovery, freeze, CIs, parsers and the atomic JSON writer."""

import json
import math

import numpy as np
import pytest

from engine.analysis import (
    collision_analysis,
    convergence_ratio,
    convergence_verdict,
    distance_to,
    dominant_frequencies,
    dominant_frequency,
    freeze_effect,
    mean_ci,
    moving_average,
    pca_embedding,
    phase_summary,
    self_distance,
    shared_pca,
    spectrum,
    total_plasticity,
    write_json,
)
from engine.analysis.inputs import AnalysisError, parse_mass, parse_times
from engine.files import read_json

SHAPES = ((3, 4), (2, 3))  # 12 + 6 weights


def toy_weights(T=50, seed=0):
    return np.random.default_rng(seed).normal(size=(T + 1, 18))


def test_total_plasticity_sums_layer_frobenius_norms():
    W = np.zeros((3, 18))
    W[1, :12] = 1.0  # layer 0 changes by a 3x4 block of ones: norm sqrt(12)
    W[2, :12] = 1.0
    W[2, 12:] = 2.0  # then layer 1 by a 2x3 block of twos: norm sqrt(24)
    dW = total_plasticity(W, SHAPES)
    assert dW.shape == (2,)
    assert np.allclose(dW, [math.sqrt(12), math.sqrt(24)])
    # not the norm of the whole vector: layers are summed
    W2 = np.zeros((2, 18))
    W2[1] = 1.0
    assert np.isclose(total_plasticity(W2, SHAPES)[0], math.sqrt(12) + math.sqrt(6))
    with pytest.raises(ValueError):
        total_plasticity(W2[:, :17], SHAPES)


def test_convergence_decaying_is_fixed_point_and_oscillation_is_not():
    t = np.arange(1000)
    rng = np.random.default_rng(1)
    decaying = np.exp(-t / 30.0) + 1e-4 * rng.random(1000)
    oscillating = 0.5 + 0.4 * np.abs(np.sin(2 * np.pi * t / 17.0))
    fp = convergence_verdict(decaying)
    lc = convergence_verdict(oscillating)
    assert fp["fixed_point"] and fp["ratio"] < 0.2
    assert not lc["fixed_point"] and 0.8 < lc["ratio"] < 1.3
    assert fp["early_updates"] == 50 and fp["late_updates"] == 950
    # rho decides: a 0.5 ratio converges for rho 0.9, not for rho 0.4
    half = np.r_[np.ones(50), 0.5 * np.ones(950)]
    assert convergence_verdict(half, 0.9)["fixed_point"]
    assert not convergence_verdict(half, 0.4)["fixed_point"]
    assert convergence_ratio([fp, lc, True, False]) == 0.5


def test_convergence_uses_update_steps_only():
    # tau = 4: updates at t = 0, 4, 8, ...; a constant per-update change is no convergence
    dW = np.zeros(400)
    dW[::4] = 1.0
    v = convergence_verdict(dW, update_every=4)
    assert v["early_updates"] + v["late_updates"] == 100
    assert v["ratio"] == pytest.approx(1.0) and not v["fixed_point"]
    with pytest.raises(ValueError):
        convergence_verdict([1.0])


def test_spectrum_of_a_known_sine():
    dt, T, f, a = 0.05, 400, 2.5, 0.7
    t = np.arange(T) * dt
    x = a * np.sin(2 * np.pi * f * t) + 3.0
    freqs, amp = spectrum(x, dt)
    assert freqs[1] == pytest.approx(1 / (T * dt)) and freqs[-1] == pytest.approx(0.5 / dt)
    peak = np.argmax(amp)
    assert freqs[peak] == pytest.approx(f)
    assert amp[peak] == pytest.approx(a, rel=1e-6)
    assert amp[0] < 1e-9  # the mean is removed
    both = np.stack([x, 0.3 * np.cos(2 * np.pi * 1.0 * t)], axis=1)
    assert np.allclose(dominant_frequencies(both, dt), [2.5, 1.0])
    assert dominant_frequency(both, dt) == pytest.approx(2.5)  # the larger amplitude wins the summed spectrum
    # a drift plus a small sine: the linear detrend finds the sine
    drift = 5 * t / t[-1] + 0.05 * np.sin(2 * np.pi * 4.0 * t)
    assert dominant_frequency(drift, dt, "linear") == pytest.approx(4.0)
    assert np.isnan(dominant_frequencies(np.ones((T, 1)), dt)[0])


def test_self_distance_matrix_on_a_toy_trajectory():
    W = toy_weights(30)
    idx, D = self_distance(W, SHAPES)
    assert idx.tolist() == list(range(31)) and D.shape == (31, 31)
    assert np.allclose(D, D.T) and np.all(np.diag(D) == 0)
    i, j = 3, 17
    direct = np.linalg.norm(W[i, :12] - W[j, :12]) + np.linalg.norm(W[i, 12:] - W[j, 12:])
    assert D[i, j] == pytest.approx(direct)
    assert np.allclose(D[5], distance_to(W, W[5], SHAPES))
    # consecutive entries are the total plasticity
    assert np.allclose(np.diag(D, 1), total_plasticity(W, SHAPES))
    idx, D = self_distance(toy_weights(999), SHAPES, max_snapshots=100)
    assert len(idx) == 100 and idx[0] == 0 and idx[-1] == 999 and D.shape == (100, 100)
    # a trajectory that leaves and comes back: its end is at distance 0 from its start
    loop = np.concatenate([W[:10], W[:10][::-1]])
    _, D = self_distance(loop, SHAPES)
    assert D[0, -1] == 0


def test_pca_shapes_and_shared_basis():
    W = toy_weights(40)
    out = pca_embedding(W)
    assert out["embedding"].shape == (41, 2)
    assert out["components"].shape == (2, 18)
    assert 0 < out["explained_variance_ratio"].sum() <= 1
    trajs = [toy_weights(40, s) for s in range(3)] + [toy_weights(20, 9)]
    shared = shared_pca(trajs)
    assert [e.shape for e in shared["embeddings"]] == [(41, 2)] * 3 + [(21, 2)]
    # one basis: projecting a trajectory alone in that basis gives the same points
    from sklearn.decomposition import PCA
    from sklearn.preprocessing import StandardScaler

    data = np.concatenate(trajs)
    scaler = StandardScaler().fit(data)
    pca = PCA(2, svd_solver="full").fit(scaler.transform(data))
    assert np.allclose(np.abs(pca.transform(scaler.transform(trajs[1]))), np.abs(shared["embeddings"][1]))
    # non-finite snapshots (a stopped rollout) come back NaN and stay out of the fit
    cut = trajs[0].copy()
    cut[30:] = np.nan
    e = shared_pca([cut])["embedding"]
    assert np.isnan(e[30:]).all() and np.isfinite(e[:30]).all()


def test_collision_recovery_and_weight_return():
    dt, T = 0.05, 600
    rewards = np.full(T, 5.0)
    contact = np.zeros(T, bool)
    contact[200:203] = True
    rewards[200:240] = 0.0  # the gait breaks for 2 s, then comes back
    W = np.zeros((T + 1, 18))
    W[:, 0] = 1.0 + 1e-5 * np.sin(np.arange(T + 1))  # a fixed point with tiny jitter
    W[201:300, 1] = np.linspace(0.0, 0.5, 99)  # pushed away after the collision ...
    W[300:350, 1] = np.linspace(0.5, 0.0, 50)  # ... and back
    out = collision_analysis(contact, rewards, dt, W, SHAPES)
    assert out["hit"] and out["collision_step"] == 200
    assert out["collision_time_s"] == pytest.approx(201 * dt)
    assert out["baseline_reward"] == pytest.approx(5.0)
    assert out["reward_drop"] == pytest.approx(5.0)  # the 1 s trailing mean reaches 0
    assert out["recovered"] and 2.0 <= out["recovery_time_s"] <= 3.0
    assert out["max_excursion"] > 0.4
    assert out["weights_return"] and out["return_distance"] < 1e-3
    assert out["distance_before_after"] < 1e-3
    # weights that settle elsewhere do not return
    W2 = W.copy()
    W2[300:, 1] = 0.5
    assert not collision_analysis(contact, rewards, dt, W2, SHAPES)["weights_return"]
    # a reward that never comes back
    r2 = rewards.copy()
    r2[200:] = 0.0
    assert collision_analysis(contact, r2, dt)["recovered"] is False
    assert collision_analysis(np.zeros(T, bool), rewards, dt) == {"hit": False, "steps": T, "dt": dt}


def test_freeze_effect_and_moving_average():
    r = np.r_[np.full(100, 2.0), np.full(100, -1.0)]
    c = np.full(200, 2.0)
    out = freeze_effect(r, 100, c)
    assert out["reward_before"] == 2.0 and out["reward_after"] == -1.0 and out["after_vs_control"] == -3.0
    with pytest.raises(ValueError):
        freeze_effect(r, 0)
    assert np.allclose(moving_average([1, 2, 3, 4], 2), [1, 1.5, 2.5, 3.5])
    phases = phase_summary(np.r_[np.ones(10), 3 * np.ones(10)], [10], 0.1)
    assert [p["mean"] for p in phases] == [1.0, 3.0] and phases[1]["start_s"] == pytest.approx(1.0)


def test_mean_ci_matches_student_t():
    from scipy import stats

    x = np.random.default_rng(0).normal(3.0, 2.0, 30)
    ci = mean_ci(x)
    lo, hi = stats.t.interval(0.95, 29, loc=x.mean(), scale=stats.sem(x))
    assert ci["n"] == 30 and ci["ci_low"] == pytest.approx(lo) and ci["ci_high"] == pytest.approx(hi)
    assert math.isnan(mean_ci([1.0])["half_width"])


@pytest.mark.parametrize("text", ["50kg", "50 kg", "50", " 50KG ", "12.5kg", 50, 7.5])
def test_parse_mass_accepts(text):
    assert parse_mass(text) == pytest.approx(float(str(text).lower().replace("kg", "")))


@pytest.mark.parametrize("text", ["50 lb", "kg", "", "fifty", "-5kg", "0", "50kgs", "5 0kg", "nan", True])
def test_parse_mass_rejects_with_one_line(text):
    with pytest.raises(AnalysisError) as info:
        parse_mass(text)
    assert "\n" not in str(info.value)


def test_parse_times():
    assert parse_times("16.6s,33.3s") == [16.6, 33.3]
    assert parse_times("5, 10") == [5.0, 10.0]
    for bad in ("10s,5s", "a,b", "", "-1s"):
        with pytest.raises(AnalysisError):
            parse_times(bad)


def test_write_json_is_atomic_and_strict(tmp_path):
    path = tmp_path / "out" / "summary.json"
    data = {"a": np.float32(1.5), "b": np.array([1, 2]), "c": float("nan"), "d": (np.bool_(True),), "e": -np.inf}
    write_json(path, data)
    text = json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert text == {"a": 1.5, "b": [1, 2], "c": {"__float__": "nan"}, "d": [True], "e": {"__float__": "-inf"}}
    back = read_json(path)  # the one convention of engine.files reads back losslessly
    assert np.isnan(back["c"]) and back["e"] == -np.inf
    assert [p.name for p in path.parent.iterdir()] == ["summary.json"]  # no temporary file left
    with pytest.raises(TypeError):
        write_json(path, {"x": object()})
    assert json.loads(path.read_text())["a"] == 1.5  # the old file survives a failed write
    assert [p.name for p in path.parent.iterdir()] == ["summary.json"]


def test_pca_looks_at_layer_0_by_default_and_at_all_layers_on_request():
    from engine.analysis.dynamics import pca_layers

    W = toy_weights()
    assert pca_layers(W, SHAPES).shape[-1] == 12 and np.array_equal(pca_layers(W, SHAPES), W[:, :12])
    assert np.array_equal(pca_layers(W, SHAPES, "1"), W[:, 12:]) and pca_layers(W, SHAPES, "all") is not None
    assert pca_layers(W, SHAPES, "all").shape == W.shape
    for bad in ("2", "-1", "x"):
        with pytest.raises(ValueError, match="layer index"):
            pca_layers(W, SHAPES, bad)
