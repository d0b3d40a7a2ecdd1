"""SIGINT/SIGTERM during a run: finish the current chunk of steps, keep what was computed, say so.

Inside :func:`guard` the first SIGINT or SIGTERM only sets a flag; the step loops (fixed-step and
reference) test :func:`requested` between chunks and end the run with ``status = "interrupted"``, so the
partial trajectory is written like any other stop. A second signal raises KeyboardInterrupt at once.
Outside a guard (the Python API by default) nothing changes: Ctrl-C raises KeyboardInterrupt.

:func:`deferred` holds SIGINT/SIGTERM while the main thread forks. A fork from Python (``subprocess`` with a
``preexec_fn``, ``multiprocessing``, ``ProcessPoolExecutor``) runs the ``os.register_at_fork`` hooks in the
parent (logging's ``_releaseLock`` among them); a KeyboardInterrupt that the default handler raises inside
such a hook is printed as "Exception ignored in ..." and lost, and the program carries on (measured: a
Ctrl-C at a random moment of a build was lost 2 times in 60, the build then waited for the compiler).
Held, the signal is acted on when the block ends, in ordinary code, after the child is tracked.

:func:`watched` and :func:`check` cover the other places where a KeyboardInterrupt is lost: a signal
handled inside a CasADi call comes back as a SystemError (or not at all) that an ``except Exception`` of
the caller may take for an ordinary failure. Inside ``watched()`` every SIGINT/SIGTERM is also recorded,
and ``check()`` raises it at the next safe point. A build (``codegen.build_library``) has nothing to keep,
so there a signal ends the work at once, also inside a :func:`guard`.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["guard", "requested", "clear", "deferred", "restore_in_child", "watched", "check"]

_state = {"signal": None}
_HELD = (signal.SIGINT, signal.SIGTERM)
_held_by_us: set = set()  # the signals deferred() blocked (a forked child reads its copy)
_seen: list = []  # (signal number, exception its handler raised or None) inside watched()


def requested() -> str | None:
    """The name of the signal that asked the running loop to stop (None: carry on)."""
    return _state["signal"]


def clear() -> None:
    _state["signal"] = None


def _handler(signum, frame):  # noqa: ARG001
    if _state["signal"] is not None:
        raise KeyboardInterrupt
    _state["signal"] = signal.Signals(signum).name


@contextlib.contextmanager
def guard():
    """Turn SIGINT/SIGTERM into a stop request for the duration of the block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    clear()
    for s in old:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def deferred():
    """Block SIGINT/SIGTERM in the main thread for the duration of the block; one that arrives meanwhile is
    delivered when it ends. Other threads fork without this hazard (the handler runs in the main thread).

    Children forked inside the block inherit the mask: they call :func:`restore_in_child` first.
    """
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    added = {s for s in _HELD if s not in old}
    _held_by_us.update(added)
    try:
        yield
    finally:
        _held_by_us.difference_update(added)
        signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a held signal's handler runs here


def restore_in_child() -> None:
    """In a child forked inside :func:`deferred`: unblock what it blocked (the mask survives exec)."""
    if _held_by_us and hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _held_by_us)


@contextlib.contextmanager
def watched():
    """Record every SIGINT/SIGTERM that arrives in the block (then run its handler as before), so that
    :func:`check` can act on it even if the handler's exception never surfaced. Main thread only; a signal
    that is ignored or has its default action is left alone."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in _HELD}
    start = len(_seen)

    def recorder(prev):
        def on_signal(signum, frame):
            _seen.append((signum, None))
            try:
                prev(signum, frame)
            except BaseException as exc:
                _seen[-1] = (signum, exc)
                raise

        return on_signal

    for s, h in previous.items():
        if callable(h):
            signal.signal(s, recorder(h))
    try:
        yield
    finally:
        for s, h in previous.items():
            if callable(h):
                signal.signal(s, h)
        del _seen[start:]


def check() -> None:
    """Inside :func:`watched`: raise what the first recorded signal's handler raised (KeyboardInterrupt if it
    raised nothing, as the flag-only handler of :func:`guard` does), if a signal arrived."""
    if _seen:
        exc = _seen[0][1]
        raise exc if exc is not None else KeyboardInterrupt
