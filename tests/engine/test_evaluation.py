"""Evaluation of a generation: initial weights, episode modes, seeding, divergence, the lanes."""

import numpy as np
import pytest

import envs
from engine import config as cfg
from engine.evaluate import (
    HELPER_MIN_SIMS,
    LANE_PARTS,
    STOP_PHYSICS_THREADS,
    Evaluator,
    _ObsAccumulator,
    rollout_seeds,
)
from engine.normalization import RunningNorm, batch_statistics
from engine.policies import build_policy


def small_config(**overrides):
    options = {"generations": 3, "repeats": 1, "threads": 1, "strategy": {"population": 8}, "task": {"steps": 40}}
    for key, value in overrides.items():
        if isinstance(value, dict):
            options.setdefault(key, {}).update(value)
        else:
            options[key] = value
    return cfg.resolve(
        task=options.pop("task_id", "Swimmer-v5"), condition=options.pop("condition", "E"), options=options
    )


def test_init_weight_range_reaches_the_evaluated_policies():
    """policy.init_weight_range (the paper's switching runs train from U(-1, 1)) sets every rollout's W0."""
    from engine.policies import build_policy
    from kernels._common import initial_weights

    wide = small_config(policy={"init_weight_range": 1.0})
    net = build_policy(wide.policy, 8, 2, 3, threads=1)
    net.reset(seed=[4, 5, 6])
    expected = initial_weights(net.layer_shapes, 3, [4, 5, 6], 1.0)
    for w, e in zip(net.weights(), expected):
        np.testing.assert_allclose(w, e, rtol=1e-6)
    assert max(np.abs(w).max() for w in net.weights()) > 0.1
    genomes = np.random.default_rng(3).uniform(-1, 1, (4, Evaluator(small_config(), 4, threads=1).genome_size))
    returns = {}
    for r in (0.1, 1.0):
        evaluator = Evaluator(small_config(policy={"init_weight_range": r}), 4, threads=1)
        returns[r] = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim)).returns
        evaluator.close()
    assert not np.array_equal(returns[0.1], returns[1.0])


# -- evaluation ----------------------------------------------------------------------------------
def test_stop_and_reset_episode_modes():
    """Random Hopper controllers fall: "stop" simulates fewer steps than "reset", which keeps going."""
    counts = {}
    for mode in ("stop", "reset"):
        config = small_config(task_id="Hopper-v5", task={"steps": 150, "episode": mode})
        evaluator = Evaluator(config, 8, threads=1)
        genomes = np.random.default_rng(0).uniform(-1, 1, (8, evaluator.genome_size))
        result = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim))
        counts[mode] = result.env_steps
        assert result.obs_delta[0] == result.env_steps  # one observation per step, before it
        evaluator.close()
    assert counts["reset"] == 8 * 150
    assert counts["stop"] < counts["reset"]


def test_same_seed_same_returns_and_repeats_differ():
    config = small_config(repeats=2)
    evaluator = Evaluator(config, 4, threads=1)
    genomes = np.random.default_rng(1).uniform(-1, 1, (4, evaluator.genome_size))
    norm = RunningNorm(evaluator.obs_dim)
    first = evaluator.evaluate(genomes, 3, norm)
    second = evaluator.evaluate(genomes, 3, norm)
    np.testing.assert_array_equal(first.returns, second.returns)
    assert not np.array_equal(first.returns[:, 0], first.returns[:, 1])  # repeats see other noise
    shard = evaluator.evaluate(genomes, 3, norm)  # the same individuals as their own shard
    evaluator.close()
    part = Evaluator(config, 2, threads=1)
    half = part.evaluate(genomes[2:], 3, norm, individuals=np.array([2, 3]))
    part.close()
    np.testing.assert_array_equal(half.returns, shard.returns[2:])


def test_diverging_individuals_rank_last_without_nan():
    config = small_config(condition="A", policy={"normalization": "oja"}, task={"steps": 200})
    evaluator = Evaluator(config, 4, threads=1)
    genomes = np.random.default_rng(2).uniform(-1, 1, (4, evaluator.genome_size))
    eta_blocks = [(5 * 8 * 16 - 8 * 16, 5 * 8 * 16), (5 * 8 * 16 + 4 * 32, 5 * 8 * 16 + 5 * 32)]
    for start, stop in eta_blocks:
        genomes[:, start:stop] = 0.05  # Oja's decay with a small positive rate stays bounded
        genomes[1, start:stop] = -60.0  # a large negative rate overflows float32
    result = evaluator.evaluate(genomes, 0, RunningNorm(evaluator.obs_dim))
    evaluator.close()
    assert result.nonfinite.tolist() == [False, True, False, False]
    assert result.fitness[1] == -np.inf and np.isfinite(result.fitness[[0, 2, 3]]).all()
    assert np.isfinite(result.returns).all() and np.isfinite(result.obs_delta[1]).all()


@pytest.mark.parametrize("run_seed,generation,repeats", [(0, 0, 1), (7, None, 3), (2**40 + 5, 12, 2)])
def test_rollout_seeds_depend_on_the_rollout_only(run_seed, generation, repeats):
    # a shard's seeds are the whole population's rows for its individuals, whatever the split;
    # generations and streams differ, a fixed slot (generation None) does not change
    whole = rollout_seeds(run_seed, generation, np.arange(10), repeats, 1).reshape(10, repeats)
    shard = rollout_seeds(run_seed, generation, np.array([3, 4, 7]), repeats, 1).reshape(3, repeats)
    np.testing.assert_array_equal(shard, whole[[3, 4, 7]])
    assert len(np.unique(whole)) == whole.size
    other_stream = rollout_seeds(run_seed, generation, np.arange(10), repeats, 0).reshape(10, repeats)
    assert not np.any(other_stream == whole)
    later = rollout_seeds(run_seed, None if generation is None else generation + 1, np.arange(10), repeats, 1)
    assert np.array_equal(later.reshape(10, repeats), whole) == (generation is None)


def test_rollout_seeds_are_one_seedsequence_per_rollout():
    rng = np.random.default_rng()
    for run_seed in (0, int(rng.integers(0, 2**31)), 2**40 + int(rng.integers(0, 2**20)), 2**64 + 1):
        for generation in (None, 0, int(rng.integers(1, 10**6))):
            individuals = np.sort(rng.choice(2**20, 6, replace=False))
            repeats, stream = int(rng.integers(1, 5)), int(rng.integers(0, 2))
            head = [run_seed, stream] + ([] if generation is None else [generation + 1])
            expected = [
                np.random.SeedSequence(head + [int(i), r]).generate_state(1)[0]
                for i in individuals.tolist()
                for r in range(repeats)
            ]
            got = rollout_seeds(run_seed, generation, individuals, repeats, stream)
            assert got.dtype == np.uint32 and got.tolist() == expected


def plain_rollouts(config, genomes, generation, obs_norm):
    """The evaluation written as one straightforward loop over the whole population: one pool, one
    policy, RunningNorm.update every step (the engine's loop before the lane split)."""
    repeats, n = config.repeats, len(genomes)
    pool = envs.make_pool(config.task.id, n * repeats, threads=1, **config.task.kwargs)
    policy = build_policy(
        config.policy, pool.obs_dim, pool.act_dim, n * repeats, update_every=cfg.update_every(config.policy, pool.dt)
    )
    weight_generation = generation if config.init_weights == "per-rollout" else None
    policy.set_genomes(np.repeat(genomes, repeats, axis=0))
    policy.reset(seed=rollout_seeds(config.seed, weight_generation, np.arange(n), repeats, 1))
    obs = pool.reset(rollout_seeds(config.seed, generation, np.arange(n), repeats, 0)).copy()
    seen, returns, alive = RunningNorm(pool.obs_dim), np.zeros(n * repeats), np.ones(n * repeats, bool)
    clip = config.task.action_clip
    for _ in range(config.task.steps):
        live = None if alive.all() else np.flatnonzero(alive)
        seen.update(obs if live is None else obs[live])
        policy_obs = obs_norm.normalize(obs, clip=config.obs_clip or None, out=np.zeros(obs.shape, policy.np_dtype))
        actions = np.clip(policy.step(policy_obs), -clip, clip)
        step_obs, reward, terminated = pool.step(actions if live is None else actions[live], live)
        live = np.arange(n * repeats) if live is None else live
        returns[live] += reward
        obs[live] = step_obs
        ended = live[terminated]
        if config.task.episode == "reset":
            if len(ended):
                obs[ended] = pool.reset(None, ids=ended)
        else:
            alive[ended] = False
            if not alive.any():
                break
    state = seen.state_dict()
    pool.close()
    policy.close()
    return returns.reshape(n, repeats), state


@pytest.mark.slow
@pytest.mark.parametrize(
    "task_id,episode,repeats,steps",
    [("HalfCheetah-v5", "stop", 2, 60), ("Hopper-v5", "stop", 1, 120), ("Hopper-v5", "reset", 1, 120)],
)
def test_lanes_equal_the_plain_loop_at_every_thread_count(task_id, episode, repeats, steps):
    config = cfg.resolve(
        task=task_id,
        condition="E",
        options={"repeats": repeats, "threads": 1, "task": {"steps": steps, "episode": episode}},
    )
    n, genomes, results = 7, None, {}
    # (lanes, native physics threads per lane): the defaults, and one and three physics threads
    layouts = ((1, None), (2, None), (3, None), (2, 1), (3, 3))
    for threads, physics_threads in layouts:
        evaluator = Evaluator(config, n, threads=threads, physics_threads=physics_threads)
        if genomes is None:
            genomes = np.random.default_rng(3).uniform(-1, 1, (n, evaluator.genome_size))
        norm = RunningNorm(evaluator.obs_dim)
        norm.merge(*evaluator.evaluate(genomes, 0, norm).obs_delta)  # a non-trivial normalizer
        results[threads, physics_threads] = (evaluator.evaluate(genomes, 4, norm), norm)
        assert len(evaluator.lanes) == threads
        # 7 simulations: lanes below HELPER_MIN_SIMS keep one physics thread unless told otherwise
        expected = physics_threads or 1
        assert [lane.pool.threads for lane in evaluator.lanes] == [min(expected, lane.n) for lane in evaluator.lanes]
        # the lanes step their rows of one policy: one compiled step kernel whatever the lane count
        assert all(lane.policy._step._kernel is evaluator.policy._step._kernel for lane in evaluator.lanes)
        evaluator.close()
    first, norm = results[1, None]
    for layout in layouts[1:]:  # bit-identical at any thread counts, observation statistics included
        other = results[layout][0]
        np.testing.assert_array_equal(other.returns, first.returns)
        np.testing.assert_array_equal(other.fitness, first.fitness)
        assert other.env_steps == first.env_steps and other.obs_delta[0] == first.obs_delta[0]
        np.testing.assert_array_equal(other.obs_delta[1], first.obs_delta[1])
        np.testing.assert_array_equal(other.obs_delta[2], first.obs_delta[2])
    returns, state = plain_rollouts(config, genomes, 4, norm)
    np.testing.assert_array_equal(first.returns, returns)  # bit for bit
    assert first.obs_delta[0] == state["count"] == first.env_steps
    np.testing.assert_allclose(first.obs_delta[1], state["mean"], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(first.obs_delta[2], state["m2"], rtol=1e-11)


@pytest.mark.parametrize("episode", ["reset", "stop"])
def test_big_lanes_split_into_parts_on_the_batch_path_only(episode):
    """Several lanes of at least HELPER_MIN_SIMS simulations on the batch path are LANE_PARTS pools
    of one native thread each by default (one pool on STOP_PHYSICS_THREADS threads where episodes
    stop), smaller ones one pool; Ant's contact cost (one MjData per simulation, Python threads)
    keeps one pool per lane; one lane keeps one pool; physics_threads k gives one pool per lane on
    k threads; a bad count is a clear error. Every layout gives the same returns (Hopper falls
    early: lanes finish unevenly and the finished lane helps)."""
    from envs.pool import parts_of

    big, small = 2 * HELPER_MIN_SIMS, 2 * HELPER_MIN_SIMS - 2  # lanes of HELPER_MIN_SIMS and one fewer
    default = (LANE_PARTS, 1) if episode == "reset" else (1, STOP_PHYSICS_THREADS)
    for task_id, batch in (("Hopper-v5", True), ("Ant-v5", False)):
        config = small_config(task_id=task_id, task={"steps": 12, "episode": episode})
        layouts = (
            (big, 2, None, default if batch else (1, 1)),
            (small, 2, None, (1, 1)),
            (4, 2, 2, (1, 2) if batch else (1, 1)),
            (big, 2, 2, (1, 2) if batch else (1, 1)),
            (big, 2, 1, (1, 1)),
            (big, 1, None, (1, 1)),
        )
        returns = {}
        for individuals, threads, physics_threads, (parts, per_part) in layouts:
            evaluator = Evaluator(config, individuals, threads=threads, physics_threads=physics_threads)
            try:
                pools = [(len(parts_of(lane.pool)), lane.pool.threads) for lane in evaluator.lanes]
                assert pools == [(parts, per_part)] * threads, (task_id, individuals, physics_threads)
                if individuals == big:
                    genomes = np.random.default_rng(5).uniform(-1, 1, (big, evaluator.genome_size))
                    result = evaluator.evaluate(genomes, 2, RunningNorm(evaluator.obs_dim))
                    returns[threads, physics_threads] = (result.returns, result.env_steps)
            finally:
                evaluator.close()
        first_returns, first_steps = returns[1, None]
        if episode == "stop":
            assert first_steps < big * 12  # some episodes stopped
        for other_returns, other_steps in returns.values():
            np.testing.assert_array_equal(other_returns, first_returns)
            assert other_steps == first_steps
    with pytest.raises(ValueError, match="physics_threads must be a positive int or None; got 0"):
        Evaluator(small_config(), 4, threads=2, physics_threads=0)


@pytest.mark.parametrize("episode,every", [("stop", 7), ("reset", 40)])
def test_segmented_rollouts_equal_plain_ones(episode, every):
    """simulate_in_segments stops the lanes at the start and every `every` steps (Hopper's "stop"
    episodes end before the rollout does) and gives exactly what simulate gives."""
    from engine.evaluate import SimulationResults

    config = small_config(task_id="Hopper-v5", task={"steps": 60, "episode": episode}, repeats=2)
    evaluator = Evaluator(config, 5, threads=2)
    try:
        genomes = np.random.default_rng().uniform(-1, 1, (5, evaluator.genome_size))
        norm = RunningNorm(evaluator.obs_dim)
        norm.merge(*evaluator.evaluate(genomes, 0, norm).obs_delta)
        plain = evaluator.simulate(genomes, 3, norm)
        calls = []

        def between(done):  # the lanes are all stopped here: their step counts stay put
            calls.append((done, sum(lane.env_steps for lane in evaluator.lanes)))

        segmented = evaluator.simulate_in_segments(genomes, 3, norm, every, between)
        for field in ("returns", "nonfinite", "counts", "shift", "s1", "s2"):
            np.testing.assert_array_equal(getattr(segmented, field), getattr(plain, field), err_msg=field)
        assert segmented.env_steps == plain.env_steps
        done = [d for d, _ in calls]
        assert done[0] == 0 and calls[0][1] == 0 and done == sorted(set(done))
        assert all(d % every == 0 or d == 60 for d in done) and done[-1] <= 60
        if episode == "reset":  # autoreset: every segment runs, to the last step
            assert done == list(range(0, 60, every)) + [60] and calls[-1][1] == plain.env_steps
            assert [count for _, count in calls] == [d * 10 for d in done]  # 5 individuals x 2 repeats
        with pytest.raises(ValueError, match="every must be a positive integer"):
            evaluator.simulate_in_segments(genomes, 3, norm, 0, between)
        again = SimulationResults.finish([evaluator.simulate(genomes, 3, norm)], evaluator)
        np.testing.assert_array_equal(again.returns, SimulationResults.finish([plain], evaluator).returns)
    finally:
        evaluator.close()


def test_obs_accumulator_matches_batch_statistics_and_drops_nonfinite_rows():
    rng = np.random.default_rng(5)
    n, dim, steps = 6, 4, 50
    data = rng.normal(3.0, 0.01, (steps, n, dim)) + rng.normal(0, 100, (1, n, dim))  # large offsets
    data[7, 2, 1] = np.nan
    data[9, 4, 3] = np.inf
    live_mask = np.ones((steps, n), bool)
    live_mask[30:, 1] = False
    acc = _ObsAccumulator(n, dim)
    acc.start(data[0])
    for t in range(steps):
        if live_mask[t].all():
            acc.add(data[t])
        else:
            acc.add_live(data[t], np.flatnonzero(live_mask[t]))
    count, mean, m2 = _ObsAccumulator.finish([acc], dim)
    expected = batch_statistics(data, dim, mask=live_mask)
    assert count == expected[0] == steps * n - 20 - 2
    np.testing.assert_allclose(mean, expected[1], rtol=1e-13)
    np.testing.assert_allclose(m2, expected[2], rtol=1e-10)
    # split into two lanes, the same numbers bit for bit
    lanes = [_ObsAccumulator(3, dim), _ObsAccumulator(3, dim)]
    for k, lane in enumerate(lanes):
        lane.start(data[0, 3 * k : 3 * k + 3])
        for t in range(steps):
            mask = live_mask[t, 3 * k : 3 * k + 3]
            lane.add(data[t, 3 * k : 3 * k + 3]) if mask.all() else lane.add_live(
                data[t, 3 * k : 3 * k + 3], np.flatnonzero(mask)
            )
    split = _ObsAccumulator.finish(lanes, dim)
    assert split[0] == count
    np.testing.assert_array_equal(split[1], mean)
    np.testing.assert_array_equal(split[2], m2)


@pytest.mark.slow
def test_a_rollouts_leg_depends_on_its_repeat_only_at_1_2_and_3_threads(tmp_path):
    # han/AntMutilated-v0 with legs none/FR/FL: repeat r of every individual runs legs[r % 3], whatever
    # the lane split, and the logs are the same at 1, 2 and 3 threads (shards: 2 as well)
    from engine.evolve import comparable_log, evolve
    from engine.runs import read_log

    legs = ["none", "FR", "FL"]
    options = dict(task_id="han/AntMutilated-v0", repeats=6, generations=2, strategy={"population": 2})
    options["task"] = {"steps": 20, "kwargs": {"legs": legs}}
    logs = []
    for threads, shards in ((1, 1), (2, 1), (3, 1), (2, 2)):
        config = small_config(**options, threads=threads, backend={"shards": shards})
        evaluator = Evaluator(config, 2, threads=threads)
        try:
            sim_legs = [leg for lane in evaluator.lanes for leg in lane.pool.task.sim_legs]
        finally:
            evaluator.close()
        assert sim_legs == [legs[s % 6 % 3] for s in range(12)], threads
        evolve(config, tmp_path / f"t{threads}-{shards}")
        logs.append(comparable_log(read_log(tmp_path / f"t{threads}-{shards}")))
    assert logs[0] == logs[1] == logs[2]
    # shards merge the observation statistics in another order (last bits of the normalizer), so
    # only the first generation, evaluated with the empty normalizer, must agree exactly
    assert logs[3][0] == logs[0][0]
