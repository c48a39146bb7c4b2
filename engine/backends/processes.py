"""Worker processes on this machine, for the local backend past the GIL.

In one process everything but MuJoCo's stepping holds the GIL (the policy kernels' launches, numpy,
the rollout's bookkeeping), so once the lanes' GIL-held time adds up to one core more threads stop
helping: `run.py bench` measures that share per task (HalfCheetah and Go1 ~4 % of a lane's CPU
since the compiled bookkeeping, i.e. ~25 busy lanes; Ant ~9 %, ~11). Past that the local backend
splits each shard's individuals over several processes, each an `Evaluator` over a contiguous
block with `threads / processes` lanes of its own.

A block returns its rollouts per simulation, not reduced (`engine.evaluate.SimulationResults`); the
driver joins the blocks in order and reduces them once, exactly as one evaluator reduces its lanes,
so 2 processes x 1 thread give the same log as 1 process x 2 threads, bit for bit.

The workers are spawned (a clean interpreter: no forked Taichi or MuJoCo threads), ignore SIGINT
(the driver handles Ctrl-C and closes them), die with the driver (PR_SET_PDEATHSIG on Linux) and
end when their pipe closes.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal

import numpy as np

from engine import config as cfg
from engine.evaluate import SimulationResults

#: Lanes one process runs before its GIL, not its cores, sets the pace: below the ~11 that the
#: bench measures for Ant (9 % of a lane's time holds the GIL; HalfCheetah and Go1 ~4 %, ~25), so
#: that a process's lanes seldom wait for each other.
LANES_PER_PROCESS = 8


def auto_processes(threads: int) -> int:
    """How many processes the local backend uses for `threads` lanes when not told."""
    return max(1, math.ceil(threads / LANES_PER_PROCESS))


def block_ranges(num_individuals: int, blocks: int) -> list[tuple[int, int]]:
    """Contiguous [start, stop) blocks of individuals, as even as can be, none empty; a block gets
    at least two simulations' worth of individuals where it can (as a lane does)."""
    blocks = max(1, min(blocks, num_individuals))
    edges = np.linspace(0, num_individuals, blocks + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _die_with_parent() -> None:
    if not hasattr(os, "sched_getaffinity"):  # not Linux: daemonic processes still end with the driver
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _reply(connection, message) -> bool:
    """Send to the driver; False when it is gone (it stopped the run: the worker ends quietly)."""
    try:
        connection.send(message)
    except OSError:  # BrokenPipeError and the like
        return False
    return True


def _worker(connection, config_dict: dict, threads: int) -> None:
    """A worker's life: build evaluators on demand, answer evaluations until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    import kernels
    from engine.evaluate import Evaluator
    from engine.normalization import RunningNorm

    config = cfg.from_dict(config_dict, import_user_code=False)
    kernels.init(threads=threads)
    evaluators: dict[int, Evaluator] = {}
    try:
        while True:
            try:
                message = connection.recv()
            except (EOFError, OSError):
                return
            if message is None:
                return
            try:
                if isinstance(message, int):  # build an evaluator for blocks of that many individuals
                    if message not in evaluators:
                        evaluators[message] = Evaluator(config, message, threads=threads)
                    if not _reply(connection, ("ok", None)):
                        return
                    continue
                genomes, generation, norm_state, individuals = message
                n = len(genomes)
                if n not in evaluators:
                    evaluators[n] = Evaluator(config, n, threads=threads)
                norm = RunningNorm(len(norm_state["mean"]))
                norm.load_state_dict(norm_state)
                answer = ("ok", evaluators[n].simulate(genomes, generation, norm, individuals))
            except Exception as error:  # reported to the driver, which stops the run in one line
                answer = ("error", f"{type(error).__name__}: {error}")
            if not _reply(connection, answer):
                return
    finally:
        for evaluator in evaluators.values():
            evaluator.close()


class WorkerError(RuntimeError):
    """A worker process failed or died."""


class ProcessPool:
    """`processes` worker processes with `threads` lanes in all, evaluating blocks of a shard."""

    def __init__(self, config: cfg.EvolveConfig, processes: int, threads: int, shape, shard_sizes=()):
        """shard_sizes: the run's shard sizes; the workers build their evaluators for them now (the
        pools, policies and compiled kernels), not in the first generation."""
        self.shape = shape  # repeats and obs_dim, for the reduction
        context = multiprocessing.get_context("spawn")
        per = [threads // processes + (1 if k < threads % processes else 0) for k in range(processes)]
        self.workers = []
        config_dict = cfg.to_dict(config)
        try:
            for lanes in per:
                parent, child = context.Pipe()
                process = context.Process(target=_worker, args=(child, config_dict, max(1, lanes)), daemon=True)
                process.start()
                child.close()
                self.workers.append((process, parent))
            sent = []
            for size in sorted(set(shard_sizes)):
                for (_, connection), (start, stop) in zip(self.workers, block_ranges(size, processes)):
                    connection.send(stop - start)
                    sent.append(connection)
            for connection in sent:
                self._answer(connection)
        except BaseException:
            self.close()
            raise

    def _answer(self, connection):
        process = next(p for p, c in self.workers if c is connection)
        try:
            status, payload = connection.recv()
        except (EOFError, OSError):
            raise WorkerError(f"a worker process (pid {process.pid}) ended") from None
        if status != "ok":
            raise WorkerError(f"a worker process failed: {payload}")
        return payload

    def evaluate(self, genomes: np.ndarray, generation: int, obs_norm, individuals: np.ndarray):
        """The shard `genomes` (its population indices `individuals`) -> its EvalResult."""
        blocks = block_ranges(len(genomes), len(self.workers))
        state = obs_norm.state_dict()
        used = self.workers[: len(blocks)]
        for (_, connection), (start, stop) in zip(used, blocks):
            connection.send((genomes[start:stop], generation, state, individuals[start:stop]))
        parts = [self._answer(connection) for _, connection in used]
        return SimulationResults.finish(parts, self.shape)

    def close(self) -> None:
        workers, self.workers = getattr(self, "workers", []), []
        for _, connection in workers:
            try:
                connection.send(None)
                connection.close()
            except OSError:
                pass
        for process, _ in workers:
            process.join(timeout=10)
            if process.is_alive():
                process.kill()
                process.join()
