"""SIGINT/SIGTERM during a run: finish the current chunk of steps, keep what was computed, say so.

Inside :func:`guard` the first SIGINT or SIGTERM only sets a flag; the step loops (fixed-step and
reference) test :func:`requested` between chunks and end the run with ``status = "interrupted"``, so the
partial trajectory is written like any other stop. A second signal raises KeyboardInterrupt at once.
Outside a guard (the Python API by default) nothing changes: Ctrl-C raises KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["guard", "requested", "clear"]

_state = {"signal": None}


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
