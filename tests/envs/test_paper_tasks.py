"""The paper's perturbation and morphology tasks: PendulumCheetah, AntMutilated, VelocityCheetah, Go1Walk."""

from __future__ import annotations

import dataclasses
import math

import gymnasium
import mujoco
import numpy as np
import pytest

import envs
from envs.ant_mutilated import LEG_GEOMS, LEGS
from envs.pendulum_cheetah import DEFAULT_PENDULUM_X

IDS = {
    "han/PendulumCheetah-v0": (17, 6),
    "han/AntMutilated-v0": (27, 8),
    "han/VelocityCheetah-v0": (17, 6),
    "han/Go1Walk-v0": (33, 12),
}


# ---- registration and shapes ---------------------------------------------------------------------


@pytest.mark.parametrize("task_id", sorted(IDS))
def test_gymnasium_make_and_step(task_id):
    obs_dim, act_dim = IDS[task_id]
    env = gymnasium.make(task_id)
    assert env.observation_space.shape == (obs_dim,)
    assert env.action_space.shape == (act_dim,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (obs_dim,)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (obs_dim,) and np.isfinite(obs).all() and np.isfinite(reward)
    env.close()


@pytest.mark.parametrize("task_id", sorted(IDS))
def test_make_vec_and_pool(task_id):
    obs_dim, act_dim = IDS[task_id]
    assert task_id in envs.TASKS
    vec = envs.make_vec(task_id, 3, threads=1)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, obs_dim) and vec.action_space.shape == (3, act_dim)
    obs, reward, terminated, truncated, info = vec.step(np.zeros((3, act_dim), np.float32))
    assert obs.shape == (3, obs_dim) and reward.shape == (3,)
    vec.close()
    with envs.make_pool(task_id, 2, threads=1) as pool:
        assert (pool.obs_dim, pool.act_dim) == (obs_dim, act_dim)


# ---- PendulumCheetah -------------------------------------------------------------------------------


def test_pendulum_default_position():
    with envs.make_pool("han/PendulumCheetah-v0", 1, threads=1) as pool:
        pool.reset([0])
        pos = pool.info()["pendulum_pos"]
        assert pos.shape == (1, 1, 3)
        np.testing.assert_allclose(pos[0, 0], [DEFAULT_PENDULUM_X, 0.0, 0.65], atol=1e-9)
        model = pool.models[0]
        assert model.body("pendulum0_bob").mass[0] == 50.0
        assert model.geom("pendulum0_bob").condim[0] == 4


def test_pendulum_hangs_where_configured():
    xs = (4.0, 6.5)
    with envs.make_pool("han/PendulumCheetah-v0", 2, threads=1, pendulum_x=xs, pendulum_mass=30.0) as pool:
        pool.reset([0, 1])
        for _ in range(60):  # 3 s
            pool.step(np.zeros((2, 6)))
            info = pool.info()
            assert not info["pendulum_contact"].any()
        pos = info["pendulum_pos"]
        assert pos.shape == (2, 2, 3)
        for k, x in enumerate(xs):
            np.testing.assert_allclose(pos[:, k, 0], x, atol=1e-6)
            np.testing.assert_allclose(pos[:, k, 1], 0.0, atol=1e-6)
            np.testing.assert_allclose(pos[:, k, 2], 0.65, atol=2e-3)  # the rope's softness: < 1 mm sag
        assert not info["pendulum_hit"].any()
        assert pool.models[0].body("pendulum1_bob").mass[0] == 30.0


def test_pendulum_is_hit():
    with envs.make_pool("han/PendulumCheetah-v0", 1, threads=1, pendulum_x=2.0, reset_noise_scale=0.0) as pool:
        pool.reset([0])
        pool.sims.qvel[0, 0] = 8.0  # the cheetah slides forward at 8 m/s into the bob
        contacts = []
        for _ in range(10):
            pool.step(np.zeros((1, 6)))
            contacts.append(bool(pool.info()["pendulum_contact"][0]))
        info = pool.info()
        assert any(contacts) and info["pendulum_hit"][0]
        assert info["pendulum_pos"][0, 0, 0] > 2.05  # pushed forward
        assert 0.6 < info["pendulum_pos"][0, 0, 2] < 2.0  # still on its rope


def test_pendulum_cheetah_observation_is_half_cheetahs():
    seeds = [3, 4]
    with (
        envs.make_pool("HalfCheetah-v5", 2, threads=1) as a,
        envs.make_pool("han/PendulumCheetah-v0", 2, threads=1) as b,
    ):
        np.testing.assert_array_equal(a.reset(seeds), b.reset(seeds))
        np.testing.assert_array_equal(a.models[0].body_mass, b.models[0].body_mass[: a.models[0].nbody])
        rng = np.random.default_rng(0)
        for _ in range(20):  # the pendulum's constraint changes rounding only; chaos amplifies later
            act = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
            oa, ra, _ = a.step(act)
            ob, rb, _ = b.step(act)
            np.testing.assert_allclose(ob, oa, rtol=0, atol=1e-8)
            np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-8)


# ---- AntMutilated ----------------------------------------------------------------------------------


def _capsule_mass(radius, length, density=5.0):
    return density * (math.pi * radius**2 * length + 4.0 / 3.0 * math.pi * radius**3)


def test_ant_shin_shortened_to_a_quarter():
    with envs.make_pool("han/AntMutilated-v0", 5, threads=1, legs=LEGS, contact_cost_weight=0.0) as pool:
        assert pool.task.sim_legs == LEGS
        stock = pool.models[0]
        for model, leg in zip(pool.models, LEGS):
            for other, (geom, _) in LEG_GEOMS.items():
                g_stock, g = stock.geom(geom), model.geom(geom)
                body = g.bodyid[0]
                if other != leg:
                    np.testing.assert_array_equal(g.size, g_stock.size)
                    assert model.body_mass[body] == stock.body_mass[body]
                    continue
                radius, half = g.size[:2]
                assert radius == g_stock.size[0] == 0.08
                assert half == pytest.approx(0.25 * g_stock.size[1], rel=1e-12)
                assert 2 * g_stock.size[1] == pytest.approx(0.5657, abs=1e-4)
                assert 2 * half == pytest.approx(0.1414, abs=1e-4)
                # mass and inertia from the geometry (density 5): the cylinder's share is 25 %
                mass, mass_stock = model.body_mass[body], stock.body_mass[body]
                assert mass == pytest.approx(_capsule_mass(radius, 2 * half), rel=1e-9)
                assert mass_stock == pytest.approx(_capsule_mass(radius, 2 * g_stock.size[1]), rel=1e-9)
                caps = _capsule_mass(radius, 0.0)
                assert (mass - caps) / (mass_stock - caps) == pytest.approx(0.25, rel=1e-9)
                assert np.all(model.body_inertia[body] < stock.body_inertia[body])
                # the geom's frame moved to the shortened capsule's centre
                np.testing.assert_allclose(g.pos, 0.25 * g_stock.pos, atol=1e-12)
        assert pool.info()["mutilated_leg"].tolist() == [0, 1, 2, 3, 4]
        obs = pool.reset(list(range(5)))
        assert obs.shape == (5, 27)
        for _ in range(5):
            obs, reward, terminated = pool.step(np.zeros((5, 8)))
        assert np.isfinite(obs).all()


def test_ant_variants_cycle_and_run_with_contact_cost():
    vec = envs.make_vec("han/AntMutilated-v0", 4, threads=2, legs=("none", "FR", "FL"))
    assert vec.pool.task.sim_legs == ("none", "FR", "FL", "none")
    assert vec.max_episode_steps == 500
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.zeros((4, 8), np.float32))
    assert info["mutilated_leg"].tolist() == [0, 1, 2, 0]
    assert np.all(info["reward_contact"] <= 0)
    vec.close()
    with pytest.raises(ValueError, match="valid legs"):
        envs.make_pool("han/AntMutilated-v0", 1, leg="XX")


# ---- VelocityCheetah -------------------------------------------------------------------------------


def test_velocity_reward_from_qpos_differences():
    target = 3.0
    with envs.make_pool("han/VelocityCheetah-v0", 3, threads=1, target_velocity=target) as pool:
        pool.reset([0, 1, 2])
        rng = np.random.default_rng(1)
        for _ in range(30):
            x0 = pool.sims.qpos[:, 0].copy()
            act = rng.uniform(-1, 1, (3, 6)).astype(np.float32)
            _, reward, terminated = pool.step(act)
            vx = (pool.sims.qpos[:, 0] - x0) / 0.05
            expected = -np.abs(target - vx) - 0.1 * np.sum(act.astype(np.float64) ** 2, axis=1)
            np.testing.assert_allclose(reward, expected, rtol=0, atol=1e-6)
            np.testing.assert_allclose(pool.info()["x_velocity"], vx, rtol=0, atol=1e-12)
            assert not terminated.any()


# ---- Go1Walk ---------------------------------------------------------------------------------------

_CALM = dict(reset_xy_range=0.0, reset_yaw_range=0.0, reset_base_velocity_range=0.0)
_LIMITS = np.tile([23.7, 23.7, 35.55], 4)


def test_go1_model_numbers():
    with envs.make_pool("han/Go1Walk-v0", 1, threads=1) as pool:
        m = pool.models[0]
        assert (m.nu, m.nq, m.nv) == (12, 19, 18)
        assert m.opt.timestep == 0.004 and pool.dt == pytest.approx(0.02)
        assert m.body_mass.sum() == pytest.approx(12.74, abs=0.05)
        np.testing.assert_allclose(m.actuator_forcerange[:, 1], _LIMITS)
        np.testing.assert_allclose(m.jnt_range[1:4], [[-0.863, 0.863], [-0.686, 4.501], [-2.818, -0.888]])
        np.testing.assert_allclose(m.key("home").qpos[7:10], [0.0, 0.9, -1.8])


def _formula_rotations(quat):
    """The rotation matrices entry by entry, one expression each (the formulas `envs.go1` batches)."""
    w, x, y, z = quat.T
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=1,
    ).reshape(-1, 3, 3)  # fmt: skip


def test_go1_base_frame_matches_mujoco_and_the_formulas_bit_for_bit():
    from envs.go1 import _base_velocity_and_gravity

    rng = np.random.default_rng()
    n = 257
    qpos, qvel = rng.normal(size=(n, 19)), rng.normal(size=(n, 18))
    qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    qpos[:3, 3:7] = [[1, 0, 0, 0], [0, 1, 0, 0], [-0.0, 0, 0, 1]]  # exact zeros, one negative
    qvel[:5, 0:3] = [[0, 0, 0], [-0.0, -0.0, -0.0], [0, -0.0, 0], [1, 0, -0.0], [-0.0, 2, 0]]

    class Frame:
        pass

    frame = Frame()
    frame.qpos, frame.qvel = qpos, qvel
    linvel, gravity = _base_velocity_and_gravity(frame)
    rot = _formula_rotations(qpos[:, 3:7])
    bits = np.einsum("nji,nj->ni", rot, qvel[:, 0:3])
    assert linvel.tobytes() == bits.tobytes() and gravity.tobytes() == (-rot[:, 2, :]).tobytes()
    for i in range(n):  # against MuJoCo: world-to-body of the base velocity, gravity (0, 0, -1)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, qpos[i, 3:7])
        mat = mat.reshape(3, 3)
        np.testing.assert_allclose(linvel[i], mat.T @ qvel[i, 0:3], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(gravity[i], mat.T @ [0.0, 0.0, -1.0], rtol=1e-12, atol=1e-12)


def test_go1_stands_under_pd_with_zero_action():
    with envs.make_pool("han/Go1Walk-v0", 2, threads=1, **_CALM) as pool:
        obs = pool.reset([0, 1])
        assert obs.shape == (2, 33)
        np.testing.assert_allclose(obs[:, 6:9], [[0, 0, -1]] * 2, atol=1e-12)
        for _ in range(100):  # 2 s at 50 Hz
            obs, reward, terminated = pool.step(np.zeros((2, 12)))
            info = pool.info()
            assert np.all((0.22 < info["base_height"]) & (info["base_height"] < 0.32))
            assert np.all(obs[:, 8] < -0.95)  # upright
            assert np.all(np.abs(info["torque"]) <= _LIMITS + 1e-9)
            assert not terminated.any() and not info["fallen"].any()
        assert np.all(np.abs(obs[:, 9:21]) < 0.2)  # near the home pose
        assert np.all(np.abs(obs[:, 0:3]) < 0.05)


def test_go1_torques_clipped_and_episode_stats():
    with envs.make_pool("han/Go1Walk-v0", 4, threads=1) as pool:
        pool.reset([0, 1, 2, 3])
        rng = np.random.default_rng(0)
        vx = []
        for _ in range(60):
            pool.step(np.sign(rng.uniform(-1, 1, (4, 12))))  # saturating targets
            info = pool.info()
            assert np.all(np.abs(info["torque"]) <= _LIMITS + 1e-9)
            vx.append(info["x_velocity"])
        assert np.isclose(np.abs(info["torque"]), _LIMITS).any()  # the clip is reached
        np.testing.assert_allclose(info["episode_mean_velocity"], np.mean(vx, axis=0), rtol=1e-12)
        assert np.all(info["episode_steps"] == 60)
        assert np.all(info["episode_mean_air_time"] >= 0)
        mean_v = info["episode_mean_velocity"].copy()
        pool.reset(None, [1])
        info = pool.info()
        assert info["episode_steps"].tolist() == [60, 0, 60, 60]
        assert info["last_episode_mean_velocity"][1] == mean_v[1]


def test_go1_reward_and_fall():
    with envs.make_pool("han/Go1Walk-v0", 2, threads=1, target_velocity=1.0, **_CALM) as pool:
        pool.reset([0, 1])
        pool.sims.qpos[1, 3:7] = [0.0, 1.0, 0.0, 0.0]  # env 1 upside down
        pool.sims.qpos[1, 2] = 0.5
        _, reward, terminated = pool.step(np.zeros((2, 12)))
        info = pool.info()
        assert info["fallen"].tolist() == [False, True] and not terminated.any()
        vx, yaw = info["x_velocity"], info["yaw_rate"]
        expected = 0.02 * (np.exp(-((vx - 1.0) ** 2) / 0.25) + 0.2 * np.exp(-(yaw**2) / 0.25))
        np.testing.assert_allclose(reward, expected, rtol=1e-12)
    with envs.make_pool("han/Go1Walk-v0", 2, threads=1, terminate_on_fall=True, **_CALM) as pool:
        pool.reset([0, 1])
        pool.sims.qpos[1, 3:7] = [0.0, 1.0, 0.0, 0.0]
        pool.sims.qpos[1, 2] = 0.5
        _, _, terminated = pool.step(np.zeros((2, 12)))
        assert terminated.tolist() == [False, True]


def test_go1_episode_stats_reported_at_episode_end():
    vec = envs.make_vec("han/Go1Walk-v0", 2, threads=1, max_episode_steps=20)
    vec.reset(seed=5)
    for _ in range(20):
        _, _, terminated, truncated, info = vec.step(np.zeros((2, 12), np.float32))
    assert truncated.all() and not terminated.any()
    assert info["episode_steps"].tolist() == [20, 20]
    mean_v, air = info["episode_mean_velocity"].copy(), info["episode_mean_air_time"].copy()
    _, _, _, _, info = vec.step(np.zeros((2, 12), np.float32))  # the autoreset step
    assert info["episode_steps"].tolist() == [0, 0]
    np.testing.assert_array_equal(info["last_episode_mean_velocity"], mean_v)
    np.testing.assert_array_equal(info["last_episode_mean_air_time"], air)
    vec.close()


def test_gymnasium_make_passes_task_kwargs():
    env = gymnasium.make("han/PendulumCheetah-v0", pendulum_x=[5.0, 7.0], pendulum_mass=20.0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6, np.float32))
    np.testing.assert_allclose(info["pendulum_pos"][:, 0], [5.0, 7.0], atol=1e-6)
    env.close()


def test_task_traits_name_registered_tasks():
    # the analyses find a task's variants, feet and rho on its class; each must be consistent
    for task_id, cls in envs.TASKS.items():
        assert cls.robot_task in envs.TASKS, task_id
        for variant in (cls.pendulum_variant, cls.morphology_variant):
            assert variant is None or variant in envs.TASKS, (task_id, variant)
        if cls.morphology_variant:
            variant = envs.TASKS[cls.morphology_variant]
            one, several = variant.morphology_keywords
            fields = {f.name for f in dataclasses.fields(variant.Config)}
            assert variant.morphologies and {one, several} <= fields
        assert 0 < cls.convergence_rho < 1
    assert envs.TASKS["han/VelocityCheetah-v0"].pendulum_variant == "han/PendulumCheetah-v0"
    assert envs.TASKS["han/Go1Walk-v0"].feet and envs.TASKS["han/Go1Walk-v0"].convergence_rho == 0.4
    assert envs.TASKS["Ant-v5"].morphology_variant == "han/AntMutilated-v0"
