"""Deploy evolved genomes and record, at every step, what the weights, the actions and the body do.

    traj = deploy("HalfCheetah-v5", {}, policy, genomes, obs_norm, steps=200, seeds=[0, 1])
    traj.rewards        # (N, T) step rewards
    traj.actions        # (N, T, act_dim) the clipped actions sent to the simulation
    traj.weights        # (N, T + 1, num_weights) float32: [:, 0] after reset, [:, t + 1] after step t
    traj.info["x_velocity"], traj.info["pendulum_contact"], ...   # (N, T) per-step task info

A deployment is one batched pass, one simulation and one network per rollout, stepped by the
same `engine.rollout.Rollout` as the evaluator's lanes (normalize the observation with the frozen
statistics, forward pass, clip, environment step; the Hebbian update runs inside the forward pass,
every tau steps).
It ignores the tasks' 1000-step time limit: `steps` is whatever the experiment needs (the pendulum
deployment is 50 s = 1000 steps at dt 0.05 s, the analyses' default 10 s = 200 steps).

Experiments on top of the plain rollout:
- freeze_at=S: from step S on the Hebbian updates are skipped (`policy.set_plastic(False)`), the
  forward passes go on, so weights[:, S:] all equal weights[:, S]. `freeze_mask` limits the freeze
  to some rollouts (a frozen and a plastic copy of one rollout in the same deployment).
- switch=[(S, genome), ...]: before step S the coefficients are swapped (`policy.set_genomes`),
  weights and activity buffers kept: the weight trajectory is continuous across the switch.
- push=(S, fx): a force fx (N) along x on the torso during step S (one control step).

Weights are stored flattened, layer after layer, each layer's (out, in) matrix row-major, as
float32: 10 s x 50 Hz x 368 weights is 74 kB per rollout, 50 s of Go1 (2500 x 720) 7 MB.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import envs
from engine import sizing
from engine.rollout import Rollout, StepSettings
from engine.trajectory import Trajectory

__all__ = [
    "Deployment",
    "Trajectory",
    "deploy",
    "deploy_run",
    "select_genomes",
    "task_dt",
    "seconds_to_steps",
]

#: `record` entries: what a deployment keeps besides rewards, termination flags and final info.
RECORDABLE = ("weights", "actions", "rewards", "velocity", "info", "qpos")
#: Per-step info keys recorded under "velocity" (when the task reports them).
VELOCITY_KEYS = ("x_position", "x_velocity", "pendulum_contact", "pendulum_hit")
#: What a deployment records unless told otherwise.
DEFAULT_RECORD = ("weights", "actions", "rewards", "velocity")


# --------------------------------------------------------------------------------------------------
# helpers


def task_dt(task_id: str, task_kwargs: dict | None = None) -> float:
    """Control period of a task, s (builds a one-simulation pool)."""
    pool = envs.make_pool(task_id, 1, threads=1, **(task_kwargs or {}))
    try:
        return float(pool.dt)
    finally:
        pool.close()


def seconds_to_steps(seconds: float, dt: float) -> int:
    """round(seconds / dt), at least 1."""
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number; got {seconds!r}")
    return max(1, int(round(seconds / dt)))


def _initial_weights(layer_shapes, weight_seeds: np.ndarray, initial_weights):
    """None: the policy's own W0 range (its config's init_weight_range); a float r: U(-r, r) from each
    rollout's seed; a list: as given."""
    if initial_weights is None:
        return None
    if np.isscalar(initial_weights):
        from kernels._common import initial_weights as draw

        r = float(initial_weights)
        if not (np.isfinite(r) and r > 0):
            raise ValueError(f"initial_weights range must be a positive number; got {initial_weights!r}")
        return draw(layer_shapes, len(weight_seeds), np.asarray(weight_seeds), r)  # the kernels' own streams
    return list(initial_weights)


def _flat_weights(policy) -> np.ndarray:
    return np.concatenate([w.reshape(w.shape[0], -1) for w in policy.weights()], axis=1)


def _broadcast_genomes(genomes, n: int, size: int | None) -> np.ndarray:
    genomes = np.asarray(genomes, np.float64)
    if genomes.ndim == 1:
        genomes = np.broadcast_to(genomes, (n, genomes.shape[0]))
    if genomes.ndim != 2 or genomes.shape[0] != n or (size is not None and genomes.shape[1] != size):
        raise ValueError(f"genomes must have shape ({n}, {size}) or ({size},); got {np.shape(genomes)}")
    return np.ascontiguousarray(genomes)


def _torso_body(model) -> int:
    import mujoco

    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    return body if body >= 0 else 1


# --------------------------------------------------------------------------------------------------
# deployment


@dataclass(frozen=True)
class Deployment:
    """What one deployment runs and records, besides the task, the network and the genomes."""

    steps: int
    """Control steps of every rollout."""
    seeds: np.ndarray
    """(N,) environment seeds, one per rollout."""
    weight_seeds: np.ndarray
    """(N,) seeds of the initial weights."""
    record: tuple[str, ...] = DEFAULT_RECORD
    """Among RECORDABLE: what is kept besides rewards, termination flags and final info."""
    freeze_at: int | None = None
    """From this step on the Hebbian updates are skipped (in the rollouts of freeze_mask)."""
    freeze_mask: np.ndarray | None = None
    """(N,) bool: the rollouts the freeze applies to; None: all."""
    switch: tuple[tuple[int, Any], ...] = ()
    """((step, genomes), ...): the coefficients swapped in before each step, weights kept."""
    push: tuple[int, float] | None = None
    """(step, fx): a force fx (N) along x on the torso during that step."""
    initial_weights: Any = None
    """None: the policy's own W0 range; a float r: U(-r, r); a list of (N, out, in) arrays."""

    def __post_init__(self):
        unknown = [r for r in self.record if r not in RECORDABLE]
        if unknown:
            raise ValueError(f"record entries must be among {', '.join(RECORDABLE)}; got {unknown}")
        n = len(self.seeds)
        if n < 1:
            raise ValueError("seeds must hold at least one seed")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1; got {self.steps}")
        if self.weight_seeds.shape != (n,):
            raise ValueError(f"weight_seeds must hold {n} seeds; got {self.weight_seeds.shape}")
        if self.freeze_at is not None and not 0 <= self.freeze_at <= self.steps:
            raise ValueError(f"freeze_at must be in [0, {self.steps}]; got {self.freeze_at}")


def deploy(
    task_id: str,
    task_kwargs: dict | None,
    policy,
    genomes,
    obs_norm,
    steps: int,
    seeds,
    action_clip: float = 1.0,
    record: Sequence[str] = DEFAULT_RECORD,
    freeze_at: int | None = None,
    switch: Sequence[tuple[int, Any]] | None = None,
    *,
    freeze_mask=None,
    push: tuple[int, float] | None = None,
    obs_clip: float | None = None,
    weight_seeds=None,
    initial_weights=None,
    episode: str = "stop",
    update_every: int | None = None,
    threads: int | None = None,
) -> Trajectory:
    """Run N rollouts of `steps` steps and record them; see the module docstring.

    policy: a kernels policy with population N (used as is), or an `engine.config.PolicyConfig`
        (built here for N individuals, tau from its hebb_hz or update_every unless `update_every`
        is given; the built network is kept for the next deployment of the same shape).
    genomes: (N, genome_size), or (genome_size,) for the same genome in every rollout.
    obs_norm: a (frozen) `engine.normalization.RunningNorm`, or None for raw observations;
        obs_clip clips the normalized observations as the evaluator does (config.obs_clip).
    seeds: (N,) environment seeds; weight_seeds (default: seeds) seed the initial weights, which
        are U(-r, r) with r the policy config's init_weight_range, unless initial_weights is a
        range r (U(-r, r)) or a list of (N, out, in) arrays.
    episode: after a termination, "stop" (the rollout stops: rewards 0, weights and actions NaN),
        "reset" (autoreset, the weights go on: the engine's task.episode = "reset"), or "ignore"
        (keep stepping the terminated simulation); see `engine.rollout`.
    """
    seeds = np.asarray(seeds, np.int64).reshape(-1)
    plan = Deployment(
        steps=int(steps),
        seeds=seeds,
        weight_seeds=seeds.copy() if weight_seeds is None else np.asarray(weight_seeds, np.int64).reshape(-1),
        record=tuple(record),
        freeze_at=None if freeze_at is None else int(freeze_at),
        freeze_mask=freeze_mask,
        switch=tuple(sorted(((int(s), g) for s, g in (switch or ())), key=lambda item: item[0])),
        push=push,
        initial_weights=initial_weights,
    )
    settings = StepSettings.frozen(obs_norm, action_clip=action_clip, episode=episode, obs_clip=obs_clip)
    task_kwargs = dict(task_kwargs or {})
    n = len(seeds)
    if n < 1 or plan.steps < 1:
        raise ValueError(f"a deployment needs at least one rollout and one step; got {n} and {plan.steps}")
    sizing.check_deployment(n, plan.steps, 16)  # rewards, flags and the task's info, before the pool exists
    pool = envs.make_pool(task_id, n, threads=threads, **task_kwargs)
    try:
        if not hasattr(policy, "step"):
            from engine.config import update_every as resolve_update_every

            tau = update_every or resolve_update_every(policy, pool.dt)
            policy = _cached_policy(policy, pool.obs_dim, pool.act_dim, n, tau)
        elif getattr(policy, "population", n) != n:
            raise ValueError(f"policy has population {policy.population}, deployment has {n} rollouts")
        elif update_every is not None:
            policy.update_every = update_every
        return _run(pool, policy, genomes, plan, settings, task_id, task_kwargs)
    finally:
        pool.close()


#: Networks built from a PolicyConfig, kept for the next deployment of the same shape: building one
#: compiles its Taichi kernels (seconds), and the analyses deploy the same network many times.
_POLICIES: dict = {}
_POLICY_CACHE_SIZE = 4


def _cached_policy(policy_config, obs_dim: int, act_dim: int, population: int, tau: int):
    from engine.policies import build_policy

    key = (repr(dataclasses.asdict(policy_config)), obs_dim, act_dim, population)
    net = _POLICIES.pop(key, None)
    if net is None:
        net = build_policy(policy_config, obs_dim, act_dim, population, update_every=tau)
        while len(_POLICIES) >= _POLICY_CACHE_SIZE:
            oldest = next(iter(_POLICIES))
            _POLICIES.pop(oldest).close()
    elif hasattr(net, "update_every"):
        net.update_every = tau
    _POLICIES[key] = net  # most recently used last
    return net


def _run(pool, policy, genomes, plan: Deployment, settings: StepSettings, task_id, task_kwargs) -> Trajectory:
    n, T, record = len(plan.seeds), plan.steps, plan.record
    genome_size = getattr(policy, "genome_size", None)
    plastic = hasattr(policy, "weights") and hasattr(policy, "set_plastic")
    if (plan.freeze_at is not None) and not plastic:
        raise ValueError("freeze_at needs a plastic policy (one with set_plastic)")
    if "weights" in record and not plastic:
        record = tuple(r for r in record if r != "weights")
    if hasattr(policy, "set_genomes"):
        policy.set_genomes(_broadcast_genomes(genomes, n, genome_size))
    switch = [(s, _broadcast_genomes(g, n, genome_size)) for s, g in plan.switch]
    layer_shapes = tuple(tuple(s) for s in getattr(policy, "layer_shapes", ()))
    init = _initial_weights(layer_shapes, plan.weight_seeds, plan.initial_weights) if plastic else None
    if hasattr(policy, "reset"):
        if init is not None:
            policy.reset(weights=init)
        else:
            policy.reset(seed=plan.weight_seeds)
    if plastic:
        policy.set_plastic(np.ones(n, bool))
    if plan.freeze_at is not None:
        mask = np.ones(n, bool) if plan.freeze_mask is None else np.asarray(plan.freeze_mask, bool).reshape(n)

    widths = 16 + pool.act_dim * ("actions" in record) + pool.sims.qpos.shape[1] * ("qpos" in record)
    if "weights" in record:
        widths += sum(o * i for o, i in layer_shapes)
    sizing.check_deployment(n, T, widths)
    rollout = Rollout(pool, policy)
    rollout.start([int(s) for s in plan.seeds], settings)
    rewards = np.zeros((n, T))
    terminated = np.zeros((n, T), bool)
    alive_steps = np.zeros((n, T), bool)
    actions_rec = np.full((n, T, pool.act_dim), np.nan, np.float32) if "actions" in record else None
    weights_rec = None
    if "weights" in record:
        w0 = _flat_weights(policy)
        weights_rec = np.full((n, T + 1, w0.shape[1]), np.nan, np.float32)
        weights_rec[:, 0] = w0
    qpos_rec = None
    if "qpos" in record:
        qpos_rec = np.full((n, T + 1, pool.sims.qpos.shape[1]), np.nan)
        qpos_rec[:, 0] = pool.sims.qpos
    info_rec: dict[str, np.ndarray] = {}
    info_keys = None  # decided at the first step
    push_step = None if plan.push is None else int(plan.push[0])
    push_body = _torso_body(pool.models[0]) if plan.push is not None else None
    pending_switch = list(switch)
    everyone = np.arange(n)

    for t in range(T):
        while pending_switch and pending_switch[0][0] <= t:
            policy.set_genomes(pending_switch.pop(0)[1])
        if plan.freeze_at is not None and t == plan.freeze_at:
            policy.set_plastic(~mask)
        if t == push_step:
            pool.sims.array("xfrc_applied")[:, push_body, 0] = float(plan.push[1])
        ids, reward, term = rollout.step()
        if t == push_step:
            pool.sims.array("xfrc_applied")[:, push_body, 0] = 0.0
        sel = everyone if ids is None else ids
        rewards[sel, t] = reward
        terminated[sel, t] = term
        alive_steps[sel, t] = True
        if actions_rec is not None:
            actions_rec[sel, t] = rollout.actions[sel]
        if weights_rec is not None:
            weights_rec[sel, t + 1] = _flat_weights(policy)[sel]
        if qpos_rec is not None:
            qpos_rec[sel, t + 1] = pool.sims.qpos[sel]
        if "velocity" in record or "info" in record:
            info = pool.info()
            if info_keys is None:
                info_keys = [
                    k
                    for k, v in info.items()
                    if np.ndim(v) == 1
                    and np.asarray(v).dtype.kind in "biuf"
                    and ("info" in record or k in VELOCITY_KEYS)
                ]
                for k in info_keys:
                    kind = np.asarray(info[k]).dtype.kind
                    info_rec[k] = np.zeros((n, T), bool) if kind == "b" else np.full((n, T), np.nan)
            for k in info_keys:
                info_rec[k][sel, t] = np.asarray(info[k])[sel]
        if rollout.end_episodes(term):
            break

    final = pool.info()
    final_info = {k: np.array(v) for k, v in final.items()}
    return Trajectory(
        task_id=task_id,
        task_kwargs=task_kwargs,
        dt=float(pool.dt),
        seeds=plan.seeds,
        rewards=rewards,
        terminated=terminated,
        alive=alive_steps,
        actions=actions_rec,
        weights=weights_rec,
        layer_shapes=layer_shapes,
        info=info_rec,
        final_info=final_info,
        qpos=qpos_rec,
        nonfinite=policy.nonfinite() if hasattr(policy, "nonfinite") else np.zeros(n, bool),
        weight_seeds=plan.weight_seeds,
        update_every=getattr(policy, "update_every", None),
        freeze_at=plan.freeze_at,
        switch_steps=tuple(s for s, _ in switch),
        push_step=push_step,
    )


# --------------------------------------------------------------------------------------------------
# runs


def select_genomes(run, which="best") -> np.ndarray:
    """Genomes of a loaded run: "best" (1, d); an int K: row K of the last population (1, d);
    "top:K": the K best of the last population by fitness (K, d), best first."""
    if isinstance(which, str) and which == "best":
        return np.asarray(run.best_genome, np.float64)[None]
    population = np.asarray(run.population, np.float64)
    if isinstance(which, str) and which.startswith("top:"):
        k = int(which[4:])
        fitness = np.asarray(run.fitness, np.float64)
        fitness = np.where(np.isfinite(fitness), fitness, -np.inf)
        order = np.argsort(-fitness, kind="stable")[: max(1, min(k, len(population)))]
        return population[order]
    k = int(which)
    if not 0 <= k < len(population):
        raise ValueError(f"genome index {k} is outside the last population (0..{len(population) - 1})")
    return population[k][None]


def deploy_run(
    run,
    genomes=None,
    steps: int | None = None,
    seeds=None,
    *,
    seconds: float | None = None,
    task_id: str | None = None,
    task_kwargs: dict | None = None,
    extra_task_kwargs: dict | None = None,
    **kwargs,
) -> Trajectory:
    """`deploy` with everything taken from a loaded run (`engine.runs.load_run`).

    genomes: (N, d) or (d,) (default: the best genome, one rollout); steps (or seconds; default
    the run's task.steps); seeds (default 0..N-1). task_id/task_kwargs replace the run's task
    (e.g. PendulumCheetah for a HalfCheetah run), extra_task_kwargs are merged into them. Other
    keywords go to `deploy` (record, freeze_at, switch, push, weight_seeds, initial_weights, ...).
    """
    config = run.config
    if genomes is None:
        genomes = select_genomes(run, "best")
    genomes = np.asarray(genomes, np.float64)
    if genomes.ndim == 1:
        genomes = genomes[None]
    if seeds is None:
        seeds = np.arange(len(genomes))
    seeds = np.asarray(seeds, np.int64).reshape(-1)
    if len(genomes) == 1 and len(seeds) > 1:
        genomes = np.repeat(genomes, len(seeds), axis=0)
    task_id = task_id or config.task.id
    if task_kwargs is None:
        task_kwargs = dict(config.task.kwargs) if task_id == config.task.id else {}
    task_kwargs = {**task_kwargs, **(extra_task_kwargs or {})}
    dt = task_dt(task_id, task_kwargs)
    if steps is None:
        steps = seconds_to_steps(seconds, dt) if seconds is not None else int(config.task.steps)
    obs_norm = run.obs_norm if getattr(config, "obs_norm", True) else None
    kwargs.setdefault("action_clip", config.task.action_clip)
    kwargs.setdefault("obs_clip", getattr(config, "obs_clip", 0.0) or None)
    kwargs.setdefault("episode", getattr(config.task, "episode", "stop"))
    if "update_every" not in kwargs:
        from engine.config import update_every as resolve_update_every

        # tau from the run's own task (its dt): a HalfCheetah rule keeps its tau in PendulumCheetah
        kwargs["update_every"] = resolve_update_every(
            config.policy, task_dt(config.task.id, dict(config.task.kwargs)) if task_id != config.task.id else dt
        )
    return deploy(task_id, task_kwargs, config.policy, genomes, obs_norm, steps, seeds, **kwargs)
