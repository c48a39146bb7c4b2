"""Env-steps/s of N HalfCheetahs: physics alone vs the pool (obs + reward) vs make_vec.

    python benchmarks/bench_envs.py [--num-envs 512] [--threads 1 2] [--steps 200] [--repeats 5]

The measuring code is `benchmarks.env_speed`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.env_speed import main  # noqa: E402

if __name__ == "__main__":
    main()
