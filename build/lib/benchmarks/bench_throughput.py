"""Env-steps/s of the engine against physics alone and against the peers' ways of evaluating.

    python benchmarks/bench_throughput.py [--task HalfCheetah-v5] [--populations 128,512,2048,8192]
                                          [--threads 1,2] [--steps 100] [--slow-steps 20] [--repeats 3]
                                          [--slow-max-population 512] [--force-slow] [--json FILE]

The same as `python run.py bench` (the measuring code is `benchmarks.throughput`; see its docstring
for what (a), (a*), (b), (c) and (d) are and how they are timed).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from engine.cli.bench import bench_throughput  # noqa: E402

if __name__ == "__main__":
    bench_throughput()
