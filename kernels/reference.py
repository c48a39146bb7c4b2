"""Batched numpy implementations of every policy in `kernels`, written for clarity.

They are the float64 ground truth the Taichi kernels are tested against, and (in float32) the
"same math batched in numpy" baseline of the benchmarks. Semantics and genome layouts are those
documented on the Taichi classes in `kernels.hebbian`, `kernels.static` and `kernels.gru`.
"""

from __future__ import annotations

import numpy as np

from ._common import (
    DTYPES,
    NORMALIZATIONS,
    RULES,
    as_batch,
    as_mask,
    check_choice,
    check_init_range,
    check_positive_int,
    check_sizes,
    dtype_name,
    gru_genome_size,
    hebbian_genome_size,
    initial_weights,
    static_genome_size,
)


class ReferenceHebbianMLP:
    """numpy twin of `kernels.HebbianMLP` (same constructor, genome layout and step semantics)."""

    def __init__(
        self,
        sizes,
        population,
        window=1,
        update_every=1,
        normalization="max",
        clip=5.0,
        rule="eta_abcd",
        eta=0.05,
        dtype="float64",
        init_range=0.1,
    ):
        self.sizes = check_sizes(sizes)
        self.init_range = check_init_range(init_range)
        self.population = check_positive_int("population", population)
        self.window = check_positive_int("window", window)
        self.update_every = check_positive_int("update_every", update_every)
        self.normalization = check_choice("normalization", normalization, NORMALIZATIONS)
        self.rule = check_choice("rule", rule, RULES)
        self.dtype = DTYPES[dtype_name(dtype)]
        self.clip = float(clip)
        self.eta = float(eta)
        self.layer_shapes = [(o, i) for i, o in zip(self.sizes[:-1], self.sizes[1:])]
        self.num_coefficients = 5 if self.rule == "eta_abcd" else 4
        self.genome_size = hebbian_genome_size(self.sizes, self.rule)
        P = self.population
        self.coefficients = [np.zeros((self.num_coefficients, P, o, i), self.dtype) for o, i in self.layer_shapes]
        self.plastic = np.ones(P, bool)
        self.nonfinite = np.zeros(P, bool)
        self.reset()

    def set_genomes(self, genomes):
        g = as_batch("genomes", genomes, (self.population, self.genome_size), self.dtype)
        start = 0
        for k, (o, i) in enumerate(self.layer_shapes):
            size = self.num_coefficients * o * i
            block = g[:, start : start + size].reshape(self.population, self.num_coefficients, o, i)
            self.coefficients[k] = np.ascontiguousarray(block.transpose(1, 0, 2, 3))
            start += size

    def reset(self, weights=None, seed=0):
        if weights is None:
            weights = initial_weights(self.layer_shapes, self.population, seed, self.init_range)
        if len(weights) != len(self.layer_shapes):
            raise ValueError(f"weights must be a list of {len(self.layer_shapes)} arrays; got {len(weights)}")
        self.W = [
            as_batch(f"weights[{k}]", w, (self.population, o, i), self.dtype).copy()
            for k, (w, (o, i)) in enumerate(zip(weights, self.layer_shapes))
        ]
        self.history = [[] for _ in self.sizes]  # per unit group: the last `window` activations
        self.t = 0
        self.nonfinite[:] = False

    def set_plastic(self, mask):
        self.plastic = as_mask("mask", mask, self.population).copy()

    def weights(self):
        return [w.copy() for w in self.W]

    def step(self, obs):
        x = as_batch("obs", obs, (self.population, self.sizes[0]), self.dtype)
        activations = [x]
        for W in self.W:
            x = np.tanh(np.einsum("poi,pi->po", W, x))
            activations.append(x)
        for history, a in zip(self.history, activations):
            history.append(a)
            del history[: -self.window]
        self.nonfinite |= ~np.isfinite(x).all(axis=1)
        if self.t % self.update_every == 0:
            self._update()
        self.t += 1
        return x

    def _update(self):
        means = [np.mean(history, axis=0) for history in self.history]
        active = self.plastic & ~self.nonfinite
        for k, W in enumerate(self.W):
            pre, post = means[k][:, None, :], means[k + 1][:, :, None]
            if self.rule == "eta_abcd":
                A, B, C, D, eta = self.coefficients[k]
            else:
                A, B, C, D = self.coefficients[k]
                eta = self.eta
            dW = eta * (A * post * pre + B * pre + C * post + D)
            if self.normalization == "clip":
                new = W + np.clip(dW, -self.clip, self.clip)
            elif self.normalization == "oja":
                new = W + dW - eta * post**2 * W
            else:
                new = W + dW
            if self.normalization == "max":
                peak = np.abs(new).max(axis=(1, 2))
                scale = np.where(peak > 0, peak, 1.0)[:, None, None]
                new = new / scale
            self.W[k] = np.where(active[:, None, None], new, W).astype(self.dtype)
        finite = np.ones(self.population, bool)
        for W in self.W:
            finite &= np.isfinite(W).all(axis=(1, 2))
        self.nonfinite |= ~finite


class ReferenceStaticMLP:
    """numpy twin of `kernels.StaticMLP`."""

    def __init__(self, sizes, population, bias=False, dtype="float64"):
        self.sizes = check_sizes(sizes)
        self.population = check_positive_int("population", population)
        self.bias = bool(bias)
        self.dtype = DTYPES[dtype_name(dtype)]
        self.layer_shapes = [(o, i) for i, o in zip(self.sizes[:-1], self.sizes[1:])]
        self.genome_size = static_genome_size(self.sizes, self.bias)
        self.nonfinite = np.zeros(self.population, bool)
        self.set_genomes(np.zeros((self.population, self.genome_size)))

    def set_genomes(self, genomes):
        g = as_batch("genomes", genomes, (self.population, self.genome_size), self.dtype)
        self.W, self.b, start = [], [], 0
        for o, i in self.layer_shapes:
            self.W.append(g[:, start : start + o * i].reshape(-1, o, i))
            start += o * i
            if self.bias:
                self.b.append(g[:, start : start + o])
                start += o
            else:
                self.b.append(np.zeros((self.population, o), self.dtype))

    def reset(self, weights=None, seed=0):
        self.nonfinite[:] = False

    def step(self, obs):
        x = as_batch("obs", obs, (self.population, self.sizes[0]), self.dtype)
        for W, b in zip(self.W, self.b):
            x = np.tanh(np.einsum("poi,pi->po", W, x) + b)
        self.nonfinite |= ~np.isfinite(x).all(axis=1)
        return x


class ReferenceGRUPolicy:
    """numpy twin of `kernels.GRUPolicy`."""

    def __init__(self, obs_dim, hidden, act_dim, population, dtype="float64"):
        self.obs_dim = check_positive_int("obs_dim", obs_dim)
        self.hidden = check_positive_int("hidden", hidden)
        self.act_dim = check_positive_int("act_dim", act_dim)
        self.population = check_positive_int("population", population)
        self.dtype = DTYPES[dtype_name(dtype)]
        H, n, m = self.hidden, self.obs_dim, self.act_dim
        self.genome_size = gru_genome_size((n, H, m))
        self.nonfinite = np.zeros(self.population, bool)
        self.set_genomes(np.zeros((self.population, self.genome_size)))
        self.reset()

    def set_genomes(self, genomes):
        g = as_batch("genomes", genomes, (self.population, self.genome_size), self.dtype)
        H, n, m, P = self.hidden, self.obs_dim, self.act_dim, self.population
        parts, start = [], 0
        for shape in ((3 * H, n), (3 * H, H), (3 * H,), (m, H), (m,)):
            size = int(np.prod(shape))
            parts.append(g[:, start : start + size].reshape(P, *shape))
            start += size
        self.Wx, self.Wh, self.b, self.Wo, self.bo = parts

    def reset(self, weights=None, seed=0):
        self.h = np.zeros((self.population, self.hidden), self.dtype)
        self.nonfinite[:] = False

    def step(self, obs):
        x = as_batch("obs", obs, (self.population, self.obs_dim), self.dtype)
        H = self.hidden
        gx = np.einsum("pgi,pi->pg", self.Wx, x) + self.b
        gh = np.einsum("pgi,pi->pg", self.Wh, self.h)
        r = 1.0 / (1.0 + np.exp(-(gx[:, :H] + gh[:, :H])))
        z = 1.0 / (1.0 + np.exp(-(gx[:, H : 2 * H] + gh[:, H : 2 * H])))
        n = np.tanh(gx[:, 2 * H :] + r * gh[:, 2 * H :])
        self.h = ((1.0 - z) * n + z * self.h).astype(self.dtype)
        a = np.tanh(np.einsum("poi,pi->po", self.Wo, self.h) + self.bo)
        self.nonfinite |= ~np.isfinite(a).all(axis=1)
        return a
