"""Population-batched Hebbian MLP: forward pass, moving-average buffers and ABCD updates in one kernel."""

import numpy as np
import taichi as ti

from ._common import (
    NORMALIZATIONS,
    RULES,
    as_batch,
    as_mask,
    check_choice,
    check_init_range,
    check_positive_int,
    check_sizes,
    hebbian_genome_size,
    initial_weights,
    split_layers,
)
from ._taichi_base import TaichiPolicy, emit_actions, individual, is_nonfinite, load_observation, vector_tanh


class HebbianMLP(TaichiPolicy):
    """P bias-free tanh MLPs whose weights follow an evolved local rule during the episode.

    Forward pass per layer k: ``x_k = tanh(W_k x_{k-1})``; ``x_0`` is the observation and the last
    layer's output is the action.

    Every `step` pushes each layer's input and output into a ring buffer of length ``window`` (M).
    When ``t % update_every == 0`` (t counts steps from 0, so the first update follows the first
    forward pass) each layer is updated with ``pre``/``post`` = the mean over the filled slots only
    (``min(t + 1, M)`` samples, no zero padding)::

        dW = eta * (A * post[:, None] * pre[None, :] + B * pre[None, :] + C * post[:, None] + D)

    then, by ``normalization``:

    ========  ==========================================================
    "max"     ``W += dW; W /= max|W|`` over the layer (unchanged if that max is 0)
    "none"    ``W += dW`` (a plain HNN, unbounded)
    "clip"    ``W += clip(dW, -clip, clip)``
    "oja"     ``W += dW - eta * post[:, None]**2 * W``
    ========  ==========================================================

    The actions `step` returns are those computed before that step's update.

    Genome layout (``genome_size`` columns per individual): for each layer in order, its
    coefficient matrices, each ``(out, in)`` row-major: A, B, C, D, eta for rule ``"eta_abcd"``
    (5 per weight), A, B, C, D for rule ``"abcd"`` (4 per weight, constant ``eta``). So for sizes
    (17, 16, 6): columns 0..271 are A of layer 0, 272..543 its B, ..., 1360..1455 A of layer 1, ...

    Individuals whose actions or weights turn NaN/inf (plain HNNs can overflow) are flagged in
    `nonfinite()` and their weights frozen; the others are unaffected.
    """

    #: genome_size of a net of these sizes (and rule), without building one
    count_parameters = staticmethod(hebbian_genome_size)

    def __init__(
        self,
        sizes=(17, 16, 6),
        population=1,
        window=1,
        update_every=1,
        normalization="max",
        clip=5.0,
        rule="eta_abcd",
        eta=0.05,
        dtype="float32",
        threads=None,
        init_range=0.1,
    ):
        super().__init__(population, dtype, threads)
        self.init_range = check_init_range(init_range)
        self.sizes = check_sizes(sizes)
        self.window = check_positive_int("window", window)
        self.update_every = update_every
        self.normalization = check_choice("normalization", normalization, NORMALIZATIONS)
        self.rule = check_choice("rule", rule, RULES)
        if not np.isfinite(clip) or clip <= 0:
            raise ValueError(f"clip must be a positive finite number; got {clip!r}")
        self.clip = float(clip)
        self.eta = float(eta)
        self.layer_shapes = [(o, i) for i, o in zip(self.sizes[:-1], self.sizes[1:])]
        self.num_coefficients = 5 if self.rule == "eta_abcd" else 4
        self.num_weights = sum(o * i for o, i in self.layer_shapes)
        self.genome_size = hebbian_genome_size(self.sizes, self.rule)
        self.num_units = sum(self.sizes)

        # Static per-layer layout: (inputs, outputs, first input unit, first output unit, first weight).
        layout, unit, weight = [], 0, 0
        for n_in, n_out in zip(self.sizes[:-1], self.sizes[1:]):
            layout.append((n_in, n_out, unit, unit + n_in, weight))
            unit += n_in
            weight += n_in * n_out
        self._layout = tuple(layout)

        self._begin_fields()
        P, real = self.population, self.ti_dtype
        # Internally each layer's weights and coefficients are stored input-major, (in, out), so
        # that the inner loops run over the outputs with independent accumulators (they vectorize).
        self._W = self._field(real, (P, self.num_weights))
        self._coef = self._field(real, (P, self.num_coefficients, self.num_weights))
        self._act = self._field(real, (P, self.num_units))
        self._history = self._field(real, (P, self.window, self.num_units))
        self._mean = self._field(real, (P, self.num_units))
        self._plastic = self._field(ti.i32, (P,))
        # clip and the constant eta live in a field: a Python float in a kernel is an f32 literal.
        self._constants = self._field(real, (2,), per_individual=False)
        self._finalize()
        self._constants.from_numpy(np.array([self.clip, self.eta], self.np_dtype))
        self._actions = np.zeros((P, self.sizes[-1]), self.np_dtype)
        self._plastic.fill(1)
        self._step = self._step_launcher(self._build_step_kernel)
        self.t = 0
        self._drawn_w0 = (None, None)  # (seeds, flat W0) of the last reset that drew them
        self.reset()

    # -- public API ---------------------------------------------------------------------------
    def set_genomes(self, genomes) -> None:
        """Load (P, genome_size) coefficients; the current weights and buffers are left as they are."""
        g = as_batch("genomes", genomes, (self.population, self.genome_size), self.np_dtype)
        planes, start = [], 0
        for o, i in self.layer_shapes:
            size = self.num_coefficients * o * i
            block = g[:, start : start + size].reshape(self.population, self.num_coefficients, o, i)
            planes.append(block.transpose(0, 1, 3, 2).reshape(self.population, self.num_coefficients, i * o))
            start += size
        self._write_rows(self._coef, np.ascontiguousarray(np.concatenate(planes, axis=2)))

    def reset(self, weights=None, seed=0) -> None:
        """Start an episode: W0 ~ U(-init_range, init_range) (or the given list of (P, out, in)), buffers
        emptied, t = 0.

        seed: an int, or one int per individual (see `kernels._common.initial_weights`).
        """
        seeds = np.asarray(seed) if weights is None else None
        last_seeds, last_flat = self._drawn_w0
        if seeds is not None and last_seeds is not None and np.array_equal(seeds, last_seeds):
            flat = last_flat  # the same seeds draw the same W0 (fixed per population slot: every generation)
        else:
            if weights is None:
                weights = initial_weights(self.layer_shapes, self.population, seed, self.init_range)
            if len(weights) != len(self.layer_shapes):
                raise ValueError(f"weights must be a list of {len(self.layer_shapes)} arrays; got {len(weights)}")
            flat = np.ascontiguousarray(
                np.concatenate(
                    [
                        as_batch(f"weights[{k}]", w, (self.population, o, i), self.np_dtype)
                        .transpose(0, 2, 1)
                        .reshape(self.population, -1)
                        for k, (w, (o, i)) in enumerate(zip(weights, self.layer_shapes))
                    ],
                    axis=1,
                )
            )
            self._drawn_w0 = (None, None) if seeds is None else (seeds.copy(), flat)
        self._write_rows(self._W, flat)
        self._fill_rows(self._nonfinite, 0, np.int32)
        self.t = 0

    @property
    def update_every(self) -> int:
        """Steps between Hebbian updates (tau); may be changed between steps, e.g. mid-episode."""
        return self._update_every

    @update_every.setter
    def update_every(self, value) -> None:
        self._update_every = check_positive_int("update_every", value)

    def step(self, obs, out=None) -> np.ndarray:
        """One forward pass for every individual, then the Hebbian update if ``t % update_every == 0``.

        obs: (P, sizes[0]). Returns (P, sizes[-1]) actions: `out` if given (float array of that
        shape and the net's dtype), else an internal buffer overwritten by the next call.
        """
        obs = self._check_obs(obs, self.sizes[0])
        out = self._check_out(out, self.sizes[-1])
        slot = self.t % self.window
        filled = min(self.t + 1, self.window)
        do_update = int(self.t % self._update_every == 0)
        self._step(obs, out, self.population, self._start, slot, filled, do_update, key=do_update)
        self.t += 1
        return out

    def weights(self) -> list[np.ndarray]:
        """Current weights, one (P, out, in) array per layer (copies)."""
        flat = self._read_rows(self._W, self.np_dtype)
        return [
            np.ascontiguousarray(w.transpose(0, 2, 1))
            for w in split_layers(flat, [(i, o) for o, i in self.layer_shapes])
        ]

    def set_plastic(self, mask) -> None:
        """(P,) bool: False freezes that individual's weights (forward passes and buffers go on)."""
        self._write_rows(self._plastic, as_mask("mask", mask, self.population).astype(np.int32))

    def _begin_rows(self) -> None:
        self.t = 0
        self._drawn_w0 = (None, None)

    # -- kernel ---------------------------------------------------------------------------------
    # How the loops are written decides the speed (about 3x), not the result:
    # - LLVM cannot prove that two fields do not alias (they share one buffer), so a store between
    #   two loads keeps them apart and scalar. Each row of weights is therefore read whole (weights
    #   and every coefficient), computed, then written whole, which lets the SLP vectorizer turn
    #   the unrolled outputs into vector loads, arithmetic and stores (the update was all scalar).
    # - The forward sums build up in `act`, not in registers: with register sums LLVM vectorizes
    #   the loop over inputs instead, with strided loads and a horizontal reduction per output.
    # - tanh is `vector_tanh` (a libm exp call per unit cannot be vectorized).
    # - `individual(index, limit)` gives LLVM the index range it needs to see a row's elements as
    #   adjacent; without it the parallel build (whose loop bounds come at run time) stayed
    #   scalar and rounded differently from the serial one.
    # - Loops over inputs stay dynamic: statically unrolling them makes Taichi's own compiler
    #   passes (quadratic in the statement count) take tens of seconds for a 17-16-6 net.
    def _build_step_kernel(self, loop_config):
        """The step kernel for one loop configuration, as a `FastLaunch`.

        Compile-time constants and fields are closed over, so a launch passes only the two arrays
        and four scalars (a data-oriented method would re-inspect `self` on every call)."""
        real, double = self.ti_dtype, self.dtype_name == "float64"
        n_obs, n_units, window, limit = self.sizes[0], self.num_units, self.window, self._index_limit
        layout, last = self._layout, self._layout[-1]
        normalization, constants = self.normalization, self._constants
        has_eta = self.num_coefficients == 5
        W, coef, act, history, mean = self._W, self._coef, self._act, self._history, self._mean
        plastic, nonfinite = self._plastic, self._nonfinite
        activity = mean if window > 1 else act  # pre/post of the update: window means or the step's

        @ti.func
        def update_layer(p, k: ti.template()):
            n_in, n_out, first_in, first_out, first_w = ti.static(layout[k])
            post = ti.Vector.zero(real, n_out)
            for i in ti.static(range(n_out)):
                post[i] = activity[p, first_out + i]
            peak = ti.Vector.zero(real, n_out)
            bad = ti.Vector.zero(ti.i32, n_out)
            for j in range(n_in):
                pre = activity[p, first_in + j]
                row = first_w + j * n_out
                w = ti.Vector.zero(real, n_out)
                a = ti.Vector.zero(real, n_out)
                b = ti.Vector.zero(real, n_out)
                c = ti.Vector.zero(real, n_out)
                d = ti.Vector.zero(real, n_out)
                eta = ti.Vector.zero(real, n_out)
                for i in ti.static(range(n_out)):
                    w[i] = W[p, row + i]
                    a[i] = coef[p, 0, row + i]
                    b[i] = coef[p, 1, row + i]
                    c[i] = coef[p, 2, row + i]
                    d[i] = coef[p, 3, row + i]
                    if ti.static(has_eta):
                        eta[i] = coef[p, 4, row + i]
                    else:
                        eta[i] = constants[1]
                for i in ti.static(range(n_out)):
                    dw = eta[i] * (a[i] * post[i] * pre + b[i] * pre + c[i] * post[i] + d[i])
                    if ti.static(normalization == "clip"):
                        w[i] += ti.math.clamp(dw, -constants[0], constants[0])
                    elif ti.static(normalization == "oja" and has_eta):
                        w[i] += dw - eta[i] * post[i] * post[i] * w[i]
                    elif ti.static(normalization == "oja"):
                        # eta factored out by hand: with one eta for every weight, fast-math
                        # factored it out in one build of the kernel and not in the other, so
                        # the serial and the parallel loop rounded differently
                        w[i] += eta[i] * (
                            a[i] * post[i] * pre + b[i] * pre + c[i] * post[i] + d[i] - post[i] * post[i] * w[i]
                        )
                    else:
                        w[i] += dw
                for i in ti.static(range(n_out)):
                    W[p, row + i] = w[i]
                for i in ti.static(range(n_out)):
                    peak[i] = ti.max(peak[i], ti.abs(w[i]))
                    bad[i] |= ti.cast(is_nonfinite(w[i], double), ti.i32)
            layer_bad = 0
            for i in ti.static(range(n_out)):
                layer_bad |= bad[i]
            if ti.static(normalization == "max"):
                layer_peak = peak.max()
                if layer_peak > 0 and layer_bad == 0:
                    scale = ti.cast(1.0, real) / layer_peak
                    for w_index in range(first_w, first_w + n_in * n_out):
                        W[p, w_index] *= scale
            return layer_bad

        @ti.kernel
        def step_kernel(
            obs: ti.types.ndarray(ndim=2),
            out: ti.types.ndarray(ndim=2),
            count: ti.i32,
            start: ti.i32,
            slot: ti.i32,
            filled: ti.i32,
            do_update: ti.i32,
        ):
            ti.loop_config(**loop_config)
            for index in range(count):
                p = individual(start + index, limit)
                load_observation(p, index, obs, act, n_obs)
                for k in ti.static(range(len(layout))):
                    n_in, n_out, first_in, first_out, first_w = ti.static(layout[k])
                    # The sums build up in `act` (memory), not in registers: register sums would let
                    # LLVM vectorize the loop over inputs instead, with strided loads and reductions.
                    for i in ti.static(range(n_out)):
                        act[p, first_out + i] = 0.0
                    for j in range(n_in):
                        x = act[p, first_in + j]
                        total = ti.Vector.zero(real, n_out)
                        for i in ti.static(range(n_out)):
                            total[i] = act[p, first_out + i] + W[p, first_w + j * n_out + i] * x
                        for i in ti.static(range(n_out)):
                            act[p, first_out + i] = total[i]
                    y = ti.Vector.zero(real, n_out)
                    for i in ti.static(range(n_out)):
                        y[i] = vector_tanh(act[p, first_out + i], double)
                    for i in ti.static(range(n_out)):
                        act[p, first_out + i] = y[i]
                bad = emit_actions(p, index, act, last[3], last[1], out, nonfinite, double)

                if ti.static(window > 1):
                    for u in range(n_units):
                        history[p, slot, u] = act[p, u]

                if do_update != 0 and plastic[p] != 0 and bad == 0:
                    if ti.static(window > 1):
                        for u in range(n_units):
                            mean[p, u] = history[p, 0, u]
                        for s in range(1, filled):
                            for u in range(n_units):
                                mean[p, u] += history[p, s, u]
                        inv_filled = ti.cast(1.0, real) / ti.cast(filled, real)
                        for u in range(n_units):
                            mean[p, u] *= inv_filled
                    for k in ti.static(range(len(layout))):
                        bad |= update_layer(p, k)
                nonfinite[p] = bad

        example = (np.zeros((self.population, n_obs), self.np_dtype), self._actions, self.population, 0, 0, 1, 1)
        return self._launcher(step_kernel, example)
