"""The throughput work: `run.py bench` end to end (tiny, no timing assertions), the lane-split
evaluator against a plain rollout loop, thread-count independence, the vectorized seeds and the
per-simulation observation statistics."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import envs
from engine import config as cfg
from engine.evaluate import Evaluator, _ObsAccumulator, rollout_seeds
from engine.normalization import RunningNorm, batch_statistics
from engine.policies import build_policy

ROOT = Path(__file__).resolve().parents[1]


def test_bench_command_writes_the_report_as_json(tmp_path):
    path = tmp_path / "report.json"
    out = subprocess.run(
        [
            sys.executable,
            "run.py",
            "bench",
            "--populations",
            "4,6",
            "--threads",
            "1,2",
            "--steps",
            "4",
            "--slow-steps",
            "3",
            "--repeats",
            "1",
            "--slow-max-population",
            "4",
            "--no-startup",
            "--json",
            str(path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    assert "b/a" in out.stdout and "command: python run.py bench" in out.stdout
    report = json.loads(path.read_text())
    rows = report["rows"]
    assert [(row["P"], row["threads"]) for row in rows] == [(4, 1), (4, 2), (6, 1), (6, 2)]
    for row in rows:
        for key in (
            "physics",
            "physics_same_actions",
            "engine",
            "b_over_a",
            "b_over_a_same",
            "engine_us_per_individual_step",
        ):
            assert isinstance(row[key], float) and row[key] > 0, (key, row)
        slow = row["P"] <= 4
        for key in ("reference", "older", "b_over_c", "b_over_d"):
            assert (isinstance(row[key], float) and row[key] > 0) if slow else row[key] is None, (key, row)
        split = row["engine_cpu_split"]
        assert set(split) == {"physics", "pool_obs_reward", "kernel", "setup", "engine_rest"}
        assert split["physics"] > 0 and split["kernel"] > 0 and split["setup"] > 0, split
        counters = row["physics_counters"]
        assert set(counters) == {"random", "engine"} and all(c["nefc"] >= 0 for c in counters.values())
    assert [m["P"] for m in report["memory"]] == [4, 6] and all(m["peak_rss_mib"] > 0 for m in report["memory"])
    assert report["process_peak_rss_mib"] > 0 and "VmHWM" in report["memory_method"]
    assert report["startup"] is None
    assert not [p for p in tmp_path.iterdir() if p.name != "report.json"]


def test_bench_kernels_still_runs():
    out = subprocess.run(
        [sys.executable, "run.py", "bench", "kernels", "--populations", "4", "--steps", "2", "--repeats", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "ratio" in out.stdout


def test_bench_bad_threads_is_one_line_error():
    out = subprocess.run(
        [sys.executable, "run.py", "bench", "--threads", "0"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2
    assert out.stderr.strip().startswith("error: --threads") and "Traceback" not in out.stderr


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
    for threads in (1, 2, 3):
        evaluator = Evaluator(config, n, threads=threads)
        if genomes is None:
            genomes = np.random.default_rng(3).uniform(-1, 1, (n, evaluator.genome_size))
        norm = RunningNorm(evaluator.obs_dim)
        norm.merge(*evaluator.evaluate(genomes, 0, norm).obs_delta)  # a non-trivial normalizer
        results[threads] = (evaluator.evaluate(genomes, 4, norm), norm)
        assert len(evaluator.lanes) == threads
        evaluator.close()
    first, norm = results[1]
    for threads in (2, 3):  # bit-identical at any thread count, observation statistics included
        other = results[threads][0]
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


def test_physics_counters_are_mujocos_own():
    """The bench's contact / constraint / solver-iteration means equal plain MjData stepping."""
    import mujoco

    from benchmarks.throughput.ways import ACTION_BATCHES, Physics, count_physics

    physics = Physics("HalfCheetah-v5", 3, 1, 30, seed=5, kwargs={})
    try:
        counts = count_physics(physics)
        pool = physics.split.pools[0]
        pool.reset(np.arange(3) + 5)  # the state count_physics started from
        qpos, qvel = pool.sims.qpos.copy(), pool.sims.qvel.copy()
        model = pool.models[0]
        sums = dict(ncon=0.0, nefc=0.0, solver_niter=0.0)
        for i in range(3):
            data = mujoco.MjData(model)
            data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
            mujoco.mj_forward(model, data)
            for t in range(30):
                data.ctrl[:] = physics.actions[0][t % ACTION_BATCHES][i]
                mujoco.mj_step(model, data, nstep=pool.task.frame_skip)
                sums["ncon"] += data.ncon
                sums["nefc"] += data.nefc
                sums["solver_niter"] += data.solver_niter[0]
    finally:
        physics.close()
    for name, total in sums.items():
        assert counts[name] == pytest.approx(total / 90), name
    assert counts["ncon"] > 0  # the cheetah touches the floor
