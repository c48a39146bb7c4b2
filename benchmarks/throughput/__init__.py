"""`python run.py bench`: env-steps/s of the engine against physics alone and against the peers' ways.

For each population size P, in one process, interleaved and repeated (medians; each ratio is the
median over rounds of the ratio within a round, the engine run next to its physics floors, since a
shared machine's speed drifts between rounds far more than between neighbouring runs):

(a) physics   the same simulations (the task's env pools, their raw backend: chunks of a few
              dozen simulations, one single-threaded pool each, that T threads take from a queue)
              stepped with i.i.d. random actions, nothing else.
(a*) same     physics alone on exactly (b)'s simulations: the engine's reset seeds and the actions
              it applied (recorded in one untimed evaluation) written to the controls and stepped,
              nothing else; bit for bit the same trajectories. Smooth policy actions make the
              cheetah run and touch the ground more than i.i.d. noise does (HalfCheetah: twice
              the contacts and constraint rows, ~15 % more physics CPU per step; the report
              prints MuJoCo's counters), so b/a* is the honest "everything but the
              physics" ratio, b/a the one with random actions.
(b) engine    `Evaluator.evaluate` with HAN condition E (window 10, update_every 4, max
              normalization, float32), observation normalization and statistics, rewards and
              termination handling: a generation's rollouts as `run.py evolve` runs them. The whole
              call is timed, genome loading, seeding and resets included.
(c) reference the reference code's way: `gymnasium.make_vec(task, P, vectorization_mode="sync")`
              and the same math batched in numpy (`kernels.reference.ReferenceHebbianMLP`, float32,
              `RunningNorm` for the normalization and statistics). Single-threaded by nature.
(d) older     the older Hebbian codes' way: one `gymnasium.make` env and one numpy network
              (ReferenceHebbianMLP with population 1) per individual, the individuals' episodes run
              one after the other. Single-threaded by nature.

(a), (a*), (c) and (d) time their stepping only (resets excluded), (b) its whole call, so the
ratios lean against the engine. (c) and (d) are slow: they run fewer steps per rollout
(`slow_steps`) and only up to `slow_max_population` unless forced; rates are per env-step, so they
stay comparable. Genomes are U(-1, 1) (the initial distribution) everywhere. Besides wall-clock
rates the report gives the process CPU time per env-step of each way: on a machine that other jobs
load, the rates move with the scheduling, the CPU time much less.

Peak memory: the resident-set peak (VmHWM, see `peak_rss_since_exec_mib`) of a fresh
process that builds the engine's evaluator for P simulations and runs a short evaluation, one
process per P, so each figure is that population's alone; plus the peak of the benchmark process
itself. Start-up: wall time of `python run.py evolve --generations 1 --steps 1`, with the default
config and with the task's condition E config, each run twice, the second with a warm Taichi
cache; it bounds the time to the first generation's rollouts from above (it also includes the
1-step rollout, the checkpoint and the exit).
"""

from .measure import run
from .report import command_line, format_report
from .settings import (
    DEFAULT_POPULATIONS,
    DEFAULT_REPEATS,
    DEFAULT_SLOW_MAX_POPULATION,
    DEFAULT_SLOW_STEPS,
    DEFAULT_STEPS,
    DEFAULT_TASK,
    DEFAULT_THREADS,
    Settings,
)

__all__ = [
    "DEFAULT_POPULATIONS",
    "DEFAULT_REPEATS",
    "DEFAULT_SLOW_MAX_POPULATION",
    "DEFAULT_SLOW_STEPS",
    "DEFAULT_STEPS",
    "DEFAULT_TASK",
    "DEFAULT_THREADS",
    "Settings",
    "command_line",
    "format_report",
    "run",
]
