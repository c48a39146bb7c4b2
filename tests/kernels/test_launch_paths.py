"""The kernels' launch paths: serial, parallel and adaptive builds and the fast launch agree bit for bit."""

import numpy as np
import pytest

import kernels


def _small_adaptive(cls):
    """`cls` with the adaptive serial/parallel choice enabled for tiny populations (tests stay fast)."""
    return type(f"Adaptive{cls.__name__}", (cls,), {"PARALLEL_MIN_POPULATION": 8})


def _hebbian(norm, dtype, rule="eta_abcd"):
    def build(cls, P, threads):
        return cls(
            (5, 4, 3),
            P,
            window=3,
            update_every=2,
            normalization=norm,
            clip=0.05,
            rule=rule,
            dtype=dtype,
            threads=threads,
        )

    return build


POLICIES = {
    **{
        f"hebbian-{norm}-{dtype}": _hebbian(norm, dtype)
        for norm in ("max", "none", "clip", "oja")
        for dtype in ("float32", "float64")
    },
    # one eta for every weight: the serial and parallel builds of Oja's decay once rounded differently
    **{f"hebbian-oja-abcd-{dtype}": _hebbian("oja", dtype, rule="abcd") for dtype in ("float32", "float64")},
    "static": lambda cls, P, threads: cls((5, 7, 3), P, bias=True, threads=threads),
    "gru": lambda cls, P, threads: cls(5, 4, 3, P, threads=threads),
}


CLASSES = {"hebbian": kernels.HebbianMLP, "static": kernels.StaticMLP, "gru": kernels.GRUPolicy}


@pytest.mark.parametrize("name", list(POLICIES))
def test_serial_parallel_and_adaptive_builds_agree_bit_for_bit(name):
    """Individuals are independent, so the thread count (and switching it per step) must not change a bit."""
    if kernels.threads() < 2:
        pytest.skip("needs Taichi started with two or more threads")
    make, cls = POLICIES[name], CLASSES[name.split("-")[0]]
    P = 37
    nets = [make(cls, P, 1), make(cls, P, 2), make(_small_adaptive(cls), P, None)]
    assert [(n.threads, n.adaptive_threads) for n in nets] == [(1, False), (2, False), (2, True)]
    rng = np.random.default_rng(0)
    genomes = rng.uniform(-1, 1, (P, nets[0].genome_size))
    for net in nets:
        net.set_genomes(genomes)
        net.reset(seed=np.arange(P)) if isinstance(net, kernels.HebbianMLP) else net.reset()
    for t in range(80):
        obs = rng.normal(0, 1.5, (P, 5))
        actions = [net.step(obs).copy() for net in nets]
        for other in actions[1:]:
            np.testing.assert_array_equal(actions[0], other, err_msg=f"step {t}")
    if isinstance(nets[0], kernels.HebbianMLP):
        for other in nets[1:]:
            for w0, w1 in zip(nets[0].weights(), other.weights()):
                np.testing.assert_array_equal(w0, w1)
    assert 0 < nets[2].parallel_share() < 1  # both builds of the adaptive pair ran
    for net in nets:
        net.close()


@pytest.mark.parametrize("name", ["hebbian-max-float32", "static", "gru"])
def test_fast_launch_equals_taichis_own_call(name):
    make, cls = POLICIES[name], CLASSES[name.split("-")[0]]
    fast, plain = make(cls, 6, 1), make(cls, 6, 1)
    plain._step._fast = None  # FastLaunch falls back to Taichi's ordinary call
    rng = np.random.default_rng(1)
    genomes = rng.uniform(-1, 1, (6, fast.genome_size))
    for net in (fast, plain):
        net.set_genomes(genomes)
        net.reset()
    # the fast launch keeps its context while the arrays are the same objects: in-place updates of
    # one buffer, fresh arrays and alternating out buffers must all be seen
    buffer = np.zeros((6, 5), fast.np_dtype)
    outs = [np.zeros((6, 3), fast.np_dtype) for _ in range(2)]
    for t in range(12):
        obs = rng.normal(size=(6, 5))
        expected = plain.step(obs).copy()
        if t % 3 == 0:
            got = fast.step(obs)
        else:
            buffer[...] = obs
            got = fast.step(buffer, out=outs[t % 2])
            assert got is outs[t % 2]
        np.testing.assert_array_equal(got, expected, err_msg=f"step {t}")


@pytest.mark.parametrize("name", ["hebbian-max-float32", "static", "gru"])
def test_out_is_checked_and_closed_policies_refuse_to_step(name):
    make, cls = POLICIES[name], CLASSES[name.split("-")[0]]
    net = make(cls, 4, 1)
    obs = np.zeros((4, 5))
    mine = np.zeros((4, 3), np.float32)
    assert net.step(obs, out=mine) is mine
    for bad in (np.zeros((4, 3)), np.zeros((4, 4), np.float32), np.zeros((3, 4), np.float32).T, [[0.0] * 3] * 4):
        with pytest.raises(ValueError, match="out"):
            net.step(obs, out=bad)
    net.close()
    with pytest.raises(RuntimeError, match="closed"):
        net.step(obs)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_vector_tanh_matches_numpy(dtype):
    import taichi as ti

    from kernels._taichi_base import vector_tanh

    double = dtype == "float64"

    @ti.kernel
    def apply(x: ti.types.ndarray(ndim=1), y: ti.types.ndarray(ndim=1)):
        for i in range(x.shape[0]):
            y[i] = vector_tanh(x[i], double)

    x = np.concatenate(
        [
            np.linspace(-25, 25, 200001),
            np.geomspace(1e-30, 5, 2000),
            -np.geomspace(1e-30, 5, 2000),
            [np.inf, -np.inf, 1e30, -1e30, 800.0, -800.0],
        ]
    ).astype(dtype)
    y = np.empty_like(x)
    apply(x, y)
    expected = np.tanh(x.astype(np.float64))
    assert np.abs(y - expected).max() <= 2 * np.finfo(dtype).eps  # same error class as fast_tanh
    assert np.all(np.abs(y[np.abs(x) > 20]) == 1)  # saturates exactly
    nan = np.array([np.nan], dtype)
    apply(nan, y[:1])
    assert np.isnan(y[0])


def test_reset_redraws_w0_only_for_other_seeds():
    """reset(seed=s) keeps the W0 it drew for s (the evolve loop resets with the same per-slot seeds
    every generation); other seeds, an int seed and explicit weights must still take effect."""
    from kernels._common import initial_weights

    net = kernels.HebbianMLP((5, 4, 3), 6, window=2, update_every=1, dtype="float64", threads=1)
    net.set_genomes(np.random.default_rng(2).uniform(-1, 1, (6, net.genome_size)))
    seeds_a, seeds_b = np.arange(6) + 10, np.arange(6) + 20

    def expect(seed):
        for got, want in zip(net.weights(), initial_weights(net.layer_shapes, 6, seed)):
            np.testing.assert_array_equal(got, want)

    for seed in (seeds_a, seeds_a, seeds_b, seeds_a, 7, seeds_a):
        net.reset(seed=seed)
        expect(seed)
        net.step(np.ones((6, 5)))  # plasticity moves W away from W0 before the next reset
    mine = [np.full((6, o, i), 0.05) for o, i in net.layer_shapes]
    net.reset(weights=mine)
    for got, want in zip(net.weights(), mine):
        np.testing.assert_array_equal(got, want)
    net.reset(seed=seeds_a)
    expect(seeds_a)
    net.close()


@pytest.mark.parametrize("name", ["hebbian-max-float32", "hebbian-oja-float64", "static", "gru"])
def test_row_views_step_as_policies_of_their_own(name):
    """`rows` views of one policy, stepped in turn, give what policies of their size give alone,
    and launch their owner's compiled kernel."""
    make, cls = POLICIES[name], CLASSES[name.split("-")[0]]
    owner = make(cls, 9, 1)
    views = [owner.rows(0, 4), owner.rows(4, 9)]
    alone = [make(cls, 4, 1), make(cls, 5, 1)]
    assert all(view._step._kernel is owner._step._kernel for view in views)
    assert [view.population for view in views] == [4, 5]
    rng = np.random.default_rng(6)
    for view, net in zip(views, alone):
        genomes = rng.uniform(-1, 1, (net.population, net.genome_size))
        seeds = rng.integers(0, 1000, net.population)
        for policy in (view, net):
            policy.set_genomes(genomes)
            policy.reset(seed=seeds) if isinstance(net, kernels.HebbianMLP) else policy.reset()
    for t in range(40):
        for view, net in zip(views, alone):
            obs = rng.normal(0, 1.5, (net.population, net.sizes[0]))
            np.testing.assert_array_equal(view.step(obs), net.step(obs), err_msg=f"step {t}")
    for view, net in zip(views, alone):
        np.testing.assert_array_equal(view.nonfinite(), net.nonfinite())
        if isinstance(net, kernels.HebbianMLP):
            for w_view, w_net in zip(view.weights(), net.weights()):
                np.testing.assert_array_equal(w_view, w_net)
        if isinstance(net, kernels.GRUPolicy):
            np.testing.assert_array_equal(view.hidden_state(), net.hidden_state())
    views[0].close()  # stops that view only
    with pytest.raises(RuntimeError, match="closed"):
        views[0].step(np.zeros((4, owner.sizes[0])))
    assert np.isfinite(views[1].step(np.zeros((5, owner.sizes[0])))).all()
    owner.close()  # closes the views with it
    with pytest.raises(RuntimeError, match="closed"):
        views[1].step(np.zeros((5, owner.sizes[0])))


def test_rows_refuses_what_it_cannot_view():
    net = kernels.HebbianMLP((5, 4, 3), 6, threads=1)
    for start, stop in ((0, 0), (-1, 3), (2, 7), (4, 2)):
        with pytest.raises(ValueError, match="rows: need 0 <= start < stop <= 6"):
            net.rows(start, stop)
    with pytest.raises(ValueError, match="rows: take rows of the policy itself"):
        net.rows(0, 3).rows(0, 1)
    if kernels.threads() >= 2:
        with pytest.raises(ValueError, match="threads=1"):
            kernels.HebbianMLP((5, 4, 3), 6, threads=2).rows(0, 3)
    net.close()
