"""The Ray backend: shards of the population evaluated by Ray actors, on one machine or a cluster.

Each actor (`ShardWorker`) owns one `Evaluator` per shard size of the run (the sizes are fixed for
the run, so env pools and compiled kernels live across generations). Each generation the driver
sends every shard's genomes, the generation and the frozen observation statistics to an idle actor,
collects (returns, fitness, nonfinite, obs delta, env steps) and combines them in index and shard
order (`engine.backends.base.combine`), exactly as the local backend does: same config, same log.

A shard whose actor dies (worker crash, node loss) is resubmitted to a surviving actor; the
generation goes on. With no actor left, `evaluate` raises `NoWorkersLeft`; the run folder still
holds the checkpoint of the last complete generation, so `--resume` continues from there.

Ray is optional (`pip install -e ".[ray]"`): it is imported only when this backend connects.
"""

from __future__ import annotations

import collections
import logging
import os
import socket
from dataclasses import dataclass

import numpy as np

from engine import config as cfg
from engine import isolation
from engine.backends.base import Backend, BackendError, NoWorkersLeft, check_genomes, combine, shard_ranges
from engine.evaluate import EvalResult
from engine.normalization import RunningNorm

INSTALL_HINT = 'pip install -e ".[ray]"'


def import_ray():
    try:
        import ray
    except ImportError:
        raise BackendError(f"--backend ray needs Ray, which is not installed here: {INSTALL_HINT}") from None
    return ray


def parse_address(address: str) -> tuple[str, int]:
    """ "HOST:PORT", "[v6]:PORT" or "ray://HOST:PORT" -> (host, port)."""
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise BackendError(
            f"--ray-address must be auto or HOST:PORT (the head's GCS port, 6379 by default); got {address!r}"
        )
    return host, int(port)


def probe(address: str, timeout: float) -> None:
    """Fail fast, with one line, where nothing listens: ray.init itself retries for minutes."""
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as error:
        reason = (
            f"no answer within {timeout:g} s"
            if isinstance(error, TimeoutError)
            else (error.strerror or str(error)).lower()
        )
        raise BackendError(
            f"cannot reach a Ray cluster at {address} ({reason}); is `ray start --head` running there?"
        ) from None


class ShardWorker:
    """The actor: evaluators for the run's shard sizes, kept for the whole run."""

    def __init__(self, config: dict, threads: int):
        self.config = cfg.from_dict(config)
        self.threads = threads
        self.evaluators: dict = {}

    def _evaluator(self, size: int):
        if size not in self.evaluators:
            from engine.evaluate import Evaluator

            self.evaluators[size] = Evaluator(self.config, size, self.threads)
        return self.evaluators[size]

    def prepare(self, sizes: list[int]) -> dict:
        for size in sizes:
            evaluator = self._evaluator(size)
        import ray

        return {
            "genome_size": evaluator.genome_size,
            "obs_dim": evaluator.obs_dim,
            "node": ray.get_runtime_context().get_node_id(),
            "pid": os.getpid(),
        }

    def evaluate(self, genomes: np.ndarray, generation: int, obs_state: tuple, start: int) -> tuple:
        count, mean, m2, var_floor, eps = obs_state
        obs_norm = RunningNorm(len(mean), var_floor, eps)
        obs_norm.load_state_dict({"count": count, "mean": mean, "m2": m2})
        result = self._evaluator(len(genomes)).evaluate(
            genomes, generation, obs_norm, individuals=np.arange(start, start + len(genomes))
        )
        return result.returns, result.fitness, result.nonfinite, result.obs_delta, result.env_steps


@dataclass
class Retry:
    """A shard resubmitted because its worker was lost."""

    generation: int
    """0-based generation being evaluated."""
    shard: int
    node: str
    """Ray node id of the lost worker."""
    error: str
    """The Ray exception's class name."""


class RayBackend(Backend):
    """`address`: None (a private Ray instance on this machine, or RAY_ADDRESS when set), "auto"
    (the cluster this machine joined with `ray start`) or HOST:PORT of the head's GCS. If this
    process is already connected to Ray (`ray.init` was called), that session is used as is.
    `workers`: actors to start (default: the cluster's CPUs / threads per worker, at most one per
    shard). Threads per worker: `config.threads`, or 1 when that is 0."""

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        connect_timeout: float = 5.0,
        start_timeout: float = 600.0,
    ):
        if workers is not None and workers < 1:
            raise BackendError(f"--workers must be >= 1; got {workers}")
        self.address, self.workers = address, workers
        self.connect_timeout, self.start_timeout = connect_timeout, start_timeout
        self.retries: list[Retry] = []
        self._ray = None
        self._owns_ray = False
        self._actors: list = []
        self._nodes: dict = {}

    # -- connection ------------------------------------------------------------------------------
    def _target(self, ray) -> str | None:
        address = self.address or os.environ.get("RAY_ADDRESS") or None
        if address is None or address == "local":
            return None
        if address == "auto":
            try:
                from ray._private.services import canonicalize_bootstrap_address

                resolved = canonicalize_bootstrap_address("auto")
            except ConnectionError:
                raise BackendError(
                    "--ray-address auto: no Ray cluster found on this machine; start one with "
                    "`ray start --head` (or join one with `ray start --address HEAD:6379`)"
                ) from None
            except (ImportError, AttributeError):
                return "auto"
            probe(resolved, self.connect_timeout)
            return resolved
        probe(address, self.connect_timeout)
        return address

    def connect(self) -> None:
        """Connect to (or start) Ray; a bad address raises BackendError within connect_timeout."""
        if self._ray is not None:
            return
        ray = import_ray()
        if not ray.is_initialized():
            target = self._target(ray)
            quiet = dict(logging_level=logging.WARNING, log_to_driver=False)
            try:
                if target is None:
                    with isolation.quiet_native_stderr():
                        ray.init(
                            address="local",
                            num_cpus=os.cpu_count() or 1,
                            include_dashboard=False,
                            _node_ip_address="127.0.0.1",  # nothing to advertise beyond this machine
                            **quiet,
                        )
                else:
                    ray.init(address=target, **quiet)
            except Exception as error:  # Ray raises several kinds; the command line needs one line
                where = f"at {target}" if target else "on this machine"
                lines = str(error).strip().splitlines() or [type(error).__name__]
                raise BackendError(f"cannot start Ray {where}: {lines[0]}") from None
            self._owns_ray = True
        self._ray = ray

    def cluster_cpus(self) -> int:
        self.connect()
        return int(self._ray.cluster_resources().get("CPU", 0))

    def cluster_nodes(self) -> int:
        self.connect()
        return sum(1 for node in self._ray.nodes() if node.get("Alive"))

    def planned_workers(self, threads_per_worker: int = 1) -> int:
        """Workers `start` would ask for, before the cap at one per shard."""
        return self.workers or max(1, self.cluster_cpus() // max(1, threads_per_worker))

    # -- the backend -----------------------------------------------------------------------------
    def _retryable(self):
        errors = self._ray.exceptions
        return tuple(
            getattr(errors, name)
            for name in (
                "RayActorError",
                "ObjectLostError",
                "NodeDiedError",
                "WorkerCrashedError",
                "OutOfMemoryError",
                "LocalRayletDiedError",
            )
            if hasattr(errors, name)
        )

    def start(self, config: cfg.EvolveConfig) -> None:
        self.connect()
        ray = self._ray
        self.config = config
        self.population = config.strategy.population
        self.ranges = shard_ranges(self.population, config.backend.shards)
        self.threads = config.threads or 1
        count = min(self.planned_workers(self.threads), len(self.ranges))
        cpus = self.cluster_cpus()
        if count * self.threads > cpus:
            raise BackendError(
                f"{count} Ray workers x {self.threads} threads need {count * self.threads} CPUs; the cluster has {cpus}"
            )
        sizes = sorted({stop - start for start, stop in self.ranges}, reverse=True)
        worker_class = ray.remote(ShardWorker).options(
            num_cpus=self.threads, scheduling_strategy="SPREAD", max_restarts=0, max_task_retries=0
        )
        config_dict = cfg.to_dict(config)
        actors = [worker_class.remote(config_dict, self.threads) for _ in range(count)]
        pending = {actor.prepare.remote(sizes): actor for actor in actors}
        ready, late = ray.wait(list(pending), num_returns=len(pending), timeout=self.start_timeout)
        info = None
        for ref in ready:
            try:
                info = ray.get(ref)
            except self._retryable():
                continue
            except ray.exceptions.RayTaskError as error:
                self._kill(actors)
                raise error.as_instanceof_cause() from None
            self._actors.append(pending[ref])
            self._nodes[pending[ref]] = info["node"]
        self._kill([pending[ref] for ref in late])
        if not self._actors:
            raise NoWorkersLeft(f"no Ray worker started within {self.start_timeout:g} s")
        self.genome_size, self.obs_dim = info["genome_size"], info["obs_dim"]

    def evaluate(self, genomes: np.ndarray, generation: int, obs_norm: RunningNorm) -> EvalResult:
        ray = self._ray
        genomes = check_genomes(genomes, self.population, self.genome_size)
        obs_state = (obs_norm.count, obs_norm.mean, obs_norm.m2, obs_norm.var_floor, obs_norm.eps)
        retryable = self._retryable()
        pending = collections.deque(range(len(self.ranges)))
        idle = collections.deque(self._actors)
        in_flight: dict = {}
        parts: list = [None] * len(self.ranges)
        while pending or in_flight:
            while pending and idle:
                shard, actor = pending.popleft(), idle.popleft()
                start, stop = self.ranges[shard]
                in_flight[actor.evaluate.remote(genomes[start:stop], generation, obs_state, start)] = (actor, shard)
            if not in_flight:
                raise NoWorkersLeft(
                    f"no Ray worker left (all {len(self._nodes)} died) during generation {generation + 1}"
                )
            (ref,), _ = ray.wait(list(in_flight), num_returns=1)
            actor, shard = in_flight.pop(ref)
            try:
                returns, fitness, nonfinite, obs_delta, env_steps = ray.get(ref)
            except retryable as error:
                self.retries.append(Retry(generation, shard, self._nodes.get(actor, "?"), type(error).__name__))
                self._actors.remove(actor)
                self._kill([actor])
                pending.appendleft(shard)  # to the next idle survivor
                continue
            except ray.exceptions.RayTaskError as error:
                raise error.as_instanceof_cause() from None
            parts[shard] = EvalResult(
                returns=returns, fitness=fitness, nonfinite=nonfinite, obs_delta=obs_delta, env_steps=env_steps
            )
            idle.append(actor)
        return combine(parts, self.obs_dim)

    def _kill(self, actors) -> None:
        for actor in actors:
            try:
                self._ray.kill(actor, no_restart=True)
            except Exception:  # already dead, or its node is gone
                pass

    def close(self) -> None:
        if self._ray is None:
            return
        self._kill(self._actors)
        self._actors = []
        if self._owns_ray:
            self._ray.shutdown()
            self._owns_ray = False
        self._ray = None
