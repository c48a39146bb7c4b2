"""Every speed benchmark of han, in one package (no timed assertions live in the tests).

    benchmarks/throughput/   `python run.py bench [throughput]`: env-steps/s of the engine against
                             physics alone and against the Gymnasium + numpy ways
    benchmarks/kernel_speed  `python run.py bench kernels`: the Taichi Hebbian kernel against the
                             same math batched in numpy
    benchmarks/env_speed     `python benchmarks/bench_envs.py`: the pool and make_vec against raw
                             mujoco.batch stepping

The `bench_*.py` files beside them are the same benchmarks as scripts.
"""
