"""Ctrl-C that always stops a run.

CasADi's Python binding checks for Ctrl-C inside IPOPT by calling
``PyErr_CheckSignals`` from its ``InterruptHandler``; when that finds the
signal, CasADi throws its own ``KeyboardInterruptException`` in C++, which
IPOPT turns into a return status (``User_Requested_Stop`` from the iteration
callback, ``NonIpopt_Exception_Thrown`` from a function evaluation) and the
Python ``KeyboardInterrupt`` is lost on the way back.  With
``error_on_fail=False`` the solve then simply returns, and the driver goes on
as if one start had failed.  The command line therefore installs a SIGINT
handler that also sets a flag, and every solver call checks it
(:func:`check`), so the interrupt is raised again where CasADi dropped it.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

__all__ = ["install", "watch", "requested", "check", "reset"]

_requested = False


class _QuietCasadi:
    """sys.stderr without CasADi's warning lines (``CasADi - … WARNING("KeyboardInterruptException")``,
    written in pieces): after Ctrl-C the command says "interrupted" once, in its own words."""

    def __init__(self, stream):
        self._stream = stream
        self._line = ""

    def write(self, text):
        self._line += text
        *lines, self._line = self._line.split("\n")
        for line in lines:
            if not line.startswith("CasADi - "):
                self._stream.write(line + "\n")
        return len(text)

    def flush(self):
        if self._line and not self._line.startswith("CasADi"):
            self._stream.write(self._line)
            self._line = ""
        self._stream.flush()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _handler(signum, frame):
    global _requested
    _requested = True
    if not isinstance(sys.stderr, _QuietCasadi) and sys.stderr is not None:
        sys.stderr = _QuietCasadi(sys.stderr)
    raise KeyboardInterrupt


def install() -> None:
    """Route SIGINT through the flag (main thread only; elsewhere a no-op)."""
    reset()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _handler)


@contextlib.contextmanager
def watch():
    """Around one solver call: SIGINT sets the flag even when the command line did not
    :func:`install` it (Python's default handler in place; any other handler is left alone)."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    signal.signal(signal.SIGINT, _handler)
    try:
        yield
    except KeyboardInterrupt:
        # The handler's own raise surfaced in Python code inside the call (not through CasADi's
        # return status): it is raised now, so the flag must not raise it once more at the next
        # solver call of this process (a library user's next solve, a test's next step).
        reset()
        raise
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def reset() -> None:
    """Forget an earlier interrupt."""
    global _requested
    _requested = False


def requested() -> bool:
    """True once SIGINT arrived through :func:`install`'s handler."""
    return _requested


def check(status: str | None = None) -> None:
    """Raise KeyboardInterrupt if an interrupt came (and forget it: it is raised once), or
    ``status`` is IPOPT's ``User_Requested_Stop`` (this package sets no iteration callback, so
    only Ctrl-C stops IPOPT that way)."""
    global _requested
    if _requested or status == "User_Requested_Stop":
        _requested = False
        raise KeyboardInterrupt
