"""The benchmark's report as text: the tables `python run.py bench` prints."""

from __future__ import annotations

from .settings import CONDITION, Settings


def command_line(settings: Settings) -> str:
    default = Settings()
    parts = ["python run.py bench"]
    if settings.task != default.task:
        parts.append(f"--task {settings.task}")
    for name in ("populations", "threads"):
        value = getattr(settings, name)
        if tuple(value) != tuple(getattr(default, name)):
            parts.append(f"--{name} {','.join(map(str, value))}")
    for name in ("steps", "slow_steps", "repeats", "slow_max_population"):
        if getattr(settings, name) != getattr(default, name):
            parts.append(f"--{name.replace('_', '-')} {getattr(settings, name)}")
    if settings.genomes_from:
        parts.append(f"--genomes-from {settings.genomes_from}")
    for flag, on in (
        ("--force-slow", settings.force_slow),
        ("--no-memory", not settings.memory),
        ("--no-startup", not settings.startup),
    ):
        if on:
            parts.append(flag)
    return " ".join(parts)


def _rate(value) -> str:
    return "-" if value is None else f"{value:,.0f}"


def _share(value, base) -> str:
    return f"{value / base:.1%}" if base else "-"


def _over(value, base) -> str:
    return f"{value / base - 1:+.1%}" if base else "-"


def _cpu(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def _ratio(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def interval_text(interval: dict | None, over: bool = False) -> str:
    """`measure.median_interval`'s interval as "lo-hi" (ratios) or "+lo to +hi %" (over: ratio - 1)."""
    if interval is None:
        return "-"
    if over:
        return f"{100 * (interval['low'] - 1):+.1f} to {100 * (interval['high'] - 1):+.1f} %"
    return f"{interval['low']:.2f}-{interval['high']:.2f}"


def interval_basis(interval: dict) -> str:
    n, k = interval["n"], interval["k"]
    return f"x({k})..x({n + 1 - k}) of {n}, {interval['coverage']:.0%} for independent draws"


def _intervals_line(intervals: dict) -> str:
    rate, cpu = intervals.get("b_over_a_same"), intervals.get("cpu_engine_over_replay")
    if rate is None or cpu is None:
        return ""
    return (
        f"the medians' distribution-free intervals over the rounds ({interval_basis(rate)}): "
        f"b/a* {interval_text(rate)}, CPU (b) over (a*) {interval_text(cpu, over=True)}"
    )


def format_report(report: dict) -> str:
    s = report["settings"]
    lines = [
        f"{s['task']}, HAN condition {CONDITION} (window 10, update_every 4, max-norm, float32), "
        f"env-steps/s, median of {s['repeats']} interleaved repeats (ratios: median of the "
        f"per-round ratios); {report['cpus']} CPUs",
        f"(a) physics alone and (b) engine: {s['steps']}-step rollouts; (c) make_vec + numpy and (d) per-individual "
        f"gymnasium + numpy: {s['slow_steps']}-step rollouts"
        + ("" if s["force_slow"] else f", P <= {s['slow_max_population']} only"),
        "(a) random actions; (a*) the engine's own actions replayed on the same reset states, i.e. exactly "
        "(b)'s simulations; both floors in chunks that the threads take from a queue (no static split)",
        "(b) evaluates "
        + (
            f"the evolved population of {s['genomes_from']} (its latest checkpoint, its observation statistics)"
            if s.get("genomes_from")
            else "U(-1, 1) genomes (the initial distribution)"
        ),
        f"{'P':>6} {'thr':>3} {'(a) physics':>11} {'(a*) same':>10} {'(b) engine':>10} {'(c) ref':>8} "
        f"{'(d) older':>9} {'b/a':>5} {'b/a*':>5} {'b/c':>5} {'b/d':>6} {'us/indiv-step':>13}",
    ]
    for row in report["rows"]:
        lines.append(
            f"{row['P']:>6} {row['threads']:>3} {_rate(row['physics']):>11} "
            f"{_rate(row['physics_same_actions']):>10} {_rate(row['engine']):>10} "
            f"{_rate(row['reference']):>8} {_rate(row['older']):>9} {_ratio(row['b_over_a']):>5} "
            f"{_ratio(row['b_over_a_same']):>5} {_ratio(row['b_over_c']):>5} {_ratio(row['b_over_d']):>6} "
            f"{row['engine_us_per_individual_step']:>13.2f}"
        )
    lines.append("CPU time per env-step (us, process total over all threads; the work, whatever the load):")
    for row in report["rows"]:
        c = row["cpu_us_per_env_step"]
        lines.append(
            f"{row['P']:>6} {row['threads']:>3}  (a) {c['physics']:.2f}  (a*) {c['physics_same_actions']:.2f}  "
            f"(b) {c['engine']:.2f}  (c) {_cpu(c['reference'])}  (d) {_cpu(c['older'])}  "
            f"engine work over its physics: {_over(c['engine'], c['physics_same_actions'])}"
            + (
                ""
                if row.get("cpu_engine_over_replay") is None
                else f" (median of the per-round ratios {_over(row['cpu_engine_over_replay'], 1.0)})"
            )
        )
    for row in report["rows"]:
        interval_line = _intervals_line(row.get("intervals") or {})
        if interval_line:
            lines.append(f"{row['P']:>6} {row['threads']:>3}  {interval_line}")
    lines.append(
        "the process CPU by thread (us per env-step): in the way's own threads (the engine's lanes, the "
        "floors' workers) | in every other thread (Taichi's, MuJoCo's, the interpreter's) | threads that ended"
    )
    for row in report["rows"]:
        for kind, parts in (row.get("cpu_by_thread") or {}).items():
            lines.append(
                f"{row['P']:>6} {row['threads']:>3}  {kind:<12} {parts['lanes']:.2f} | "
                f"{parts['outside_lanes']:.2f} | {parts['ended_threads']:.2f}"
            )
        batch = row.get("batch_path")
        if batch:
            lines.append(
                f"{row['P']:>6} {row['threads']:>3}  the Python-thread path (mj_rnePostConstraint for cfrc_ext): "
                f"(a*) on mujoco.batch instead, the same trajectories, {_rate(batch['rate'])} env-steps/s, "
                f"CPU {batch['cpu_us_per_env_step']:.2f} us: that path costs "
                f"{_over(row['cpu_us_per_env_step']['physics_same_actions'], batch['cpu_us_per_env_step'])} CPU, "
                f"rate x{_ratio(batch['replay_over_batch_rate'])}"
            )
    lines.append(
        "where (b)'s CPU goes (one untimed evaluation, each lane thread's CPU time, us per env-step): "
        "physics (the lanes' and their batches' helper threads') | rest of Pool.step (obs, reward, flags) | "
        "policy kernel | per-rollout setup (resets, genomes, W0) | rest of the engine"
    )
    for row in report["rows"]:
        if row["threads"] != row["engine_cpu_split_threads"]:
            continue
        split = row["engine_cpu_split"]
        physics = split["physics"]
        parts = ("pool_obs_reward", "kernel", "setup", "engine_rest")
        helpers = split.get("physics_helpers", 0.0)
        lines.append(
            f"{row['P']:>6} {row['threads']:>3}  {physics:.2f} (helpers {helpers:.2f}) | "
            + " | ".join(f"{split[k]:.2f} ({_share(split[k], physics)})" for k in parts)
            + f"; all but physics {_share(sum(split[k] for k in parts), physics)} of physics"
        )
        if "gil_held" in split:
            lane_cpu = split["gil_held"] + split["gil_released"]
            limit = lane_cpu / max(split["gil_held"], 1e-12)
            lines.append(
                f"{row['P']:>6} {row['threads']:>3}  GIL held {split['gil_held']:.2f} us of the lanes' "
                f"{lane_cpu:.2f} us per env-step ({_share(split['gil_held'], lane_cpu)}; per lane "
                + ", ".join(f"{g:.1%}" for g in split["gil_share_per_lane"])
                + f"): one process saturates its GIL at ~{limit:.1f} busy lanes; speed-up bound at "
                + ", ".join(f"{cores} cores {min(cores, limit):.1f}" for cores in (4, 8, 16, 32, 64))
                + " (x one lane; more cores need more processes, --processes)"
            )
        loop = row.get("loop_work")
        if loop:
            lines.append(
                f"{row['P']:>6} {row['threads']:>3}  the evolve loop's own work per generation (ask, tell, "
                f"statistics merge, checkpoints with fsync, log): {loop['seconds_first'] * 1e3:.0f} ms at the "
                f"start, {loop['seconds_late'] * 1e3:.0f} ms with a {loop['late_rows']}-row log = "
                f"{loop['share_first']:.1%} / {loop['share_late']:.1%} of a {loop['generation_steps']}-step "
                "generation at (b)'s rate"
            )
    lines.append(
        "why (a*) costs more than (a): MuJoCo's counters after each env-step (one untimed pass each), "
        "random actions -> the engine's actions"
    )
    for row in report["rows"]:
        if row["threads"] != row["engine_cpu_split_threads"] or "physics_counters" not in row:
            continue
        r, e = row["physics_counters"]["random"], row["physics_counters"]["engine"]
        lines.append(
            f"{row['P']:>6}      contacts {r['ncon']:.2f} -> {e['ncon']:.2f}, constraint rows "
            f"{r['nefc']:.1f} -> {e['nefc']:.1f}, solver iterations {r['solver_niter']:.2f} -> "
            f"{e['solver_niter']:.2f}"
        )
    load = report.get("load_average")
    if load:
        lines.append(f"load average (1 min) at start {load['start']:.2f}, at end {load['end']:.2f}")
    if report.get("host_steal") is not None:
        lines.append(
            f"host steal: the hypervisor took {100 * report['host_steal']:.1f} % of the vCPUs' time during the "
            "benchmark (/proc/stat; the CPU times leave it out, the rates pay it)"
        )
    if report["memory"]:
        lines.append(
            "peak memory of the engine, P simulations with their networks, a fresh process each "
            "(VmHWM): " + ", ".join(f"P={m['P']}: {m['peak_rss_mib']:.0f} MiB" for m in report["memory"])
        )
    lines.append(
        f"peak memory of this benchmark process (ru_maxrss; (c) and (d) hold ~1 MiB per gymnasium env): "
        f"{report['process_peak_rss_mib']:.0f} MiB"
    )
    for entry in report["startup"] or []:
        lines.append(
            f"start-up to the end of generation 1 (1 step), `{entry['command']} --generations 1 --steps 1`:"
            f" {entry['first_s']:.1f} s first run, {entry['second_s']:.1f} s second run (warm cache)"
        )
    lines.append(f"command: {report['command']}   ({report['wall_s']:.0f} s)")
    return "\n".join(lines)
