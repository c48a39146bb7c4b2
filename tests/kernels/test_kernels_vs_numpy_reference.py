"""Taichi kernels against their float64 numpy references, with fresh random inputs every run."""

import numpy as np
import pytest

import kernels
from kernels._common import NORMALIZATIONS
from kernels.reference import ReferenceGRUPolicy, ReferenceHebbianMLP, ReferenceStaticMLP

ODD_POPULATION = 7
NETS = {"two-layer": (5, 4, 3), "three-layer": (6, 5, 4, 2)}


def fresh_rng():
    seed = np.random.SeedSequence().entropy
    print("random seed", seed)  # shown on failure, so a failing draw can be replayed
    return np.random.default_rng(seed)


def assert_close(actual, expected, tol, what):
    """Normwise error: absolute while values stay in [-1, 1], relative to the largest entry once
    they leave it (plain HNNs and Oja's rule with a negative rate grow without bound)."""
    actual, expected = np.asarray(actual, np.float64), np.asarray(expected, np.float64)
    finite = np.isfinite(expected)
    assert np.array_equal(finite, np.isfinite(actual)), f"{what}: non-finite entries differ"
    scale = max(1.0, np.abs(expected[finite]).max(initial=0.0))
    err = np.abs(actual[finite] - expected[finite]).max(initial=0.0) / scale
    assert err <= tol, f"{what}: error {err:.3g} > {tol}"


def run_pair(net, ref, rng, steps, tol, update_every, eta_scale=1.0):
    net.update_every = update_every
    genomes = rng.uniform(-1, 1, (net.population, net.genome_size))
    if eta_scale != 1.0:
        start = 0
        for o, i in net.layer_shapes:  # the fifth (out, in) block of each layer is eta
            genomes[:, start + 4 * o * i : start + 5 * o * i] *= eta_scale
            start += 5 * o * i
    net.set_genomes(genomes)
    ref.set_genomes(genomes)
    seed = int(rng.integers(1 << 31))
    net.reset(seed=seed)
    ref.reset(seed=seed)
    for t in range(steps):
        obs = rng.normal(0, 1.5, (net.population, net.sizes[0]))
        assert_close(net.step(obs), ref.step(obs), tol, f"actions at step {t}")
        for k, (w, w_ref) in enumerate(zip(net.weights(), ref.weights())):
            ok = ~ref.nonfinite
            assert_close(w[ok], w_ref[ok], tol, f"layer {k} weights at step {t}")
    np.testing.assert_array_equal(net.nonfinite(), ref.nonfinite)


@pytest.mark.parametrize("dtype,steps,tol", [("float64", 100, 1e-9), ("float32", 20, 1e-4)])
@pytest.mark.parametrize("net_name", list(NETS))
@pytest.mark.parametrize("window", [1, 2, 10])
@pytest.mark.parametrize("normalization", NORMALIZATIONS)
def test_hebbian_matches_reference(normalization, window, net_name, dtype, steps, tol):
    rng = fresh_rng()
    sizes = NETS[net_name]
    net = kernels.HebbianMLP(sizes, ODD_POPULATION, window=window, normalization=normalization, clip=0.05, dtype=dtype)
    for update_every in (1, 3):  # one compiled kernel serves every timescale
        ref = ReferenceHebbianMLP(
            sizes, ODD_POPULATION, window=window, update_every=update_every, normalization=normalization, clip=0.05
        )
        # Unbounded rules in float32 are ill-conditioned: weights that grow without limit make
        # every rounding error grow with them, and a chaotic net then amplifies it. Slower rates
        # keep those runs a test of the arithmetic rather than of float32's conditioning.
        unbounded = dtype == "float32" and normalization in ("none", "oja")
        run_pair(net, ref, rng, steps, tol, update_every, eta_scale=0.1 if unbounded else 1.0)
    net.close()


def test_constant_eta_rule_matches_reference():
    rng = fresh_rng()
    net = kernels.HebbianMLP((5, 4, 3), 9, window=2, update_every=2, rule="abcd", eta=0.1, dtype="float64")
    ref = ReferenceHebbianMLP((5, 4, 3), 9, window=2, update_every=2, rule="abcd", eta=0.1)
    assert net.genome_size == 4 * (5 * 4 + 4 * 3)
    run_pair(net, ref, rng, 50, 1e-9, 2)


def test_update_timing_and_moving_average_by_hand():
    """One 1x1 layer, A only: the update uses the mean of the filled slots and runs at t = 0, tau, 2tau."""
    net = kernels.HebbianMLP((1, 1), 1, window=3, update_every=2, normalization="none", dtype="float64")
    genome = np.array([[1.0, 0.0, 0.0, 0.0, 0.5]])  # A, B, C, D, eta
    net.set_genomes(genome)
    w = 0.05
    net.reset(weights=[np.array([[[w]]])])
    inputs, posts = [0.3, -0.8, 0.6, 0.9, -0.2], []
    for t, x in enumerate(inputs):
        action = net.step(np.array([[x]]))[0, 0]
        assert action == pytest.approx(np.tanh(w * x), abs=1e-14)  # computed before the update
        posts.append(action)
        if t % 2 == 0:
            recent = slice(max(0, t - 2), t + 1)
            pre, post = np.mean(inputs[recent]), np.mean(posts[recent])
            w += 0.5 * pre * post
        assert net.weights()[0][0, 0, 0] == pytest.approx(w, abs=1e-14)


def test_max_normalization_bounds_every_layer():
    rng = fresh_rng()
    net = kernels.HebbianMLP((8, 16, 2), 5, normalization="max", dtype="float64")
    net.set_genomes(rng.uniform(-1, 1, (5, net.genome_size)))
    net.reset(seed=1)
    for _ in range(30):
        net.step(rng.normal(size=(5, 8)))
    for w in net.weights():
        np.testing.assert_allclose(np.abs(w).max(axis=(1, 2)), 1.0, rtol=1e-12)


def test_freezing_stops_only_masked_individuals():
    rng = fresh_rng()
    P = 6
    net = kernels.HebbianMLP((5, 4, 3), P, window=2, dtype="float64")
    net.set_genomes(rng.uniform(-1, 1, (P, net.genome_size)))
    net.reset(seed=2)
    net.step(rng.normal(size=(P, 5)))
    before = net.weights()
    mask = np.array([True, False, True, False, False, True])
    net.set_plastic(mask)
    for _ in range(5):
        net.step(rng.normal(size=(P, 5)))
    after = net.weights()
    for w0, w1 in zip(before, after):
        np.testing.assert_array_equal(w0[~mask], w1[~mask])
        assert np.all(np.abs(w0[mask] - w1[mask]).max(axis=(1, 2)) > 0)


def test_set_genomes_mid_episode_keeps_weights_and_switches_rule():
    rng = fresh_rng()
    P = 3
    net = kernels.HebbianMLP((5, 4, 3), P, window=2, dtype="float64")
    ref = ReferenceHebbianMLP((5, 4, 3), P, window=2)
    g1, g2 = rng.uniform(-1, 1, (2, P, net.genome_size))
    for m in (net, ref):
        m.set_genomes(g1)
        m.reset(seed=4)
    obs = rng.normal(size=(10, P, 5))
    for t in range(5):
        net.step(obs[t]), ref.step(obs[t])
    before = net.weights()
    net.set_genomes(g2)
    ref.set_genomes(g2)
    for w0, w1 in zip(before, net.weights()):
        np.testing.assert_array_equal(w0, w1)
    for t in range(5, 10):
        assert_close(net.step(obs[t]), ref.step(obs[t]), 1e-9, "actions after the switch")


def test_diverging_individuals_are_flagged_and_isolated():
    """Oja's decay with a negative rate grows weights geometrically until float32 overflows."""
    P = 4
    net = kernels.HebbianMLP((3, 3, 2), P, normalization="oja", dtype="float32")
    genomes = np.zeros((P, net.genome_size), np.float32)
    eta = net.genome_size // 2 - 9 - 6  # layout check below instead of magic offsets
    layer0 = 5 * 9
    genomes[1, 4 * 9 : 5 * 9] = -50.0  # layer 0 eta of individual 1
    genomes[1, layer0 + 4 * 6 : layer0 + 5 * 6] = -50.0  # layer 1 eta
    genomes[1, 3 * 9 : 4 * 9] = 1.0  # D keeps post away from 0
    net.set_genomes(genomes)
    net.reset(seed=0)
    obs = np.ones((P, 3), np.float32)
    for _ in range(200):
        actions = net.step(obs)
    flags = net.nonfinite()
    assert flags.tolist() == [False, True, False, False]
    healthy = np.delete(np.arange(P), 1)
    assert np.isfinite(actions[healthy]).all()
    assert all(np.isfinite(w[healthy]).all() for w in net.weights())
    del eta


@pytest.mark.parametrize("bias", [False, True])
def test_static_mlp_matches_reference(bias):
    rng = fresh_rng()
    net = kernels.StaticMLP((6, 9, 3), ODD_POPULATION, bias=bias, dtype="float64")
    ref = ReferenceStaticMLP((6, 9, 3), ODD_POPULATION, bias=bias)
    genomes = rng.normal(size=(ODD_POPULATION, net.genome_size))
    net.set_genomes(genomes)
    ref.set_genomes(genomes)
    for t in range(20):
        obs = rng.normal(size=(ODD_POPULATION, 6))
        assert_close(net.step(obs), ref.step(obs), 1e-12, f"static actions at step {t}")


def test_gru_matches_reference():
    rng = fresh_rng()
    net = kernels.GRUPolicy(6, 5, 3, ODD_POPULATION, dtype="float64")
    ref = ReferenceGRUPolicy(6, 5, 3, ODD_POPULATION)
    genomes = rng.normal(size=(ODD_POPULATION, net.genome_size))
    net.set_genomes(genomes)
    ref.set_genomes(genomes)
    for t in range(30):
        obs = rng.normal(size=(ODD_POPULATION, 6))
        assert_close(net.step(obs), ref.step(obs), 1e-12, f"GRU actions at step {t}")
    np.testing.assert_allclose(net.hidden_state(), ref.h, atol=1e-12)
    net.reset()
    ref.reset()
    obs = rng.normal(size=(ODD_POPULATION, 6))
    assert_close(net.step(obs), ref.step(obs), 1e-12, "GRU actions after reset")


# (obs_dim, act_dim) of the Gymnasium tasks and the paper's parameter counts.
TASKS = {
    "Swimmer": (8, 2, 800, 805, 73, 782, 12),
    "Hopper": (11, 3, 1120, 1113, 74, 1137, 14),
    "HalfCheetah": (17, 6, 1840, 1830, 76, 1893, 17),
    "Walker2d": (17, 6, 1840, 1830, 76, 1893, 17),
}


@pytest.mark.parametrize("task", list(TASKS))
def test_parameter_counts_match_the_paper(task):
    obs, act, han, mlp_bias, bias_hidden, gru, gru_hidden = TASKS[task]
    assert ReferenceHebbianMLP((obs, 16, act), 1).genome_size == han
    assert ReferenceStaticMLP((obs, 80, act), 1).genome_size == han
    assert ReferenceStaticMLP((obs, bias_hidden, act), 1, bias=True).genome_size == mlp_bias
    assert ReferenceGRUPolicy(obs, gru_hidden, act, 1).genome_size == gru


def test_taichi_classes_report_the_same_counts():
    assert kernels.HebbianMLP((8, 16, 2), 1).genome_size == 800
    assert kernels.StaticMLP((17, 80, 6), 1).genome_size == 1840
    assert kernels.GRUPolicy(11, 14, 3, 1).genome_size == 1137


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(normalization="l2"), "normalization"),
        (dict(rule="oja"), "rule"),
        (dict(dtype="float16"), "dtype"),
        (dict(window=0), "window"),
        (dict(update_every=0), "update_every"),
        (dict(sizes=(5,)), "sizes"),
        (dict(population=0), "population"),
        (dict(clip=-1.0), "clip"),
        (dict(init_range=0.0), "init_range"),
        (dict(init_range=float("nan")), "init_range"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    args = dict(sizes=(5, 4, 3), population=3)
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        kernels.HebbianMLP(**args)


def test_initial_weight_range_matches_reference():
    rng = fresh_rng()
    r = float(rng.uniform(0.5, 2.0))
    seeds = rng.integers(1 << 31, size=ODD_POPULATION)
    net = kernels.HebbianMLP((5, 4, 3), ODD_POPULATION, dtype="float64", init_range=r)
    ref = ReferenceHebbianMLP((5, 4, 3), ODD_POPULATION, init_range=r)
    net.reset(seed=seeds)
    ref.reset(seed=seeds)
    for w, w_ref in zip(net.weights(), ref.weights()):
        np.testing.assert_array_equal(w, w_ref)
        assert np.abs(w).max() <= r
    # 32 draws all inside the default U(-0.1, 0.1) would mean the range was ignored
    assert max(np.abs(w).max() for w in net.weights()) > 0.1
    default = kernels.HebbianMLP((5, 4, 3), ODD_POPULATION, dtype="float64")
    default.reset(seed=seeds)
    assert max(np.abs(w).max() for w in default.weights()) <= 0.1


def test_bad_shapes_name_the_argument():
    net = kernels.HebbianMLP((5, 4, 3), 3)
    with pytest.raises(ValueError, match="obs"):
        net.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="genomes"):
        net.set_genomes(np.zeros((3, net.genome_size + 1)))
    with pytest.raises(ValueError, match="mask"):
        net.set_plastic(np.ones(3))
    with pytest.raises(ValueError, match="weights"):
        net.reset(weights=[np.zeros((3, 5, 4)), np.zeros((3, 3, 4))])
    with pytest.raises(ValueError, match="obs"):
        net.step(np.array([["a"] * 5] * 3))


def test_init_is_idempotent_and_refuses_conflicting_settings():
    kernels.init()
    kernels.init()
    with pytest.raises(RuntimeError, match="once per process"):
        kernels.init(arch="cuda")


@pytest.mark.parametrize(
    "make",
    [
        lambda P: kernels.HebbianMLP((5, 4, 3), P, window=3, update_every=2),
        lambda P: kernels.StaticMLP((5, 4, 3), P, bias=True),
        lambda P: kernels.GRUPolicy(5, 4, 3, P),
    ],
)
def test_an_individual_computes_the_same_alone_or_in_a_population(make):
    """Bitwise: a shard of one must give what the same individual gives inside a larger population."""
    rng = fresh_rng()
    alone, crowd = make(1), make(5)
    genome = rng.uniform(-1, 1, (1, alone.genome_size)).astype(np.float32)
    alone.set_genomes(genome)
    crowd.set_genomes(np.repeat(genome, 5, axis=0))
    if isinstance(alone, kernels.HebbianMLP):
        w0 = [rng.uniform(-0.1, 0.1, (1, o, i)) for o, i in alone.layer_shapes]
        alone.reset(weights=w0)
        crowd.reset(weights=[np.repeat(w, 5, axis=0) for w in w0])
    for _ in range(30):
        obs = rng.normal(size=(1, 5))
        np.testing.assert_array_equal(alone.step(obs)[0], crowd.step(np.repeat(obs, 5, axis=0))[3])
