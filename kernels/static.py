"""Population-batched static (non-plastic) tanh MLPs, the directly evolved baselines."""

import numpy as np
import taichi as ti

from ._common import as_batch, check_sizes, static_genome_size
from ._taichi_base import TaichiPolicy, emit_actions, fast_tanh, individual, load_observation


class StaticMLP(TaichiPolicy):
    """P tanh MLPs ``x_k = tanh(W_k x_{k-1} [+ b_k])`` whose genome is the weights themselves.

    Genome layout: for each layer in order, W_k as an ``(out, in)`` row-major matrix, followed by
    b_k ``(out,)`` when ``bias=True``. With 80 hidden units and no bias this matches the HAN's
    parameter count (Swimmer 800, Hopper 1120, HalfCheetah/Walker2d 1840).

    `reset` has nothing to reset but the non-finite flags; it accepts the HebbianMLP arguments so
    that the engine can treat every policy alike.
    """

    #: genome_size of a net of these sizes (and bias), without building one
    count_parameters = staticmethod(static_genome_size)

    def __init__(self, sizes=(17, 80, 6), population=1, bias=False, dtype="float32", threads=None):
        super().__init__(population, dtype, threads)
        self.sizes = check_sizes(sizes)
        self.bias = bool(bias)
        self.layer_shapes = [(o, i) for i, o in zip(self.sizes[:-1], self.sizes[1:])]
        layout, unit, param = [], 0, 0
        for n_in, n_out in zip(self.sizes[:-1], self.sizes[1:]):
            layout.append((n_in, n_out, unit, unit + n_in, param))
            unit += n_in
            param += n_out * n_in + (n_out if self.bias else 0)
        self._layout = tuple(layout)
        self.genome_size = static_genome_size(self.sizes, self.bias)
        self._begin_fields()
        self._params = self._field(self.ti_dtype, (self.population, self.genome_size))
        self._act = self._field(self.ti_dtype, (self.population, sum(self.sizes)))
        self._finalize()
        self._actions = np.zeros((self.population, self.sizes[-1]), self.np_dtype)
        self._step = self._step_launcher(self._build_step_kernel)

    def set_genomes(self, genomes) -> None:
        self._write_rows(self._params, as_batch("genomes", genomes, (self.population, self.genome_size), self.np_dtype))

    def reset(self, weights=None, seed=0) -> None:
        self._fill_rows(self._nonfinite, 0, np.int32)

    def step(self, obs, out=None) -> np.ndarray:
        obs = self._check_obs(obs, self.sizes[0])
        out = self._check_out(out, self._actions.shape[1])
        self._step(obs, out, self.population, self._start)
        return out

    def _build_step_kernel(self, loop_config):
        real, double, bias = self.ti_dtype, self.dtype_name == "float64", self.bias
        n_obs, layout, last, limit = self.sizes[0], self._layout, self._layout[-1], self._index_limit
        params, act, nonfinite = self._params, self._act, self._nonfinite

        @ti.kernel
        def step_kernel(obs: ti.types.ndarray(ndim=2), out: ti.types.ndarray(ndim=2), count: ti.i32, start: ti.i32):
            ti.loop_config(**loop_config)
            for index in range(count):
                p = individual(start + index, limit)
                load_observation(p, index, obs, act, n_obs)
                for k in ti.static(range(len(layout))):
                    n_in, n_out, first_in, first_out, first_param = ti.static(layout[k])
                    for i in range(n_out):
                        total = ti.cast(0.0, real)
                        for j in range(n_in):
                            total += params[p, first_param + i * n_in + j] * act[p, first_in + j]
                        if ti.static(bias):
                            total += params[p, first_param + n_out * n_in + i]
                        act[p, first_out + i] = fast_tanh(total)
                nonfinite[p] = emit_actions(p, index, act, last[3], last[1], out, nonfinite, double)

        example = (np.zeros((self.population, self.sizes[0]), self.np_dtype), self._actions, self.population, 0)
        return self._launcher(step_kernel, example)
