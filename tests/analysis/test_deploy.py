"""engine.deploy on tiny random Hebbian genomes: freeze, switch, push, episode modes, pendulum collisions."""

import numpy as np
import pytest

import kernels
from engine.analysis import collision_analysis, total_plasticity
from engine.deploy import deploy

SIZES = (17, 16, 6)


_NETS = {}


def hebbian(population, window=1, update_every=1):
    """One network per (population, window), shared by the tests: each build compiles its kernels."""
    key = (population, window)
    if key not in _NETS:
        _NETS[key] = kernels.HebbianMLP(SIZES, population=population, window=window)
    net = _NETS[key]
    net.update_every = update_every
    return net


def genomes(n, seed=0, size=None):
    size = size or 5 * (17 * 16 + 16 * 6)
    return np.random.default_rng(seed).uniform(-1, 1, (n, size))


def test_recording_shapes_and_times():
    net = hebbian(2)
    traj = deploy("HalfCheetah-v5", {}, net, genomes(2), None, 12, [0, 1])
    assert traj.rewards.shape == (2, 12) and traj.actions.shape == (2, 12, 6)
    assert traj.weights.shape == (2, 13, 368) and traj.weights.dtype == np.float32
    assert traj.layer_shapes == ((16, 17), (6, 16))
    assert set(traj.info) >= {"x_position", "x_velocity"} and traj.info["x_velocity"].shape == (2, 12)
    assert traj.dt == pytest.approx(0.05) and traj.step_times[-1] == pytest.approx(0.6)
    assert np.all(np.abs(traj.actions) <= 1) and traj.lengths.tolist() == [12, 12]
    # W0 is the kernels' U(-0.1, 0.1) from the weight seed; max-normalized afterwards
    assert np.abs(traj.weights[:, 0]).max() <= 0.1
    assert np.isclose(np.abs(traj.weights[0, 5, :272]).max(), 1.0)
    # the same seeds give the same rollout
    again = deploy("HalfCheetah-v5", {}, net, genomes(2), None, 12, [0, 1])
    assert np.array_equal(again.weights, traj.weights) and np.array_equal(again.rewards, traj.rewards)


def test_freeze_keeps_weights_constant_and_forward_passes_going():
    net = hebbian(2)
    g = np.repeat(genomes(1, 3), 2, axis=0)
    S = 10
    traj = deploy("HalfCheetah-v5", {}, net, g, None, 30, [4, 4], freeze_at=S, freeze_mask=[False, True])
    plastic, frozen = traj.weights[0], traj.weights[1]
    assert np.array_equal(plastic[: S + 1], frozen[: S + 1])  # identical until the freeze
    assert np.all(frozen[S:] == frozen[S])  # constant after it
    assert total_plasticity(plastic[S:], traj.layer_shapes).min() > 0  # the control keeps changing
    assert np.array_equal(traj.rewards[0, : S + 1], traj.rewards[1, : S + 1])
    assert not np.array_equal(traj.rewards[0, S + 1 :], traj.rewards[1, S + 1 :])
    assert np.isfinite(traj.actions[1, S:]).all() and np.abs(np.diff(traj.actions[1, S:], axis=0)).max() > 0
    assert traj.freeze_at == S


def test_switch_keeps_weights_and_changes_the_rule():
    g = genomes(2, 5)
    a, b = g[:1], g[1:]
    S = 12
    net = hebbian(1, window=4, update_every=2)
    only_a = deploy("HalfCheetah-v5", {}, net, a, None, 30, [7])
    switched = deploy("HalfCheetah-v5", {}, net, a, None, 30, [7], switch=[(S, b[0])])
    fresh_b = deploy("HalfCheetah-v5", {}, net, b, None, 30, [7])
    Wa, Ws, Wb = only_a.weights[0], switched.weights[0], fresh_b.weights[0]
    assert np.array_equal(Ws[: S + 1], Wa[: S + 1])  # A's trajectory up to the switch, no reset at it
    assert not np.allclose(Ws[S + 1 :], Wa[S + 1 :])  # B's rule from the switch on
    assert not np.allclose(Ws[S + 1 :], Wb[S + 1 :])  # but from A's weights, not from a fresh start
    dW = total_plasticity(Ws, switched.layer_shapes)
    jump = dW[S]  # the first update under B's rule
    assert jump <= dW.max() and np.isfinite(Ws).all()
    assert switched.switch_steps == (S,)


def test_push_changes_velocity_at_its_step():
    net = hebbian(1, window=4)
    g = genomes(1, 2)
    plain = deploy("HalfCheetah-v5", {}, net, g, None, 12, [1])
    pushed = deploy("HalfCheetah-v5", {}, net, g, None, 12, [1], push=(5, -1500.0))
    v0, v1 = plain.info["x_velocity"][0], pushed.info["x_velocity"][0]
    assert np.array_equal(v0[:5], v1[:5])
    assert v1[5] < v0[5] - 2.0  # 1500 N for 0.05 s on a 14 kg cheetah: about -5 m/s


def test_episode_modes_after_termination():
    size = 5 * (11 * 16 + 16 * 3)
    net = kernels.HebbianMLP((11, 16, 3), population=3)
    g = genomes(3, 1, size)
    stop = deploy("Hopper-v5", {}, net, g, None, 150, [0, 1, 2], episode="stop")
    ended = stop.terminated.any(axis=1)
    assert ended.any(), "random Hopper controllers should fall within 150 steps"
    i = int(np.flatnonzero(ended)[0])
    n = int(stop.lengths[i])
    assert stop.terminated[i, n - 1] and not stop.alive[i, n:].any()
    assert np.all(stop.rewards[i, n:] == 0) and np.isnan(stop.weights[i, n + 1 :]).all()
    assert np.isfinite(stop.rollout_weights(i)).all() and len(stop.rollout_weights(i)) == n + 1
    reset = deploy("Hopper-v5", {}, net, g, None, 150, [0, 1, 2], episode="reset")
    assert reset.alive.all() and np.isfinite(reset.weights).all()
    assert np.array_equal(reset.rewards[i, :n], stop.rewards[i, :n])


class SineGait:
    """A scripted open-loop 'policy': the same sine pattern for every rollout."""

    def __init__(self, population):
        self.population, self.t = population, 0

    def step(self, obs):
        a = np.sin(2 * np.pi * 2 * self.t * 0.05 + np.arange(6))
        self.t += 1
        return np.tile(a, (self.population, 1))


def test_pendulum_collision_detected_on_a_short_deployment():
    traj = deploy(
        "han/PendulumCheetah-v0",
        {"pendulum_x": 1.2},
        SineGait(2),
        np.zeros((2, 1)),
        None,
        60,
        [2, 3],
        record=("rewards", "velocity"),
    )
    assert traj.weights is None and traj.actions is None
    contact = traj.info["pendulum_contact"]
    assert contact.any(axis=1).all(), "the scripted gait should reach a pendulum 1.2 m ahead within 3 s"
    for i in range(2):
        out = collision_analysis(contact[i], traj.rewards[i], traj.dt)
        first = int(np.argmax(contact[i]))
        assert out["hit"] and out["collision_step"] == first and first > 5
        assert out["collision_time_s"] == pytest.approx((first + 1) * 0.05)
        assert traj.info["pendulum_hit"][i, first:].all() and not traj.info["pendulum_hit"][i, :first].any()
    far = deploy("han/PendulumCheetah-v0", {}, SineGait(1), np.zeros((1, 1)), None, 20, [2], record=("velocity",))
    assert not far.info["pendulum_contact"].any()


def test_bad_arguments():
    net = hebbian(2)
    with pytest.raises(ValueError, match="population"):
        deploy("HalfCheetah-v5", {}, net, genomes(3), None, 5, [0, 1, 2])
    with pytest.raises(ValueError, match="record"):
        deploy("HalfCheetah-v5", {}, net, genomes(2), None, 5, [0, 1], record=("weights", "bogus"))
    with pytest.raises(ValueError, match="freeze_at"):
        deploy("HalfCheetah-v5", {}, net, genomes(2), None, 5, [0, 1], freeze_at=9)
    with pytest.raises(ValueError, match="plastic"):
        deploy("HalfCheetah-v5", {}, SineGait(1), np.zeros((1, 1)), None, 5, [0], freeze_at=2)


def test_a_lone_rollout_is_the_same_rollout_as_in_a_batch():
    from engine.config import PolicyConfig

    config = PolicyConfig(window=10, update_every=4)
    g = genomes(2, 8)
    alone = deploy("HalfCheetah-v5", {}, config, g[:1], None, 60, [3], freeze_at=30)
    batch = deploy("HalfCheetah-v5", {}, config, g, None, 60, [3, 5], freeze_at=30)
    assert alone.num_rollouts == 1 and alone.weights.shape == (1, 61, 368)
    assert np.array_equal(alone.weights[0], batch.weights[0])
    assert np.array_equal(alone.rewards[0], batch.rewards[0])
    assert np.array_equal(alone.info["x_velocity"][0], batch.info["x_velocity"][0])
