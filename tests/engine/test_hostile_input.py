"""Hostile input and faults: a run folder never runs code, one process per folder, resume checks
what it finds, every bad value is one line (exit 2), signals stop with the resume command, and the
private Ray instance is reachable only from inside its own namespaces."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from engine import config as cfg
from engine import isolation, runs, sizing
from engine.checkpoint import load_checkpoint
from engine.evolve import RunFolderError, check_runnable, comparable_log, evolve
from tests.helpers import ON_THE_RAY_WORKER, ROOT, run_cli

pytestmark = pytest.mark.slow  # subprocesses and end-to-end runs


def small_config(**options):
    base = {"generations": 3, "repeats": 1, "threads": 1, "strategy": {"population": 8}, "task": {"steps": 30}}
    base.update(options)
    return cfg.resolve(task="Swimmer-v5", condition="E", options=base)


def one_error_line(done: subprocess.CompletedProcess, code: int = 2) -> str:
    """The command failed with `code`, no traceback, and said why on one stderr line."""
    assert done.returncode == code, (done.returncode, done.stdout[-2000:], done.stderr[-2000:])
    assert "Traceback" not in done.stderr + done.stdout, done.stderr[-3000:]
    lines = [line for line in done.stderr.splitlines() if line.lower().startswith("error:")]  # ours or click's
    assert len(lines) == 1, done.stderr
    return lines[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, cfg.EvolveConfig]:
    """A finished 3-generation run to copy and damage."""
    folder = tmp_path_factory.mktemp("finished") / "run"
    config = small_config()
    evolve(config, folder)
    return folder, config


def copy_run(source: Path, target: Path) -> Path:
    subprocess.run(["cp", "-r", str(source), str(target)], check=True)
    (target / runs.LOCK).unlink(missing_ok=True)
    return target


# -- 1. a run folder never executes code -----------------------------------------------------------
def test_reading_or_resuming_a_run_folder_never_imports_the_strategy_it_names(finished, tmp_path):
    run = copy_run(finished[0], tmp_path / "shared-run")
    marker = tmp_path / "payload-ran"
    (tmp_path / "payload.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\nclass Evil: pass\n")
    stored = json.loads((run / "config.json").read_text())
    stored["strategy"]["name"] = "payload:Evil"
    (run / "config.json").write_text(json.dumps(stored))
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}

    done = run_cli("analyze", str(run), "--seconds", "2", env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    refusal = one_error_line(run_cli("evolve", "--out", str(run), "--resume", env=env))
    assert "--strategy payload:Evil" in refusal  # says how to resume it knowingly
    assert not marker.exists()
    assert runs.read_config(run).strategy.name == "payload:Evil"  # read without importing


# -- 2. one process per run folder -----------------------------------------------------------------
def test_a_second_process_is_refused_and_a_killed_owner_leaves_no_stale_lock(finished, tmp_path):
    run = copy_run(finished[0], tmp_path / "run")
    holder = subprocess.Popen(
        [sys.executable, "-c", f"from engine.runs import RunLock; lock = RunLock({str(run)!r}).acquire(); "
         "print('locked', flush=True); import time; time.sleep(600)"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        line = one_error_line(run_cli("evolve", "--out", str(run), "--resume", "--generations", "4"))
        assert "in use by process" in line
        assert len(runs.read_log(run)) == 3  # the refused resume touched nothing
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    done = run_cli("evolve", "--out", str(run), "--resume", "--generations", "4", "--quiet")
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(runs.read_log(run)) == 4


# -- 3. resume checks log, checkpoints and config --------------------------------------------------
def test_resume_repairs_a_cut_log_and_a_lost_best_and_refuses_what_it_cannot_repair(finished, tmp_path):
    source, config = finished
    reference = comparable_log(runs.read_log(source))
    best = load_checkpoint(source / runs.BEST)

    cut = copy_run(source, tmp_path / "cut")
    text = (cut / "log.jsonl").read_text()
    (cut / "log.jsonl").write_text(text[: len(text) - 40])  # the last row cut short, as by a full disk
    (cut / "checkpoints" / "best.npz").unlink()
    notes = []
    evolve(config, cut, resume=True, on_note=notes.append)
    assert comparable_log(runs.read_log(cut)) == reference
    assert any("log" in n for n in notes) and any("best" in n for n in notes), notes
    rebuilt = load_checkpoint(cut / runs.BEST)
    assert np.array_equal(rebuilt[0]["genome"], best[0]["genome"])

    hole = copy_run(source, tmp_path / "hole")
    rows = (hole / "log.jsonl").read_text().splitlines()
    (hole / "log.jsonl").write_text("\n".join([rows[0], rows[2]]) + "\n")
    with pytest.raises(RunFolderError, match="log"):
        evolve(config, hole, resume=True)

    edited = copy_run(source, tmp_path / "edited")
    stored = json.loads((edited / "config.json").read_text())
    stored["seed"] += 1
    (edited / "config.json").write_text(json.dumps(stored))
    log_before = (edited / "log.jsonl").read_bytes()
    with pytest.raises(RunFolderError, match="seed"):
        evolve(runs.read_config(edited), edited, resume=True)
    assert (edited / "log.jsonl").read_bytes() == log_before


@pytest.mark.parametrize("damage", ["garbage", "empty", "pickle"])
def test_a_damaged_checkpoint_is_one_line_and_leaves_the_log_alone(finished, tmp_path, damage):
    run = copy_run(finished[0], tmp_path / "run")
    latest = run / "checkpoints" / "latest.npz"
    latest.write_bytes({"garbage": os.urandom(3000), "empty": b"", "pickle": b"\x80\x04\x95" + os.urandom(200)}[damage])
    log_before = (run / "log.jsonl").read_bytes()
    line = one_error_line(run_cli("evolve", "--out", str(run), "--resume", "--generations", "5"))
    assert "latest" in line and "pickle" not in line.replace("pickled data is never loaded", "")
    assert (run / "log.jsonl").read_bytes() == log_before


def test_resume_with_a_bad_length_writes_nothing(finished, tmp_path):
    run = copy_run(finished[0], tmp_path / "run")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    line = one_error_line(run_cli("evolve", "--out", str(run), "--resume", "--generations", "-5"))
    assert "generations" in line
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


# -- 4. non-finite and absurd numbers --------------------------------------------------------------
HOSTILE = ["nan", "inf", "-inf", "-1", "0", "1e30", "9223372036854775808", "1e400", "abc", "''", "[1, 2]", "true"]


def _setting_keys() -> list[str]:
    from engine import strategies
    from envs.task import task_class

    def flat(data: dict, prefix: str = "") -> list[str]:
        keys = []
        for key, value in data.items():
            if key in ("kwargs", "params"):
                continue
            keys += flat(value, f"{prefix}{key}.") if isinstance(value, dict) else [prefix + key]
        return keys

    keys = flat(cfg.to_dict(small_config()))
    keys += [f"strategy.params.{n}" for n in strategies.hyperparameter_names(strategies.REGISTRY["simple-es"])]
    keys += [f"task.kwargs.{n}" for n in task_class("Swimmer-v5").Config.__dataclass_fields__]
    return keys


def test_every_setting_takes_hostile_values_as_a_config_error_or_a_runnable_config():
    """Fuzz: every --set key x hostile values resolves to a ConfigError (one line) or a config the
    pre-run checks accept or refuse with a ConfigError; nothing else escapes, nothing non-finite passes."""
    keys, outcomes = _setting_keys(), {"refused": 0, "accepted": 0}
    assert len(keys) > 30
    for key in keys:
        for value in HOSTILE:
            try:
                config = cfg.resolve(
                    task="Swimmer-v5",
                    condition="E",
                    options={"generations": 2, "threads": 1, "strategy": {"population": 8}},
                    assignments=[f"{key}={value}"],
                )
                check_runnable(config)
            except cfg.ConfigError as error:
                assert "\n" not in str(error) and str(error), (key, value)
                outcomes["refused"] += 1
                continue
            outcomes["accepted"] += 1
            floats = [v for v in _numbers(cfg.to_dict(config)) if isinstance(v, float)]
            assert all(math.isfinite(v) or key.endswith("_range") for v in floats), (key, value)
    assert outcomes["refused"] > len(keys) * 4 and outcomes["accepted"] > len(keys)  # both happen
    print(f"{len(keys)} keys x {len(HOSTILE)} values: {outcomes}")


def _numbers(data):
    if isinstance(data, dict):
        for value in data.values():
            yield from _numbers(value)
    elif isinstance(data, (list, tuple)):
        for value in data:
            yield from _numbers(value)
    elif isinstance(data, (int, float)) and not isinstance(data, bool):
        yield data


def test_sizes_beyond_the_machine_are_refused_before_anything_is_built(tmp_path):
    config = small_config()
    with pytest.raises(cfg.ConfigError, match="memory|GiB"):
        sizing.check_run(config, check_runnable(config), memory=2**16)
    line = one_error_line(
        run_cli("evolve", "--task", "Swimmer-v5", "--population", "400000000", "--out", str(tmp_path / "a"))
    )
    assert "GiB" in line or "population" in line
    line = one_error_line(
        run_cli("evolve", "--task", "Swimmer-v5", "--threads", "100000", "--out", str(tmp_path / "b"))
    )
    assert "threads" in line
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# -- 5. one line where a traceback was -------------------------------------------------------------
def test_bad_files_paths_and_options_are_one_line_and_leave_no_folder(finished, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    (tmp_path / "latin1.toml").write_bytes(b"# caf\xe9\ngenerations = 2\n")
    swimmer = ["evolve", "--task", "Swimmer-v5"]
    cases = {
        "a config that is not UTF-8": ["evolve", "--config", str(tmp_path / "latin1.toml"), "--out", str(tmp_path)],
        "a config that is a folder": ["evolve", "--config", str(tmp_path), "--out", str(tmp_path / "c2")],
        "a run folder under a file": ["evolve", "--task", "Swimmer-v5", "--out", str(blocker / "run")],
        "a name too long": ["evolve", "--task", "Swimmer-v5", "--out", str(tmp_path / ("n" * 300))],
        "a bad strategy parameter": [*swimmer, "--set", "strategy.params.sigma_init=nan", "--out", str(tmp_path)],
        "a bad task keyword": [*swimmer, "--set", "task.kwargs.ctrl_cost_weight=-inf", "--out", str(tmp_path / "c4")],
        "a non-finite force": ["perturb", str(finished[0]), "--force", "nanN", "--seconds", "1"],
        "a non-finite length": ["analyze", str(finished[0]), "--seconds", "inf"],
        "a bad grid value": ["evolve", "--grid", "--grid-windows", "1,x", "--out", str(tmp_path / "c5")],
    }  # fmt: skip
    for why, args in cases.items():
        line = one_error_line(run_cli(*args))
        assert len(line) < 400, (why, line)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "latin1.toml"]
    done = run_cli(
        "evolve", "--task", "Swimmer-v5", "--out", str(tmp_path / "r"), env={**os.environ, "MUJOCO_GL": "nonsense"}
    )
    assert "MUJOCO_GL" in one_error_line(done)


def test_an_analysis_folder_that_is_a_link_is_not_written_through(finished, tmp_path):
    run = copy_run(finished[0], tmp_path / "run")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (run / "analysis").symlink_to(elsewhere)
    line = one_error_line(run_cli("analyze", str(run), "--seconds", "1"))
    assert "link" in line or "outside" in line
    assert list(elsewhere.iterdir()) == []


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_sigint_and_sigterm_stop_with_one_line_and_the_resume_command(tmp_path, signum, code):
    run = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "run.py", "evolve", "--task", "Swimmer-v5", "--condition", "E", "--population", "8",
         "--repeats", "1", "--steps", "1000", "--generations", "500", "--threads", "1", "--out", str(run)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # a shell's background job (`cmd &` without job control) inherits SIGINT ignored, and Python
        # keeps an ignored SIGINT ignored: the command under test gets Ctrl-C's default, as in a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    # 1000-step generations: the run must not be able to finish (its output fits the pipe's buffer)
    # while a loaded machine keeps this reader from seeing generation 2
    for line in process.stdout:
        if line.startswith("gen    2/"):
            break
    process.send_signal(signum)
    rest, err = process.communicate(timeout=120)
    done = subprocess.CompletedProcess(process.args, process.returncode, f"after {line!r}: {rest[-500:]}", err)
    line = one_error_line(done, code)
    assert f"python run.py evolve --out {run} --resume" in line
    kept = len(runs.read_log(run))
    assert kept >= 2
    done = run_cli("evolve", "--out", str(run), "--resume", "--generations", str(kept + 1), "--quiet")
    assert done.returncode == 0 and len(runs.read_log(run)) == kept + 1


# -- 6. the private Ray instance -------------------------------------------------------------------
def _listening_ports() -> set[tuple[str, int]]:
    """(local address, port) of every listening TCP socket of this network namespace."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] == "0A":  # LISTEN
                address, port = fields[1].split(":")
                found.add((address, int(port, 16)))
    return found


def _ray_processes() -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                command = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if b"raylet" in command or b"gcs_server" in command:
                pids.append(int(entry.name))
    return pids


needs_isolation = pytest.mark.skipif(isolation.unavailable() is not None, reason=f"{isolation.unavailable()}")


@needs_isolation
def test_the_isolated_command_sees_only_loopback_and_keeps_its_exit_code():
    script = "import socket, sys; print(sorted(n for _, n in socket.if_nameindex())); sys.exit(7)"
    outer = f"import sys; from engine import isolation; sys.exit(isolation.run_isolated(['-c', {script!r}]))"
    done = subprocess.run(
        [sys.executable, "-c", outer],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 7 and done.stdout.strip() == "['lo']", (done.stdout, done.stderr)
    assert socket.if_nameindex()  # this process still sees the machine's interfaces


@needs_isolation
@ON_THE_RAY_WORKER
def test_private_ray_opens_no_port_here_and_dies_with_a_killed_driver(tmp_path):
    pytest.importorskip("ray")
    before, ray_before = _listening_ports(), set(_ray_processes())
    process = subprocess.Popen(
        [sys.executable, "run.py", "evolve", "--task", "Swimmer-v5", "--population", "8", "--repeats", "1",
         "--steps", "300", "--generations", "200", "--backend", "ray", "--out", str(tmp_path / "run")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        for line in process.stdout:
            if line.startswith("gen    1/"):
                break
        assert set(_ray_processes()) - ray_before, "Ray is running (inside the namespaces)"
        assert _listening_ports() <= before, "nothing Ray opened listens in this machine's namespace"
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    deadline = time.monotonic() + 30
    while set(_ray_processes()) - ray_before and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not set(_ray_processes()) - ray_before, "no Ray process outlives the killed driver"


# -- the fuzz over every command option ------------------------------------------------------------
OPTION_VALUES = ["nan", "-1", "1e30", "abc"]


def _value_options(command) -> list[str]:
    import click

    names = []
    for param in command.params:
        if isinstance(param, click.Option) and not param.is_flag and param.opts[-1].startswith("--"):
            names.append(param.opts[-1])
    return names


def test_every_command_option_takes_hostile_values_as_exit_2_or_success(finished, tmp_path, monkeypatch):
    """Fuzz: every value option of evolve, analyze, perturb, switch and table x hostile values, run
    in-process: the command succeeds or exits with code 2 and one line, never a traceback."""
    from click.testing import CliRunner

    sys.path.insert(0, str(ROOT))
    import run as front

    cheetah = tmp_path / "cheetah"
    evolve(
        cfg.resolve(
            task="HalfCheetah-v5",
            condition="E",
            options={
                "generations": 1,
                "repeats": 1,
                "threads": 1,
                "strategy": {"population": 4},
                "task": {"steps": 20},
            },
        ),
        cheetah,
    )
    swimmer = copy_run(finished[0], tmp_path / "swimmer")
    monkeypatch.chdir(tmp_path)
    quick = ["--seconds", "0.5", "--threads", "1"]
    bases = {
        "evolve": lambda i: ["--task", "Swimmer-v5", "--population", "8", "--repeats", "1", "--steps", "5",
                             "--generations", "1", "--threads", "1", "--quiet", "--out", f"e{i}"],
        "analyze": lambda i: [str(swimmer), *quick, "--rollouts", "1", "--members", "1", "--init-seeds", "1"],
        "perturb": lambda i: [str(cheetah), *quick],
        "switch": lambda i: [str(cheetah), str(cheetah), "--at", "0.2", *quick],
        "table": lambda i: [str(swimmer), "--out", f"t{i}"],
    }  # fmt: skip
    runner, counts = CliRunner(), {"ok": 0, "refused": 0}
    case = 0
    for name, base in bases.items():
        for option in _value_options(front.cli.commands[name]):
            if option in ("--tensorboard", "--wandb", "--mlflow", "--ray-address", "--workers"):
                continue  # they reach outside (trackers, clusters); their refusals are tested elsewhere
            for value in OPTION_VALUES:
                case += 1
                result = runner.invoke(front.cli, [name, *base(case), option, value], catch_exceptions=True)
                crashed = result.exception is not None and not isinstance(result.exception, SystemExit)
                assert not crashed and "Traceback" not in result.output, (name, option, value, result.output[-3000:])
                assert result.exit_code in (0, 2), (name, option, value, result.exit_code, result.output[-2000:])
                counts["ok" if result.exit_code == 0 else "refused"] += 1
    assert counts["refused"] > counts["ok"] > 0
    print(f"{case} option cases: {counts}")
