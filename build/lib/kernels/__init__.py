"""Population-batched plastic and static neural controllers in Taichi.

Usable on its own as a plasticity backend::

    import kernels
    kernels.init(threads=2)                      # optional: defaults to all cores
    net = kernels.HebbianMLP(sizes=(17, 16, 6), population=512, window=10, update_every=4)
    net.set_genomes(genomes)                     # (512, net.genome_size)
    net.reset(seed=0)
    actions = net.step(obs)                      # (512, 17) -> (512, 6)

Each class has a float64 numpy twin in `kernels.reference` with the same semantics.
"""

from ._runtime import cache_dir, init, is_initialized, threads
from .gru import GRUPolicy
from .hebbian import HebbianMLP
from .static import StaticMLP

__all__ = ["init", "is_initialized", "threads", "cache_dir", "HebbianMLP", "StaticMLP", "GRUPolicy"]
