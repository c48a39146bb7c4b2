"""A private Ray instance that only this command can reach, and that dies with it.

Ray's head (GCS, raylet, workers, dashboard agent) binds every interface even when told to
advertise 127.0.0.1, and its agents outlive a driver killed with SIGKILL. On Linux the command line
therefore runs a `--backend ray` command without `--ray-address` inside its own namespaces:

- a network namespace holding only the loopback interface, so nothing Ray opens is reachable from
  outside this command (not even from other processes on the machine);
- a PID namespace whose first process is the command itself: when it exits or is killed, the
  kernel kills every process left in the namespace (raylet, GCS, workers, agents);
- an unprivileged user namespace (`unshare --user --map-root-user`), so no root is needed; files
  are written as the calling user.

`run_isolated` is the outer half: it starts ``unshare ... python ARGV`` with ISOLATED_ENV set,
forwards SIGINT/SIGTERM/SIGHUP to the command (unshare itself ignores them), and dies together with
it (PR_SET_PDEATHSIG on unshare, which passes SIGKILL on to the command with --kill-child).
`enter` is the inner half, called first thing by the re-executed command.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys

ISOLATED_ENV = "HAN_RAY_ISOLATED"
"""Set to 1 in the environment of a command running inside the private namespaces."""

_UNSHARE_FLAGS = ("--user", "--map-root-user", "--net", "--pid", "--fork", "--mount-proc", "--kill-child")
_FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_PR_SET_PDEATHSIG = 1
_SIOCGIFFLAGS, _SIOCSIFFLAGS, _IFF_UP = 0x8913, 0x8914, 0x1


def is_isolated() -> bool:
    """True inside the namespaces that `run_isolated` made."""
    return os.environ.get(ISOLATED_ENV) == "1"


def unavailable() -> str | None:
    """Why this machine cannot isolate a private Ray instance, or None when it can."""
    if not sys.platform.startswith("linux"):
        return f"network namespaces need Linux (this is {sys.platform})"
    unshare = shutil.which("unshare")
    if unshare is None:
        return "util-linux's unshare is not installed"
    try:
        done = subprocess.run(
            [unshare, *_UNSHARE_FLAGS, "true"], capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"unshare failed: {error}"
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or [f"exit code {done.returncode}"]
        return f"unprivileged user namespaces are not available ({lines[-1]})"
    return None


def _die_with_parent() -> None:  # runs in the child between fork and exec
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as handle:
            return [int(p) for p in handle.read().split()]
    except (OSError, ValueError):
        return []


def run_isolated(argv: list[str]) -> int:
    """Run ``python argv`` in the private namespaces; the command's exit code (128 + N if killed by N)."""
    command = [shutil.which("unshare") or "unshare", *_UNSHARE_FLAGS, sys.executable, *argv]
    environment = {**os.environ, ISOLATED_ENV: "1"}
    # its own session: a terminal's Ctrl-C reaches only this process, which passes it on once
    process = subprocess.Popen(command, env=environment, preexec_fn=_die_with_parent, start_new_session=True)

    def forward(signum, _frame):
        for pid in _children(process.pid) or [process.pid]:
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass

    previous = {s: signal.signal(s, forward) for s in _FORWARDED}
    try:
        while True:
            try:
                code = process.wait()
                break
            except InterruptedError:  # pragma: no cover - wait() retries on EINTR itself
                continue
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 128 - code if code < 0 else code


def enter() -> None:
    """Inside the namespaces: bring the loopback interface up, and make SIGTERM/SIGHUP end the
    command (the first process of a PID namespace ignores signals it has no handler for)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        request = struct.pack("16sH14x", b"lo", 0)
        flags = struct.unpack("16sH14x", fcntl.ioctl(sock.fileno(), _SIOCGIFFLAGS, request))[1]
        fcntl.ioctl(sock.fileno(), _SIOCSIFFLAGS, struct.pack("16sH14x", b"lo", flags | _IFF_UP))
    for signum, code in ((signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGHUP, 128 + signal.SIGHUP)):
        if signal.getsignal(signum) in (signal.SIG_DFL, None):
            signal.signal(signum, lambda *_args, _code=code: sys.exit(_code))


def interfaces() -> list[str]:
    """The network interfaces this process sees (only 'lo' inside the namespaces)."""
    return sorted(name for _index, name in socket.if_nameindex())


@contextlib.contextmanager
def quiet_native_stderr():
    """Inside the namespaces, silence file descriptor 2 for the duration (Ray's C++ core warns on
    every start that, with no route out, it found no external IP; its errors still reach Python as
    exceptions). Elsewhere a no-op."""
    if not is_isolated():
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
