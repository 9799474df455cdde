"""The static sizing's GPs solved in a forked child, cvxpy imported there (issue 17).

Every cold :func:`codesign.optimize.solve` begins with :func:`codesign.sizing.size`, a few
geometric programs in cvxpy, whose import (1.4 s of CPU) and first compilations cost more than
building the NLP that follows; neither needs the other.  :func:`start` forks a *sizing child*
once per command, right after the task is loaded: it imports cvxpy at once, then answers the
command's :func:`~codesign.sizing.size` and :func:`~codesign.sizing.relax_static` calls, sent
pickled over a pipe, with the very code the parent would run, so the answers are the same to the
bit (the child asked in the same order as the parent would have computed them, its compiled GPs of
:mod:`codesign.gp_cache` see the same history).  The solve sends its request before it builds
its NLP and reads the answer after (:func:`later`), so the import and the GP run beside the build;
a catalog asks its variants' GPs in one request each (:func:`later_each`), before the continuous
task's NLP, so the child solves them back to back while the command solves;
the command's process never imports cvxpy.  (The command's own CPU is 0.4–1.4 s less; the child's,
0.5–0.9 s, runs on the other core; a solve then waits 0–0.6 s for its first answer.)

A process forked from the command's for its own share of the work (the report's early child,
:func:`codesign.review_fork.early`) asks through a connection of its own, handed to the child
(:func:`channel`) and adopted after the fork (:func:`adopt`): the command's pipe stays the command's.
While the solve waits for its first answer, it does the work :func:`codesign.parallel.meanwhile`
left for that moment (the report's front solver) rather than nothing.

Where nothing is forked, it is all computed here, as before: off Linux, with ``CODESIGN_FORK=0``,
with no core free by the load average (:func:`codesign.pareto_ends.worth_forking`, the rule of
the command's other children), in a process already running threads, or from a thread other than
the main one.  A child that raises, dies, or does not answer within :data:`WAIT` seconds never
fails the command: that answer is computed here instead (so a real :class:`~codesign.sizing.SizingError`
is raised here, as before), and after a death or a hang every later one too.  The child ignores
Ctrl-C (the parent takes it and ends the child on its way out, :func:`stop`), dies with the parent
(:func:`codesign.pareto_ends.die_with_parent`) and ends when its pipe closes.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import threading
import traceback

__all__ = ["WAIT", "SizingServer", "active", "adopt", "channel", "later", "later_each", "start", "stop"]

#: Seconds the command waits for one answer (a GP takes milliseconds; the child's first answer
#: comes after its import of cvxpy) before it ends the child and computes here.
WAIT = 120.0


_SERVER: SizingServer | None = None
_FAILED = object()  # the child gave no answer: compute here
_CHANNEL = "__channel__"  # a request that hands the child a helper's connection (channel())
_HERE = threading.local()  # .on: this thread is computing a fallback here (the hook steps aside)


def _serve(conn, theirs, parent: int) -> None:
    """The child's whole life: import cvxpy, then answer ``(n, name, args, kwargs)`` requests in
    order with ``(n, "ok", answer)`` or ``(n, "error", traceback)`` until the command's pipe closes.

    A request named :data:`_CHANNEL` hands over (by ``SCM_RIGHTS``, :func:`channel`) the end of a
    further connection, a forked helper's: its requests are answered on it, the command's own first
    when both wait.  A helper's connection that ends or breaks is dropped; the command's ends the child.
    """
    global _SERVER
    from multiprocessing.connection import wait

    from .pareto_ends import die_with_parent

    die_with_parent(parent)
    theirs.close()  # the parent's end, inherited: its closing must reach this process as the pipe's end
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends this process
    gc.freeze()  # the objects it inherits are never scanned here: their pages stay shared with the parent's
    _SERVER = None
    from . import sizing

    sizing._REMOTE = None  # the child computes: the inherited hook would send its calls to itself
    # The import, while the parent builds (and the first request is on its way); without cvxpy
    # every request answers with its ImportError, and the parent computes (and raises) it itself.
    with contextlib.suppress(Exception):
        sizing._cvxpy()
    conns = [conn]  # the command's, then the helpers' (handed over by _CHANNEL requests)
    while True:
        ready = wait(conns)
        c = conn if conn in ready else ready[0]
        try:
            n, name, args, kwargs = c.recv()
            if name == _CHANNEL:
                conns.append(_received(c))
                continue
        except (EOFError, OSError):  # the command is over, or a helper went away (or broke its channel)
            if c is conn:
                return
            conns.remove(c)
            c.close()
            continue
        try:
            reply = (n, "ok", getattr(sizing, name)(*args, **kwargs))
        except BaseException:  # noqa: BLE001 - the parent computes this one itself (and raises what it raises)
            reply = (n, "error", traceback.format_exc())
        try:
            c.send(reply)
        except OSError:  # the asking process went away
            if c is conn:
                return
            conns.remove(c)
            c.close()
        except Exception:  # noqa: BLE001 - an answer that does not pickle: computed there
            c.send((n, "error", traceback.format_exc()))


def _received(conn):
    """The connection whose end follows on ``conn`` (``SCM_RIGHTS``, sent by :func:`channel`)."""
    from multiprocessing.connection import Connection
    from multiprocessing.reduction import recv_handle

    return Connection(recv_handle(conn))


class SizingServer:
    """The forked child and its pipe (see the module docstring); requests numbered, answered in order."""

    def __init__(self):
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe()
        for stream in (sys.stdout, sys.stderr):  # the child inherits their buffers: empty them first
            try:
                stream.flush()
            except (OSError, ValueError, AttributeError):
                pass
        self._proc = ctx.Process(target=_serve, args=(child_end, self._conn, os.getpid()), name="codesign-sizing", daemon=True)
        self._proc.start()
        child_end.close()
        self._next, self.owner = 0, os.getpid()
        self._answers: dict[int, tuple] = {}

    @property
    def alive(self) -> bool:
        """Whether the child may still answer (not ended, not found dead)."""
        return self._proc is not None

    def send(self, name: str, args: tuple, kwargs: dict) -> int | None:
        """Ask for ``sizing.<name>(*args, **kwargs)``: the request's number, or None (not sent)."""
        if not self.alive:
            return None
        n, self._next = self._next, self._next + 1
        try:
            self._conn.send((n, name, args, kwargs))  # pickled whole before a byte is written
        except (OSError, EOFError):  # the child is gone
            self.close()
            return None
        except Exception:  # noqa: BLE001 - arguments that do not pickle: this one is computed here
            return None
        return n

    def ready(self, n: int) -> bool:
        """Whether the answer to request ``n`` (the oldest one out) is here, or on its way in the pipe."""
        try:
            return n in self._answers or not self.alive or self._conn.poll(0)
        except (EOFError, OSError):
            return True  # answer() finds out

    def answer(self, n: int | None):
        """The answer to request ``n``, or ``_FAILED`` (the child raised, died or hung)."""
        if n is None:
            return _FAILED
        try:
            while n not in self._answers:
                if not self.alive or not self._conn.poll(WAIT):
                    self.close()
                    return _FAILED
                m, kind, payload = self._conn.recv()
                self._answers[m] = (kind, payload)
        except (EOFError, OSError):  # died (killed, out of memory) without a word
            self.close()
            return _FAILED
        except BaseException:  # Ctrl-C half-way through a message: the pipe is no longer in step
            self.close()
            raise
        kind, payload = self._answers.pop(n)
        return payload if kind == "ok" else _FAILED

    def close(self) -> None:
        """End the child at once and reap it: it holds nothing to finish (no file, no answer owed
        that this process would not compute itself), and after Ctrl-C it may be inside a GP."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            self._conn.close()
            if proc.is_alive():
                proc.terminate()
            proc.join(5.0)
        except (OSError, ValueError, AssertionError):  # pragma: no cover - already reaped
            pass


class _Channel(SizingServer):
    """A forked helper's own connection to the command's sizing child (:func:`adopt`): requests
    numbered and answered in order, as the command's; closing it ends nothing but the connection."""

    def __init__(self, conn):
        self._conn, self._proc = conn, "channel"  # not this process's child: never joined nor ended here
        self._next, self.owner = 0, os.getpid()
        self._answers = {}

    def close(self) -> None:
        if self._proc is not None:
            self._proc = None
            with contextlib.suppress(OSError):
                self._conn.close()


def channel():
    """A connection of its own to the command's sizing child, for a process about to be forked
    (:func:`codesign.review_fork.early`'s child, whose ideal-model solve asks a GP): the child then
    adopts it (:func:`adopt`) and this process closes its copy right after the fork, so that only
    the helper holds that end (should the helper be killed half-way through a request, the sizing
    child sees the connection end and drops it; the command's own pipe is untouched).

    None where no sizing child serves this process, or the hand-over fails (the helper then
    computes its GPs itself, as before).  The GPs' answers do not depend on the order in which the
    child is asked (:mod:`codesign.gp_cache`), so the helper's are those it would compute.
    """
    server = _usable()
    if server is None or isinstance(server, _Channel):
        return None
    from multiprocessing import Pipe
    from multiprocessing.reduction import send_handle

    ours, theirs = Pipe()
    try:
        server._conn.send((None, _CHANNEL, (), {}))
        send_handle(server._conn, theirs.fileno(), server._proc.pid)
    except (OSError, EOFError):  # the child is gone
        ours.close()
        server.close()
        return None
    finally:
        theirs.close()  # the sizing child has its own copy now
    return ours


def adopt(conn) -> None:
    """In a process just forked from the command's: ask the GPs through ``conn`` (:func:`channel`),
    not the command's pipe (which is the command's alone); None: compute them here."""
    global _SERVER
    _SERVER = _Channel(conn) if conn is not None else None


def _usable() -> SizingServer | None:
    server = _SERVER
    if server is None or not server.alive or getattr(_HERE, "on", False):
        return None
    if os.getpid() != server.owner:  # a process forked from the command's (a multi-start's child): not its pipe
        return None
    if threading.current_thread() is not threading.main_thread():  # one pipe, one caller
        return None
    return server


def _here(name: str, args: tuple, kwargs: dict):
    """``sizing.<name>(*args, **kwargs)`` computed in this process."""
    from . import sizing

    _HERE.on = True
    try:
        return getattr(sizing, name)(*args, **kwargs)
    finally:
        _HERE.on = False


def _remote(name: str, args: tuple, kwargs: dict):
    """:data:`codesign.sizing._REMOTE`: the child's answer, or ``sizing.LOCAL`` to compute here."""
    from . import sizing

    server = _usable()
    if server is None:
        return sizing.LOCAL
    got = server.answer(server.send(name, args, kwargs))
    return sizing.LOCAL if got is _FAILED else got


def later(problem, **kwargs):
    """``size(problem, **kwargs)`` asked now, read by calling what is returned.

    With a child, the request goes out at once and the caller does other work (the NLP's build)
    while the child answers; without one, the call computes it here, then.
    """
    return _ask("size", (problem,), kwargs)


def later_each(problems, **kwargs):
    """``[size(p, **kwargs) for p in problems]`` asked now as one request, read by calling what is
    returned (as :func:`later`).  One message each way however many: the child answers them back to
    back while this process works, and no pipe fills with requests the child has not read."""
    return _ask("size_each", (tuple(problems),), kwargs)


def _ask(name: str, args: tuple, kwargs: dict):
    server = _usable()
    n = server.send(name, args, kwargs) if server is not None else None

    def read():
        if n is not None:
            from .parallel import run_meanwhile

            run_meanwhile(until=lambda: server.ready(n))  # work the command does later anyway, while the child answers
        got = server.answer(n) if n is not None else _FAILED
        return _here(name, args, kwargs) if got is _FAILED else got

    return read


def start(fork: bool | None = None) -> bool:
    """Fork the command's sizing child, where a child may pay off (``fork`` None:
    :func:`codesign.pareto_ends.worth_forking`); whether one serves now.  Once per command:
    a second call keeps the first child."""
    global _SERVER
    from . import sizing
    from .pareto_ends import worth_forking

    if _SERVER is not None and _SERVER.alive:
        return True
    if not (worth_forking() if fork is None else fork) or threading.active_count() > 1:
        return False  # a lock held by another thread would stay held in the child
    try:
        _SERVER = SizingServer()
    except OSError:  # no fork to be had (out of processes): computed here
        _SERVER = None
        return False
    sizing._REMOTE = _remote
    return True


def active() -> bool:
    """Whether a sizing child answers this command's GPs."""
    return _usable() is not None


def stop() -> None:
    """End the sizing child, if any: the command is over (or interrupted); later calls compute here."""
    global _SERVER
    server, _SERVER = _SERVER, None
    sizing = sys.modules.get(__package__ + ".sizing")
    if sizing is not None:
        sizing._REMOTE = None
    if server is not None:
        server.close()
