"""Where a process's CPU time goes, thread by thread: /proc/self/task/*/stat (Linux).

`process_time()` gives one total for all threads; splitting it by thread shows what runs outside
the engine's lanes (Taichi's worker threads, MuJoCo's, the interpreter's own) and what a lane costs.
Elsewhere the split is unavailable (None) and only the total is reported.
"""

from __future__ import annotations

import os

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def thread_cpu() -> dict[int, float] | None:
    """CPU seconds (user + system) of every live thread of this process, by native thread id."""
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return None
    out = {}
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/stat") as stat:
                text = stat.read()
        except OSError:  # the thread ended meanwhile
            continue
        fields = text[text.rindex(")") + 2 :].split()
        out[int(tid)] = (int(fields[11]) + int(fields[12])) / _TICK  # utime, stime (fields 14, 15)
    return out


def split_by_thread(
    before: dict[int, float] | None, after: dict[int, float] | None, total: float, lanes: set[int]
) -> dict | None:
    """CPU seconds between two snapshots: in the `lanes` threads, in the other threads, and in
    threads that ended between the snapshots (the process total less the live threads'); None
    without /proc. The /proc counters tick at 1/SC_CLK_TCK s: use spans of seconds."""
    if before is None or after is None:
        return None
    lane = other = 0.0
    for tid, seconds in after.items():
        delta = seconds - before.get(tid, 0.0)
        if tid in lanes:
            lane += delta
        else:
            other += delta
    return {"lanes": lane, "outside_lanes": other, "ended_threads": max(0.0, total - lane - other)}
