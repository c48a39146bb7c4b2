"""Population-batched GRU policies: recurrence instead of plasticity, the paper's GRU baseline."""

import numpy as np
import taichi as ti

from ._common import as_batch, check_positive_int, gru_genome_size
from ._taichi_base import TaichiPolicy, fast_tanh, individual, is_nonfinite


class GRUPolicy(TaichiPolicy):
    """P GRU cells with a tanh read-out::

        r = sigmoid(Wx_r x + Wh_r h + b_r)
        z = sigmoid(Wx_z x + Wh_z h + b_z)
        n = tanh(Wx_n x + b_n + r * (Wh_n h))
        h = (1 - z) * n + z * h          # h = 0 at reset
        a = tanh(W_o h + b_o)

    Genome layout (row-major blocks, in order): Wx (3H, obs_dim) with rows [r; z; n],
    Wh (3H, H) likewise, b (3H), W_o (act_dim, H), b_o (act_dim); genome_size =
    3H*obs_dim + 3H*H + 3H + act_dim*H + act_dim. Hidden sizes 12 (Swimmer), 14 (Hopper) and
    17 (HalfCheetah, Walker2d) give the paper's counts 782, 1137 and 1893.
    """

    #: genome_size of a cell of sizes (obs_dim, hidden, act_dim), without building one
    count_parameters = staticmethod(gru_genome_size)

    def __init__(self, obs_dim, hidden, act_dim, population=1, dtype="float32", threads=None):
        super().__init__(population, dtype, threads)
        self.obs_dim = check_positive_int("obs_dim", obs_dim)
        self.hidden = check_positive_int("hidden", hidden)
        self.act_dim = check_positive_int("act_dim", act_dim)
        H, n, m = self.hidden, self.obs_dim, self.act_dim
        self.sizes = (n, H, m)
        self.genome_size = gru_genome_size(self.sizes)
        self._begin_fields()
        self._params = self._field(self.ti_dtype, (self.population, self.genome_size))
        self._h = self._field(self.ti_dtype, (self.population, H))
        self._gates = self._field(self.ti_dtype, (self.population, 3 * H))
        self._finalize()
        self._actions = np.zeros((self.population, m), self.np_dtype)
        self._step = self._step_launcher(self._build_step_kernel)
        self.reset()

    def set_genomes(self, genomes) -> None:
        self._write_rows(self._params, as_batch("genomes", genomes, (self.population, self.genome_size), self.np_dtype))

    def reset(self, weights=None, seed=0) -> None:
        self._fill_rows(self._h, 0, self.np_dtype)
        self._fill_rows(self._nonfinite, 0, np.int32)

    def hidden_state(self) -> np.ndarray:
        return self._read_rows(self._h, self.np_dtype)

    def step(self, obs, out=None) -> np.ndarray:
        obs = self._check_obs(obs, self.obs_dim)
        out = self._check_out(out, self._actions.shape[1])
        self._step(obs, out, self.population, self._start)
        return out

    def _build_step_kernel(self, loop_config):
        real, double = self.ti_dtype, self.dtype_name == "float64"
        H, n, m, limit = self.hidden, self.obs_dim, self.act_dim, self._index_limit
        wx, wh, b = 0, 3 * H * n, 3 * H * n + 3 * H * H
        wo = b + 3 * H
        bo = wo + m * H
        params, h, gates, nonfinite = self._params, self._h, self._gates, self._nonfinite

        @ti.kernel
        def step_kernel(obs: ti.types.ndarray(ndim=2), out: ti.types.ndarray(ndim=2), count: ti.i32, start: ti.i32):
            ti.loop_config(**loop_config)
            for index in range(count):
                p = individual(start + index, limit)
                for g in range(3 * H):
                    from_input = params[p, b + g]
                    for j in range(n):
                        from_input += params[p, wx + g * n + j] * obs[index, j]
                    from_hidden = ti.cast(0.0, real)
                    for j in range(H):
                        from_hidden += params[p, wh + g * H + j] * h[p, j]
                    if g < 2 * H:
                        gates[p, g] = 1.0 / (1.0 + ti.exp(-(from_input + from_hidden)))
                    else:
                        gates[p, g] = from_input  # n needs r * (Wh_n h): keep both parts
                        gates[p, g - 2 * H] = gates[p, g - 2 * H] * from_hidden  # r * Wh_n h
                for i in range(H):
                    candidate = fast_tanh(gates[p, 2 * H + i] + gates[p, i])
                    z = gates[p, H + i]
                    h[p, i] = (1.0 - z) * candidate + z * h[p, i]
                bad = nonfinite[p]
                for i in range(m):
                    total = params[p, bo + i]
                    for j in range(H):
                        total += params[p, wo + i * H + j] * h[p, j]
                    a = fast_tanh(total)
                    out[index, i] = a
                    bad |= ti.cast(is_nonfinite(a, double), ti.i32)
                nonfinite[p] = bad

        example = (np.zeros((self.population, self.sizes[0]), self.np_dtype), self._actions, self.population, 0)
        return self._launcher(step_kernel, example)
