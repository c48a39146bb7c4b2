"""us per individual-step of the Taichi HebbianMLP vs the same math batched in numpy.

    python benchmarks/bench_kernels.py [--populations 128,512,2048,8192] [--steps 100] [--repeats 5]
                                       [--threads N] [--json FILE]

The same as `python run.py bench kernels` (the measuring code is `benchmarks.kernel_speed.kernel_rows`):
17-16-6 HalfCheetah net, window 10, update_every 4, max normalization, float32; medians of
interleaved repeats.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from engine.cli.bench import bench_kernels  # noqa: E402

if __name__ == "__main__":
    bench_kernels()
