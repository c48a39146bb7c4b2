"""What every Taichi policy shares: field ownership, dtype plumbing, the population loop split and
the launch path of the step kernels."""

import copy
import math
import time
import weakref

import numpy as np
import taichi as ti
from taichi.lang import impl as _ti_impl

from . import _runtime
from ._common import DTYPES, check_positive_int, dtype_name

TI_DTYPES = {"float32": ti.f32, "float64": ti.f64}
#: the numpy dtype of each field dtype the policies use
_FIELD_DTYPES = {ti.f32: np.float32, ti.f64: np.float64, ti.i32: np.int32}


@ti.func
def is_nonfinite(x, is_double: ti.template()):
    """NaN/inf test on the exponent bits: Taichi compiles with fast-math, under which `x != x` may fold."""
    result = False
    if ti.static(is_double):
        result = (ti.bit_cast(x, ti.u64) & ti.u64(0x7FF0000000000000)) == ti.u64(0x7FF0000000000000)
    else:
        result = (ti.bit_cast(x, ti.u32) & ti.u32(0x7F800000)) == ti.u32(0x7F800000)
    return result


@ti.func
def individual(p, limit: ti.template()):
    """The loop index over individuals clamped to [0, limit]: a no-op at run time that tells LLVM
    the index range, so that it can prove a row's neighbouring elements adjacent in memory (field
    indices are 32-bit; without a range they might wrap) and vectorize across them. `limit`
    depends on the net, never on the population: see `TaichiPolicy` on `count`.
    """
    return ti.min(ti.max(p, 0), limit)


@ti.func
def load_observation(p, row, obs: ti.types.ndarray(ndim=2), act: ti.template(), n_obs: ti.template()):
    """The input layer's activity of individual p: its observation, obs[row]."""
    for j in range(n_obs):
        act[p, j] = obs[row, j]


@ti.func
def emit_actions(
    p,
    row,
    act: ti.template(),
    first: ti.template(),
    count: ti.template(),
    out: ti.types.ndarray(ndim=2),
    nonfinite: ti.template(),
    is_double: ti.template(),
):
    """Copy individual p's output units act[p, first:first + count] to out[row]; returns its
    non-finite flag, the stored one or'ed with the actions' own."""
    bad = nonfinite[p]
    for i in range(count):
        a = act[p, first + i]
        out[row, i] = a
        bad |= ti.cast(is_nonfinite(a, is_double), ti.i32)
    return bad


# Copies of blocks of individuals' rows between numpy and a field, one kernel per rank. The loops
# are serial and explicit: a lane loads its genomes once per rollout, and a struct-for over the
# array (`ti.grouped`) ran on Taichi's pool with its index arithmetic per element, 2.9 ms of wall
# time for 256 HalfCheetah genomes during which the launching lane held the GIL, against 0.45 ms
# of its own thread's time for these loops (2026-12-24).
@ti.kernel
def _rows_1(field: ti.template(), array: ti.types.ndarray(ndim=1), start: ti.i32, into_field: ti.template()):
    ti.loop_config(serialize=True)
    for i in range(array.shape[0]):
        if ti.static(into_field):
            field[start + i] = array[i]
        else:
            array[i] = field[start + i]


@ti.kernel
def _rows_2(field: ti.template(), array: ti.types.ndarray(ndim=2), start: ti.i32, into_field: ti.template()):
    ti.loop_config(serialize=True)
    for i in range(array.shape[0]):
        for a in range(array.shape[1]):
            if ti.static(into_field):
                field[start + i, a] = array[i, a]
            else:
                array[i, a] = field[start + i, a]


@ti.kernel
def _rows_3(field: ti.template(), array: ti.types.ndarray(ndim=3), start: ti.i32, into_field: ti.template()):
    ti.loop_config(serialize=True)
    for i in range(array.shape[0]):
        for a in range(array.shape[1]):
            for b in range(array.shape[2]):
                if ti.static(into_field):
                    field[start + i, a, b] = array[i, a, b]
                else:
                    array[i, a, b] = field[start + i, a, b]


#: field[start + i, ...] <-> array[i, ...], by the array's rank; into_field True: array -> field
_ROWS = {1: _rows_1, 2: _rows_2, 3: _rows_3}


@ti.func
def fast_tanh(x):
    """tanh through one exp: Taichi's CPU tanh costs ~18 ns, this ~3 ns; absolute error ~1 ulp of 1.

    Saturates exactly to +-1 (exp overflows to inf or underflows to 0) and propagates NaN.
    """
    return 1.0 - 2.0 / (ti.exp(2.0 * x) + 1.0)


# exp2 on [-1/2, 1/2]: Cephes exp2f's polynomial (float32) and exp2's rational form (float64).
_EXP2_F32 = (
    1.535336188319500e-4,
    1.339887440266574e-3,
    9.618437357674640e-3,
    5.550332471162809e-2,
    2.402264791363012e-1,
    6.931472028550421e-1,
)
_EXP2_F64_P = (2.30933477057345225087e-2, 2.02020656693165307700e1, 1.51390680115615096133e3)
_EXP2_F64_Q = (2.33184211722314911771e2, 4.36821166879210612817e3)


@ti.func
def vector_tanh(x, is_double: ti.template()):
    """`fast_tanh` with exp written out (range reduction to 2^n * 2^f and a polynomial in f), so
    that LLVM vectorizes it across a layer's outputs: a call to libm's exp keeps every unit scalar.

    Same formula and error class as `fast_tanh` (absolute error ~1.5 ulp of 1); saturates
    exactly to +-1 (also for +-inf) and propagates NaN. Constants go through `ti.f64(...)`:
    a bare Python float in a kernel is an f32 literal.
    """
    result = x
    if ti.static(is_double):
        # 2x clamped so that exp(2x) stays finite and normal; beyond, 1 - 2/(e + 1) is already +-1.
        y = ti.min(ti.max(ti.f64(2.0) * x, ti.f64(-708.0)), ti.f64(709.0)) * ti.f64(1.4426950408889634)
        n = ti.floor(y + ti.f64(0.5))
        f = y - n
        ff = f * f
        px = f * ((ti.f64(_EXP2_F64_P[0]) * ff + ti.f64(_EXP2_F64_P[1])) * ff + ti.f64(_EXP2_F64_P[2]))
        qx = (ff + ti.f64(_EXP2_F64_Q[0])) * ff + ti.f64(_EXP2_F64_Q[1])
        e = (ti.f64(1.0) + ti.f64(2.0) * px / (qx - px)) * ti.bit_cast((ti.cast(n, ti.i64) + 1023) << 52, ti.f64)
        is_nan = (ti.bit_cast(x, ti.u64) & ti.u64(0x7FFFFFFFFFFFFFFF)) > ti.u64(0x7FF0000000000000)
        result = ti.select(is_nan, x, ti.f64(1.0) - ti.f64(2.0) / (e + ti.f64(1.0)))
    else:
        y = ti.min(ti.max(ti.f32(2.0) * x, ti.f32(-87.0)), ti.f32(88.0)) * ti.f32(1.4426950408889634)
        n = ti.floor(y + ti.f32(0.5))
        f = y - n
        poly = ti.f32(_EXP2_F32[0])
        for c in ti.static(_EXP2_F32[1:]):
            poly = poly * f + ti.f32(c)
        e = (ti.f32(1.0) + f * poly) * ti.bit_cast((ti.cast(n, ti.i32) + 127) << 23, ti.f32)
        is_nan = (ti.bit_cast(x, ti.u32) & ti.u32(0x7FFFFFFF)) > ti.u32(0x7F800000)
        result = ti.select(is_nan, x, ti.f32(1.0) - ti.f32(2.0) / (e + ti.f32(1.0)))
    return result


class FastLaunch:
    """Launches one compiled kernel without Taichi's per-call Python argument handling.

    `Kernel.__call__` re-derives the template key and converts every argument in Python on each
    call: about 45 us for two numpy arrays and three ints here, against about 10 us for the launch
    itself, i.e. more than the whole step of a few hundred individuals. A policy always calls its
    step kernel with C-contiguous arrays of one dtype and ndim and with ints (its `step` checks
    them), so the compiled kernel is fixed and the arguments can be set directly. This uses Taichi
    internals (1.7); where they differ, or the first fast launch fails before running, it falls
    back to the ordinary call.

    `kinds`: "array" or "int" per kernel argument, in order.
    """

    def __init__(self, kernel, example_args, kinds):
        self._kernel = kernel
        self._example = tuple(example_args)
        self._kinds = tuple(kinds)
        self._arrays = tuple(i for i, kind in enumerate(self._kinds) if kind == "array")
        # (Taichi's argument key, the position) of each int argument
        self._int_keys = tuple(((i,), i) for i, kind in enumerate(self._kinds) if kind != "array")
        self._checked = False
        # the last launch's context, and the arrays it points at (held, so that their memory stays)
        self._context_arrays: tuple = ()
        self._context_ints: list = []
        self._last_context = None
        self._compiled = None
        try:
            primal = kernel._primal
            key = primal.ensure_compiled(*example_args)
            self._fast = (primal.compiled_kernels[key], _ti_impl.get_runtime().prog)
        except Exception:  # another Taichi version: the ordinary call still works
            self._fast = None

    def __call__(self, *args, key=0):
        """`key` is unused (see `AdaptiveLaunch`)."""
        if self._fast is None:
            self._kernel(*args)
            return
        if self._checked:
            context = self._context(args)
        else:
            try:
                context = self._context(args)
            except Exception:
                self._fast = None
                self._kernel(*args)
                return
            self._checked = True
        t_kernel, prog = self._fast
        if self._compiled is None:
            self._compiled = prog.compile_kernel(prog.config(), prog.get_device_caps(), t_kernel)
        prog.launch_kernel(self._compiled, context)

    def _context(self, args):
        """The launch context for args. A policy steps the same buffers every call, so the last
        context is reused while its arrays are the same objects (setting an array argument costs
        ~10 us, a launch's kernel ~50 us for a few hundred individuals), and only the ints that
        changed are set anew (the context keeps the others). The held references keep those arrays'
        memory in place (numpy refuses to resize them). Written for the reused case: a launch's
        Python was half of an empty launch's time."""
        context = self._last_context
        if context is None or any([args[i] is not held for i, held in zip(self._arrays, self._context_arrays)]):
            arrays = tuple([args[i] for i in self._arrays])
            context = self._fast[0].make_launch_context()
            for index, value in zip(self._arrays, arrays):
                context.set_arg_external_array_with_shape((index,), value.ctypes.data, value.nbytes, value.shape, 0)
            self._last_context, self._context_arrays = context, arrays
            self._context_ints = [None] * len(self._int_keys)
        held = self._context_ints
        k = 0
        for key, index in self._int_keys:
            value = args[index]
            if held[k] != value:
                value = int(value)
                context.set_arg_int(key, value)
                held[k] = value
            k += 1
        return context


class AdaptiveLaunch:
    """Runs whichever of a serial and a parallel build of one step kernel has been faster lately.

    On two shared cores a parallel loop waits for whichever worker thread the scheduler has
    preempted: measured here 1.5-4x slower than the serial loop once other processes keep one or
    two cores busy, whereas on free cores it nearly halves a large step. So every call is timed,
    per `key` (a step with a Hebbian update costs more than one without); a variant's cost is the
    median of its last `SAMPLES` times, and the other variant is re-timed once every
    `EXPLORE_EVERY` calls and taken over only when more than `MARGIN` faster. Individuals are
    independent, so both builds compute exactly the same numbers: switching never shows in results.
    """

    EXPLORE_EVERY = 32
    SAMPLES = 5
    MARGIN = 0.1

    def __init__(self, serial, parallel):
        self._variants = (serial, parallel)
        self._times = {}  # (variant, key) -> recent seconds per call
        self._best = {}  # key -> variant in use
        self._calls = {}  # key -> calls so far
        self._warm = [False, False]  # a variant's first call compiles it: not timed
        self.calls = [0, 0]  # calls per variant: (serial, parallel)

    def _cost(self, variant, key):
        times = self._times.get((variant, key), ())
        return sorted(times)[len(times) // 2] if times else None

    def __call__(self, *args, key=0):
        n = self._calls.get(key, 0)
        self._calls[key] = n + 1
        counts = [len(self._times.get((v, key), ())) for v in (0, 1)]
        if min(counts) < 3:  # measure both a few times first
            choice = 0 if counts[0] <= counts[1] else 1
        else:
            best = self._best.get(key, 0)
            choice = 1 - best if n % self.EXPLORE_EVERY == 0 else best
        start = time.perf_counter()
        self._variants[choice](*args)
        elapsed = time.perf_counter() - start
        self.calls[choice] += 1
        if not self._warm[choice]:
            self._warm[choice] = True
            return
        times = self._times.setdefault((choice, key), [])
        times.append(elapsed)
        del times[: -self.SAMPLES]
        serial, parallel = self._cost(0, key), self._cost(1, key)
        if serial is not None and parallel is not None:
            best = self._best.get(key, 0)
            other, mine = (parallel, serial) if best == 0 else (serial, parallel)
            if other < (1.0 - self.MARGIN) * mine:
                self._best[key] = 1 - best


def _closed(*args, **kwargs):
    raise RuntimeError("this policy was closed; its fields are freed")


class TaichiPolicy:
    """Base of the population-batched policies.

    threads: CPU threads for the loop over individuals. None: one thread below
    `PARALLEL_MIN_POPULATION` individuals; above, a serial and a parallel (all of Taichi's threads)
    build of the step kernel, and each step runs the one that has been faster lately (see
    `AdaptiveLaunch`). An int fixes the number of threads (capped at Taichi's).

    Fields live in a private SNode tree that `close()` (or garbage collection) frees, so that many
    policies can be built and dropped in one process. The price: a step kernel closes over its
    policy's fields, so every policy transforms and compiles its own (about 0.8 s, plus about 3 s
    of LLVM where the offline cache has no entry for its tree and shapes). Blocks of individuals
    that need policies of their own (the evaluator's lanes) take `rows` views of one policy
    instead, which share its kernel. Passing the state as ndarray arguments would let every policy
    of one shape share one kernel, but Taichi 1.7 then reloads each array's data pointer after
    every store, which keeps LLVM from vectorizing a row's loads and stores: the Hebbian step ran
    several times slower when tried (2026-12-22).
    """

    # Below this many individuals a parallel loop costs more in thread wake-ups (~10 us a launch
    # on idle cores, far more on busy ones) than it can save.
    PARALLEL_MIN_POPULATION = 1024
    # Blocks of individuals per thread in a parallel loop: threads take blocks as they come, so a
    # thread that was preempted leaves the remaining blocks to the other.
    BLOCKS_PER_THREAD = 4

    def __init__(self, population: int, dtype: str, threads):
        _runtime.init()
        self.population = check_positive_int("population", population)
        self.dtype_name = dtype_name(dtype)
        self.np_dtype = DTYPES[self.dtype_name]
        self.ti_dtype = TI_DTYPES[self.dtype_name]
        self.threads, self.adaptive_threads = self._resolve_threads(threads)
        self._builder = None
        self._tree = None
        self._start = 0  # the first of the fields' rows this policy steps (see `rows`)
        self._owner = None  # the policy whose fields a `rows` view shares
        self._views: list = []  # weak references to this policy's views

    def _begin_fields(self):
        """Start the field tree; call only once every argument is validated, because an unfinished
        tree left behind by a constructor that raised breaks every later kernel launch."""
        self._builder = ti.FieldsBuilder()
        self._row = 1
        self._nonfinite = self._field(ti.i32, (self.population,))

    # Kernels loop over `count` individuals, passed at launch rather than compiled in: with a
    # constant trip count of 1 LLVM emits other code for a lone individual, whose actions then
    # differ from the same individual's in a larger population by an ulp (and chaos amplifies it).
    # For the same reason the clamp that gives LLVM the index range (`individual`) uses a bound
    # set by the largest per-individual row of any field, not by the population.
    @property
    def _index_limit(self) -> int:
        return (2**31 - 1) // self._row - 1

    def _resolve_threads(self, threads) -> tuple[int, bool]:
        available = _runtime.threads()
        if threads is None:
            if self.population >= self.PARALLEL_MIN_POPULATION and available > 1:
                return available, True
            return 1, False
        threads = check_positive_int("threads", threads)
        return min(threads, available), False

    def _loop_config(self, threads: int) -> dict:
        """Static `ti.loop_config` arguments for the loop over individuals.

        A Taichi CPU range-for spreads across threads in blocks (a power of two); its adaptive
        default leaves populations of a few hundred on one core, so the block is set explicitly.
        """
        if threads == 1:
            return dict(serialize=True)
        per_block = max(1, self.population // (threads * self.BLOCKS_PER_THREAD))
        block = 1 << (per_block.bit_length() - 1)
        return dict(parallelize=threads, block_dim=block, block_dim_adaptive=False)

    def _step_launcher(self, build):
        """The launcher of the step kernel; `build(loop_config)` compiles one build of it (a launcher)."""
        if self.threads == 1:
            return build(self._loop_config(1))
        parallel = build(self._loop_config(self.threads))
        if not self.adaptive_threads:
            return parallel
        return AdaptiveLaunch(build(self._loop_config(1)), parallel)

    def _field(self, dtype, shape, per_individual=True):
        """A field in the policy's tree; `per_individual`: its first axis is the population."""
        if per_individual:
            self._row = max(self._row, math.prod(shape[1:]))
        field = ti.field(dtype)
        if len(shape) == 1:
            self._builder.dense(ti.i, shape).place(field)
        elif len(shape) == 2:
            self._builder.dense(ti.ij, shape).place(field)
        else:
            self._builder.dense(ti.ijk, shape).place(field)
        return field

    def _finalize(self):
        self._tree = self._builder.finalize()

    def _launcher(self, kernel, example_args):
        """`FastLaunch` for a step kernel whose arguments are numpy arrays and ints."""
        kinds = ["array" if isinstance(a, np.ndarray) else "int" for a in example_args]
        return FastLaunch(kernel, example_args, kinds)

    def _check_obs(self, obs, width: int) -> np.ndarray:
        # the usual call (the rollout's own buffer) passes as it is, without numpy's dtype tests
        if type(obs) is np.ndarray and obs.dtype == self.np_dtype and obs.flags.c_contiguous:
            if obs.shape == (self.population, width):
                return obs
        obs = np.asarray(obs)
        if obs.shape != (self.population, width):
            raise ValueError(f"obs must have shape ({self.population}, {width}); got {obs.shape}")
        if not np.issubdtype(obs.dtype, np.number):
            raise ValueError(f"obs must hold real numbers (float32 or float64); got dtype {obs.dtype}")
        return np.ascontiguousarray(obs, dtype=self.np_dtype)

    def _check_out(self, out, width: int) -> np.ndarray:
        """`out` of `step`: None (the internal buffer) or a C-contiguous array of the net's dtype."""
        if out is None:
            return self._actions
        if (
            not isinstance(out, np.ndarray)
            or out.shape != (self.population, width)
            or out.dtype != self.np_dtype
            or not out.flags.c_contiguous
        ):
            raise ValueError(
                f"out must be a C-contiguous {self.dtype_name} array of shape ({self.population}, {width})"
            )
        return out

    def parallel_share(self) -> float:
        """Fraction of the steps so far that ran the parallel loop (0 or 1 unless `adaptive_threads`)."""
        if isinstance(self._step, AdaptiveLaunch):
            serial, parallel = self._step.calls
            return parallel / (serial + parallel) if serial + parallel else 0.0
        return 1.0 if self.threads > 1 else 0.0

    def nonfinite(self) -> np.ndarray:
        """(P,) bool: individuals whose actions or weights became NaN/inf since the last reset.

        Their weights are frozen from then on; the engine ranks them last.
        """
        return self._read_rows(self._nonfinite, np.int32).astype(bool)

    # -- rows ---------------------------------------------------------------------------------
    def rows(self, start: int, stop: int):
        """Individuals [start, stop) as a policy of their own, with this one's fields and kernels.

        The view has the full API (its population is stop - start, its genomes, weights, episode
        time and non-finite flags its own rows') and shares the compiled step kernel: views of one
        policy cost no compilation, where a policy of their size would compile its own kernel.
        Views of disjoint rows may be stepped from different threads. Closing the policy closes its
        views; a view's `close` only stops that view. Only for a policy with threads=1.
        """
        if self._owner is not None:
            raise ValueError("rows: take rows of the policy itself, not of a view")
        if self._tree is None:
            raise ValueError("rows: this policy was closed")
        if self.threads != 1:
            raise ValueError(f"rows: only a policy with threads=1 has row views; this one has threads={self.threads}")
        if not (isinstance(start, (int, np.integer)) and isinstance(stop, (int, np.integer))):
            raise ValueError(f"rows: start and stop must be ints; got {start!r}, {stop!r}")
        if not 0 <= start < stop <= self.population:
            raise ValueError(f"rows: need 0 <= start < stop <= {self.population}; got start={start}, stop={stop}")
        view = copy.copy(self)
        view._owner, view._tree, view._views = self, None, []
        view._start, view.population = int(start), int(stop - start)
        view._actions = np.zeros((view.population, self._actions.shape[1]), self.np_dtype)
        launch = self._step
        view._step = FastLaunch(launch._kernel, launch._example, launch._kinds)
        view._begin_rows()
        self._views = [ref for ref in self._views if ref() is not None] + [weakref.ref(view)]
        return view

    def _begin_rows(self) -> None:
        """A new view's own per-episode state (a subclass's episode time, say)."""

    def _write_rows(self, field, array: np.ndarray) -> None:
        """This policy's rows of `field` from `array` (population, ...)."""
        array = np.ascontiguousarray(array, _FIELD_DTYPES[field.dtype])
        _ROWS[array.ndim](field, array, self._start, True)

    def _read_rows(self, field, dtype) -> np.ndarray:
        """This policy's rows of `field`, a new (population, ...) array."""
        out = np.empty((self.population, *field.shape[1:]), dtype)
        _ROWS[out.ndim](field, out, self._start, False)
        return out

    def _fill_rows(self, field, value, dtype) -> None:
        self._write_rows(field, np.full((self.population, *field.shape[1:]), value, dtype))

    def close(self) -> None:
        if self._owner is not None:  # a view: stop it; the fields are its owner's
            self._step = _closed
            return
        for ref in self._views:
            view = ref()
            if view is not None:
                view._step = _closed
        self._views = []
        if self._tree is not None:
            self._tree.destroy()
            self._tree = None
            self._step = _closed

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
