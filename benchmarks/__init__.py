"""Every speed benchmark of han, in one package (no timed assertions live in the tests).

    benchmarks/throughput/   `python run.py bench [throughput]`: env-steps/s of the engine against
                             physics alone and against the Gymnasium + numpy ways; `bench evolve`:
                             a real evolve against its own replayed physics, per generation
    benchmarks/kernel_speed  `python run.py bench kernels`: the Taichi Hebbian kernel against the
                             same math batched in numpy
    benchmarks/env_speed     `python benchmarks/bench_envs.py`: the pool and make_vec against raw
                             mujoco.batch stepping
    benchmarks/mujoco_timers `python -m benchmarks.mujoco_timers`: physics with and without
                             MuJoCo's per-stage timers (which `import envs` turns off)
    benchmarks/seed_cost     `python -m benchmarks.seed_cost`: drawing a generation's rollout seeds

The `bench_*.py` files beside them are the same benchmarks as scripts.
"""
