"""The pool (the engine's fast path), the wrappers, and bad input."""

import gymnasium
import mujoco
import numpy as np
import pytest

import envs
from envs.ant import Ant
from envs.half_cheetah import HalfCheetah
from envs.wrappers import SingleEnv

ALL_TASKS = ["Swimmer-v5", "Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"]
# one task per backend: mujoco.batch.Batch, and one MjData per simulation (Ant's contact forces)
BACKENDS = ["HalfCheetah-v5", "Ant-v5"]


def _actions(seed, n, act_dim, steps):
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n, act_dim)).astype(np.float32)


def test_unknown_task_id_lists_valid_ids():
    for make in (envs.make_pool, envs.make_vec):
        with pytest.raises(ValueError, match="unknown task_id 'Cheetah-v9'.*Ant-v5.*HalfCheetah-v5.*Hopper-v5"):
            make("Cheetah-v9", 2)


def test_unknown_keyword_lists_allowed():
    with pytest.raises(ValueError, match="unknown keyword argument.*healthy_z_range.*allowed:.*ctrl_cost_weight"):
        envs.make_pool("HalfCheetah-v5", 2, healthy_z_range=(0, 1))


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_bad_num_envs_and_threads(bad):
    with pytest.raises(ValueError, match="num_envs"):
        envs.make_pool("Swimmer-v5", bad)
    with pytest.raises(ValueError, match="threads"):
        envs.make_pool("Swimmer-v5", 2, threads=bad)


def test_wrong_action_shapes_raise():
    pool = envs.make_pool("Hopper-v5", 3, threads=1)
    pool.reset([0, 1, 2])
    for shape in [(3, 4), (3,), (2, 3), (1, 3, 3)]:
        with pytest.raises(ValueError, match=r"actions must have shape \(3, 3\)"):
            pool.step(np.zeros(shape))
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 3\)"):
        pool.step(np.zeros((3, 3)), ids=[0, 2])
    with pytest.raises(ValueError, match="actions must be real numbers"):
        pool.step(np.full((3, 3), "a"))
    with pytest.raises(ValueError, match="ids must be sorted"):
        pool.step(np.zeros((2, 3)), ids=[2, 0])
    with pytest.raises(ValueError, match="seeds must be a sequence of 3"):
        pool.reset([0, 1])
    vec = envs.make_vec("Hopper-v5", 3, threads=1)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="actions must have shape"):
        vec.step(np.zeros((3, 2), np.float32))
    single = SingleEnv("Hopper-v5")
    single.reset(seed=0)
    with pytest.raises(ValueError, match="action must have shape"):
        single.step(np.zeros(4, np.float32))


@pytest.mark.parametrize("task_id", ALL_TASKS)
def test_reset_noise_matches_gymnasium(task_id):
    pool = envs.make_pool(task_id, 3, threads=1)
    obs = pool.reset([5, 17, 2**40]).copy()
    for row, seed in zip(obs, [5, 17, 2**40]):
        env = gymnasium.make(task_id)
        assert np.array_equal(row, env.reset(seed=seed)[0])
        env.close()
    # reset without seeds continues each env's generator, as env.reset() does
    again = pool.reset(None, ids=[1])
    env = gymnasium.make(task_id)
    env.reset(seed=17)
    assert np.array_equal(again[0], env.reset()[0])


@pytest.mark.parametrize("task_id", BACKENDS)
def test_subset_steps_equal_full_steps(task_id):
    full = envs.make_pool(task_id, 4, threads=2)
    parts = envs.make_pool(task_id, 4, threads=1)
    full.reset(np.arange(4))
    parts.reset(np.arange(4))
    for actions in _actions(0, 4, full.act_dim, 20):
        obs, reward, terminated = (a.copy() for a in full.step(actions))
        o1, r1, t1 = (a.copy() for a in parts.step(actions[[0, 3]], ids=[0, 3]))
        o2, r2, t2 = parts.step(actions[1:3], ids=np.array([False, True, True, False]))
        assert np.array_equal(obs[[0, 3]], o1) and np.array_equal(obs[1:3], o2)
        assert np.array_equal(reward[[0, 3]], r1) and np.array_equal(reward[1:3], r2)
        assert np.array_equal(terminated[[0, 3]], t1) and np.array_equal(terminated[1:3], t2)


@pytest.mark.parametrize("task_id", sorted(envs.TASKS))
def test_a_pool_without_info_steps_the_same_bits(task_id):
    """info=False (the evaluator's pools) may skip what only info() reads, nothing else."""
    n, steps = 3, 25
    with envs.make_pool(task_id, n, threads=1) as full, envs.make_pool(task_id, n, threads=1, info=False) as lean:
        assert full.keeps_info and not lean.keeps_info
        assert np.array_equal(full.reset([0, 1, 2]), lean.reset([0, 1, 2]))
        for k, actions in enumerate(_actions(5, n, full.act_dim, steps)):
            if k == 12:
                actions[2, 0] = np.nan  # the non-finite path too
            ids = None if k % 3 else [0, 2]
            if ids is not None:
                actions = actions[ids]
            for a, b in zip(full.step(actions, ids), lean.step(actions, ids)):
                assert a.tobytes() == b.tobytes(), (task_id, k)
            if k == 15:
                assert np.array_equal(full.reset(None, ids=[1]), lean.reset(None, ids=[1]))
        full.info()
        with pytest.raises(ValueError, match="keeps no info: make it with info=True"):
            lean.info()


@pytest.mark.parametrize("task_id", BACKENDS)
def test_nonfinite_action_ends_only_that_episode(task_id):
    pool = envs.make_pool(task_id, 3, threads=2)
    ref = envs.make_pool(task_id, 3, threads=2)
    obs = pool.reset([0, 1, 2])
    ref.reset([0, 1, 2])
    actions = _actions(1, 3, pool.act_dim, 6)
    for k in range(6):
        if k == 3:
            bad = actions[k].copy()
            bad[1, 0] = np.nan
            qpos_before = pool.sims.qpos[1].copy()
            obs_before = obs[1].copy()
            obs, reward, terminated = pool.step(bad)
            assert np.array_equal(obs[1], obs_before)  # its own observation, of the state it keeps
            ref_obs, ref_reward, ref_terminated = ref.step(actions[k][[0, 2]], ids=[0, 2])
            assert np.array_equal(obs[[0, 2]], ref_obs) and np.array_equal(reward[[0, 2]], ref_reward)
            assert terminated.tolist() == [False, True, False] and reward[1] == 0.0
            assert np.array_equal(pool.sims.qpos[1], qpos_before)  # that simulation was not stepped
            assert pool.info()["nonfinite_action"].tolist() == [False, True, False]
            bad[1] = np.inf
            with pytest.raises(ValueError):  # non-finite input is handled, wrong shapes still raise
                pool.step(bad[:2])
        else:
            obs, reward, _ = pool.step(actions[k])
            ref_obs, ref_reward, _ = ref.step(actions[k])
            assert np.array_equal(obs, ref_obs) and np.array_equal(reward, ref_reward)
    pool.reset([7], ids=[1])
    assert not pool.info()["nonfinite_action"].any()


@pytest.mark.parametrize("task_id", BACKENDS)
def test_divergence_in_one_simulation_is_isolated(task_id, capfd):
    pool = envs.make_pool(task_id, 3, threads=2)
    ref = envs.make_pool(task_id, 3, threads=2)
    pool.reset([0, 1, 2])
    ref.reset([0, 1, 2])
    for k, actions in enumerate(_actions(2, 3, pool.act_dim, 8)):
        if k in (2, 5):  # MuJoCo warns once, then only its reset of the data tells
            pool.sims.qpos[1, 3] = np.nan
        obs, reward, _ = pool.step(actions)
        ref_obs, ref_reward, _ = ref.step(actions)
        assert np.array_equal(obs[[0, 2]], ref_obs[[0, 2]]) and np.array_equal(reward[[0, 2]], ref_reward[[0, 2]])
        assert np.isfinite(obs).all()
        assert pool.info()["physics_warning"].tolist() == [False, k in (2, 5), False]
    assert capfd.readouterr().err.count("Nan, Inf or huge value in QPOS") == 1


def test_threads_give_identical_results():
    for task_id in BACKENDS:
        results = []
        for threads in (1, 2):
            pool = envs.make_pool(task_id, 5, threads=threads)
            pool.reset(np.arange(5) + 10)
            results.append([tuple(a.copy() for a in pool.step(act)) for act in _actions(3, 5, pool.act_dim, 10)])
        for a, b in zip(*results):
            assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_info_matches_gymnasium_info():
    task_id = "Ant-v5"
    pool = envs.make_pool(task_id, 1, threads=1)
    env = gymnasium.make(task_id)
    pool.reset([3])
    _, reset_info = env.reset(seed=3)
    assert pool.info()["x_position"][0] == reset_info["x_position"]
    for actions in _actions(4, 1, pool.act_dim, 10):
        pool.step(actions)
        info = pool.info()
        want = env.step(actions[0])[4]
        for key in (
            "x_position",
            "y_position",
            "distance_from_origin",
            "x_velocity",
            "y_velocity",
            "reward_forward",
            "reward_ctrl",
            "reward_contact",
            "reward_survive",
        ):
            assert info[key][0] == want[key], key


@pytest.mark.parametrize("task_id", ALL_TASKS)
def test_every_gymnasium_info_key_matches(task_id):
    pool = envs.make_pool(task_id, 1, threads=1)
    env = gymnasium.make(task_id)
    pool.reset([4])
    _, want = env.reset(seed=4)
    info = pool.info()
    for key in want:
        assert info[key][0] == want[key], key
    for actions in _actions(8, 1, pool.act_dim, 20):
        pool.step(actions)
        info = pool.info()
        want = env.step(actions[0])[4]
        assert want
        for key in want:
            assert info[key][0] == want[key], key
    env.close()
    pool.close()


def test_vector_env_infos_and_reset_mask():
    vec = envs.make_vec("Hopper-v5", 3, threads=1)
    obs, infos = vec.reset(seed=1)
    assert obs.shape == (3, 11) and infos["_x_position"].all() and "x_velocity" not in infos
    obs, reward, terminated, truncated, infos = vec.step(np.zeros((3, 3), np.float32))
    assert infos["_x_velocity"].all() and infos["x_velocity"].shape == (3,)
    assert isinstance(vec, gymnasium.vector.VectorEnv)
    assert vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs2, _ = vec.reset(seed=[4, 5, 6], options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs2[0], obs[0]) and not np.array_equal(obs2[1], obs[1])


def test_single_env_registers_with_gymnasium():
    env_id = "han-test/HalfCheetah-v5"
    if env_id not in gymnasium.registry:
        gymnasium.register(env_id, entry_point=SingleEnv, kwargs={"task_id": "HalfCheetah-v5"}, max_episode_steps=1000)
    ours = gymnasium.make(env_id, ctrl_cost_weight=0.2)
    ref = gymnasium.make("HalfCheetah-v5", ctrl_cost_weight=0.2)
    assert np.array_equal(ours.reset(seed=9)[0], ref.reset(seed=9)[0])
    for action in _actions(5, 1, 6, 30)[:, 0]:
        a, b = ours.step(action), ref.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        assert a[4]["x_velocity"] == b[4]["x_velocity"]


def _heavier(task, model):
    heavy = task.compile(task.model_xml())
    heavy.body_mass[1] *= 2.0
    mujoco.mj_setConst(heavy, mujoco.MjData(heavy))
    return heavy


@envs.register_task
class _TwoCheetahs(HalfCheetah):
    """Test task: HalfCheetah variants spread across the simulations (Batch.set_models)."""

    task_id = "test/TwoCheetahs"

    def build_models(self, num_envs, variants):
        light = self.compile(self.model_xml())
        heavy = _heavier(self, light)
        return [light if i % 2 == 0 else heavy for i in range(num_envs)]


@envs.register_task
class _TwoAnts(Ant):
    """Test task: Ant variants on the one-MjData-per-simulation backend."""

    task_id = "test/TwoAnts"

    def build_models(self, num_envs, variants):
        light = self.compile(self.model_xml())
        heavy = _heavier(self, light)
        return [light if i % 2 == 0 else heavy for i in range(num_envs)]


@pytest.mark.parametrize("variant_id, base_id", [("test/TwoCheetahs", "HalfCheetah-v5"), ("test/TwoAnts", "Ant-v5")])
def test_model_variants_across_simulations(variant_id, base_id):
    variants = envs.make_pool(variant_id, 4, threads=2)
    base = envs.make_pool(base_id, 4, threads=2)
    assert np.array_equal(variants.reset(np.arange(4)), base.reset(np.arange(4)))
    for actions in _actions(6, 4, base.act_dim, 10):
        obs, _, _ = variants.step(actions)
        ref, _, _ = base.step(actions)
        assert np.array_equal(obs[0::2], ref[0::2])  # the stock model
        assert not np.array_equal(obs[1], ref[1]) and not np.array_equal(obs[3], ref[3])
