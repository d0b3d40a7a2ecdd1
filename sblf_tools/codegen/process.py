"""Running the C compiler so that it never outlives the Python process that started it.

Each command runs in a process group of its own (``start_new_session``), so that the whole compiler
(the ``cc`` driver and the ``cc1``/``as``/``ld`` it starts) is one unit to kill, and a Ctrl-C in the
terminal reaches Python only (which then kills the group and re-raises).

Dying with the parent. Linux's ``prctl(PR_SET_PDEATHSIG, sig)`` signals a process when its parent
dies, even by SIGKILL, but it covers the direct child only: a SIGKILLed gcc driver leaves ``cc1``
compiling on as an orphan (measured: gcc 12). So on Linux the direct child is a three-line
``/bin/sh`` supervisor that leads the group, runs the compiler in the background, and on the
parent-death signal (SIGTERM) kills its whole group with SIGKILL. Elsewhere (no prctl) the compiler
runs directly; the group is still killed on any exception in Python, but a SIGKILL of Python can
orphan it there.

While waiting, SIGTERM to Python (default action: die at once, no clean-up) is turned into
``SystemExit(143)``: the compiler groups are killed, the half-built cache directory is removed by
the cache's own clean-up, and the process exits with the conventional status 128 + 15.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import shlex
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Callable, Iterator

from ..util import interrupt

__all__ = ["run_parallel", "SUPERVISOR"]

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_POLL_S = 0.1  # how often the wait for the compiler looks for a lost signal

# The supervisor: "$@" is the compiler command. `wait` returns as soon as the trapped SIGTERM arrives
# (POSIX), the trap then kills the group (the compiler, its children, the shell itself).
SUPERVISOR = 'trap "kill -s KILL 0" TERM; "$@" & wait $!'


def _load_libc() -> tuple[Callable, Callable] | None:
    """libc's prctl and signal, resolved in the parent (loading a library in a forked child is not safe)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        prctl, c_signal = libc.prctl, libc.signal
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    c_signal.argtypes = [ctypes.c_int, ctypes.c_void_p]
    c_signal.restype = ctypes.c_void_p
    return prctl, c_signal


_LIBC = _load_libc()


def _die_with(parent: int) -> Callable[[], None]:
    """preexec_fn: ask for SIGTERM when ``parent`` dies; if it already died (before prctl took
    effect, a race prctl cannot see), exit at once.

    The child was forked with SIGINT/SIGTERM held (:func:`~sblf_tools.util.interrupt.deferred`) and still has the
    parent's Python handler for SIGTERM, which only records a signal: a parent death between prctl and exec
    would be swallowed and the compiler orphaned. So SIGTERM gets its default action first (libc's signal,
    which asks nothing of the interpreter), then prctl, then the mask is restored: a SIGTERM held meanwhile
    kills the child there.
    """
    prctl, c_signal = _LIBC

    def preexec() -> None:
        c_signal(signal.SIGTERM, None)  # SIG_DFL
        prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        interrupt.restore_in_child()
        if os.getppid() != parent:
            os._exit(1)

    return preexec


def _spawn(cmd: list[str], cwd: Path) -> subprocess.Popen:
    argv, preexec = list(cmd), None
    if _LIBC is not None and os.path.exists("/bin/sh"):
        argv = ["/bin/sh", "-c", SUPERVISOR, "sblf-cc", *cmd]
        preexec = _die_with(os.getpid())
    return subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=preexec)


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group of ``proc`` (its pid: it leads a session of its own) and reap it."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(Exception):
        proc.wait(timeout=10)


class _Terminated(SystemExit):
    """SIGTERM while the compiler ran (exit status 128 + SIGTERM once it has propagated)."""


def _raise_terminated(signum, frame) -> None:
    raise _Terminated(128 + signum)


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into an exception for the duration, if it still has its default action and we
    are the main thread (only it may set handlers); an application's own handler is left alone."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _communicate(proc: subprocess.Popen) -> tuple[str, str]:
    """``proc.communicate()``, looking every ``_POLL_S`` for a signal whose exception was lost."""
    while True:
        interrupt.check()
        try:
            return proc.communicate(timeout=_POLL_S)
        except subprocess.TimeoutExpired:
            continue


def run_parallel(cmds: list[list[str]], cwd: Path, tail_lines: int) -> list[str]:
    """Run the commands concurrently (2 cores: the library and the program compile side by side).

    Returns one failure report per failed command (command, exit code, last ``tail_lines`` lines of
    its output); empty if all succeeded. On any exception while waiting (KeyboardInterrupt, the
    SIGTERM of :func:`_sigterm_raises`, ...) every compiler group is killed before it propagates.
    """
    procs: list[tuple[list[str], subprocess.Popen]] = []
    failures = []
    with _sigterm_raises(), interrupt.watched():
        try:
            for cmd in cmds:
                interrupt.check()
                with interrupt.deferred():  # a Ctrl-C during the fork is acted on once the child is in procs
                    procs.append((cmd, _spawn(cmd, cwd)))
            for cmd, proc in procs:
                out, err = _communicate(proc)
                if proc.returncode != 0:
                    tail = "\n".join((out + err).strip().splitlines()[-tail_lines:])
                    failures.append(f"$ {shlex.join(cmd)}\n(exit {proc.returncode})\n{tail}")
        finally:
            for _, proc in procs:
                if proc.poll() is None:  # only unreaped leaders: a reaped one's pid may name a new group
                    _kill_group(proc)
    return failures
