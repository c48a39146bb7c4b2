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
        "(b)'s simulations",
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
        )
    lines.append(
        "where (b)'s CPU goes (one untimed evaluation, each lane thread's CPU time, us per env-step): "
        "physics | rest of Pool.step (obs, reward, flags) | policy kernel | per-rollout setup (resets, "
        "genomes, W0) | rest of the engine"
    )
    for row in report["rows"]:
        if row["threads"] != row["engine_cpu_split_threads"]:
            continue
        split = row["engine_cpu_split"]
        physics = split["physics"]
        parts = ("pool_obs_reward", "kernel", "setup", "engine_rest")
        lines.append(
            f"{row['P']:>6} {row['threads']:>3}  {physics:.2f} | "
            + " | ".join(f"{split[k]:.2f} ({_share(split[k], physics)})" for k in parts)
            + f"; all but physics {_share(sum(split[k] for k in parts), physics)} of physics"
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
