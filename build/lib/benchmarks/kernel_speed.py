"""`python run.py bench kernels`: the Taichi Hebbian kernel against the same math batched in numpy.

`kernel_rows` times the Taichi Hebbian kernel against the same math batched in numpy
(`kernels.reference.ReferenceHebbianMLP` in float32) for the 17-16-6 HalfCheetah net under
condition E (window 10, update_every 4, max normalization).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np

# The 17-16-6 HalfCheetah net under condition E.
KERNEL_SIZES = (17, 16, 6)
KERNEL_CONDITION = dict(window=10, update_every=4, normalization="max")
DEFAULT_POPULATIONS = (128, 512, 2048, 8192)
DEFAULT_STEPS = 100
DEFAULT_REPEATS = 5
OBS_POOL = 8  # distinct observation batches cycled through (generated before timing)
WARMUP_STEPS = 8  # compiles the kernel and wakes the threads; two update cycles


def _seconds(step: Callable, observations: Sequence[np.ndarray], steps: int) -> float:
    n = len(observations)
    start = time.perf_counter()
    for t in range(steps):
        step(observations[t % n])
    return time.perf_counter() - start


def time_steps(candidates: dict[str, Callable], observations, steps: int, repeats: int) -> dict[str, list[float]]:
    """Seconds per block of `steps` calls for each candidate, `repeats` interleaved blocks each.

    The order of the candidates alternates between repeats so that neither always runs on the
    caches (or the CPU frequency) the other left behind.
    """
    names = list(candidates)
    for name in names:
        _seconds(candidates[name], observations, WARMUP_STEPS)
    seconds: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            seconds[name].append(_seconds(candidates[name], observations, steps))
    return seconds


def kernel_rows(
    populations: Iterable[int] = DEFAULT_POPULATIONS,
    steps: int = DEFAULT_STEPS,
    repeats: int = DEFAULT_REPEATS,
    threads: int | None = None,
    seed: int = 0,
    taichi_factory: Callable | None = None,
) -> list[dict]:
    """Microseconds per individual-step of `kernels.HebbianMLP` and of its numpy twin, per population.

    Returns one dict per population: ``P``, ``taichi_us``, ``numpy_us`` (medians over `repeats`
    interleaved blocks of `steps` steps), ``ratio`` = numpy_us / taichi_us, plus ``taichi_range``
    and ``numpy_range`` (min, max) and ``threads`` (the Taichi net's loop threads, as text).

    threads: passed to `kernels.HebbianMLP` (None: its own policy: one thread for small
    populations, else a serial or a parallel loop per step, whichever has been faster lately).
    taichi_factory: builds the Taichi net instead of `kernels.HebbianMLP` (same keyword
    arguments), for comparing kernel variants.
    """
    import kernels
    from kernels.reference import ReferenceHebbianMLP

    factory = taichi_factory or kernels.HebbianMLP
    rows = []
    for P in populations:
        rng = np.random.default_rng([seed, P])
        net = factory(sizes=KERNEL_SIZES, population=P, dtype="float32", threads=threads, **KERNEL_CONDITION)
        ref = ReferenceHebbianMLP(KERNEL_SIZES, P, dtype="float32", **KERNEL_CONDITION)
        genomes = rng.uniform(-1, 1, (P, net.genome_size)).astype(np.float32)
        for model in (net, ref):
            model.set_genomes(genomes)
            model.reset(seed=seed)
        observations = [rng.normal(0, 1, (P, KERNEL_SIZES[0])).astype(np.float32) for _ in range(OBS_POOL)]
        seconds = time_steps({"taichi": net.step, "numpy": ref.step}, observations, steps, repeats)
        per = 1e6 / (steps * P)
        taichi = [s * per for s in seconds["taichi"]]
        numpy_ = [s * per for s in seconds["numpy"]]
        taichi_us, numpy_us = statistics.median(taichi), statistics.median(numpy_)
        rows.append(
            dict(
                P=int(P),
                taichi_us=taichi_us,
                numpy_us=numpy_us,
                ratio=numpy_us / taichi_us,
                taichi_range=(min(taichi), max(taichi)),
                numpy_range=(min(numpy_), max(numpy_)),
                threads=_thread_mode(net),
            )
        )
        if hasattr(net, "close"):
            net.close()
    return rows


def _thread_mode(net) -> str:
    """ "1", "2", ... or, for a net that picks per step (`adaptive_threads`), "1|2 (x% on 2)"."""
    threads = getattr(net, "threads", 1)
    if getattr(net, "adaptive_threads", False):
        return f"1|{threads} ({net.parallel_share():.0%} on {threads})"
    return str(threads)


JSON_KEYS = ("P", "taichi_us", "numpy_us", "ratio")


def json_rows(rows: list[dict]) -> list[dict]:
    """The documented JSON form: keys P, taichi_us, numpy_us, ratio."""
    return [{key: row[key] for key in JSON_KEYS} for row in rows]


def format_kernel_table(rows: list[dict], steps: int, repeats: int) -> str:
    lines = [
        f"HebbianMLP {'-'.join(map(str, KERNEL_SIZES))}, window {KERNEL_CONDITION['window']}, "
        f"update_every {KERNEL_CONDITION['update_every']}, normalization {KERNEL_CONDITION['normalization']}, "
        f"float32; us per individual-step, median of {repeats} interleaved repeats of {steps} steps",
        f"{'P':>6} {'taichi_us':>10} {'(range)':>15} {'numpy_us':>10} {'(range)':>15} {'ratio':>7}  threads",
    ]
    for row in rows:
        t_lo, t_hi = row["taichi_range"]
        n_lo, n_hi = row["numpy_range"]
        lines.append(
            f"{row['P']:>6} {row['taichi_us']:>10.3f} {f'{t_lo:.3f}-{t_hi:.3f}':>15} "
            f"{row['numpy_us']:>10.3f} {f'{n_lo:.3f}-{n_hi:.3f}':>15} {row['ratio']:>6.2f}x  {row['threads']}"
        )
    return "\n".join(lines)
