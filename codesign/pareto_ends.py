"""A front's later ends solved in a forked child while the parent solves the first (issue 17).

The ends of a front (:func:`codesign.pareto._end`, each a screened multi-start and a lexicographic
stage) are a third of ``codesign pareto``'s solving, and end ``k`` depends on the ends before
it only through the state they leave on the NLP: the grids' refinement slots
(:meth:`codesign.nlp.CoDesignNLP.refine`).  :class:`LaterEnds` forks a child that solves ends
1…n−1 from the state the parent has before end 0, exactly as the parent would after end 0
*if end 0 refined no grid*, which is the common case.  The parent then checks that condition
bit for bit: where end 0 refined a grid, the child's answers are dropped and the later ends are
solved in the parent, as before.  Either way every number is the one the sequential code gives.

The child hands back, per end, its design vector (or None: no start solved), and the state its
last solve left (the slots, the duals that warm-start the front's first point, the bound
multipliers and the solve count), which the parent takes over.  A child that fails or dies is
the same as a dropped answer: the parent solves the later ends itself (and raises what they
raise).  The child ignores Ctrl-C; the parent ends it (:meth:`LaterEnds.cancel`) on any way out.

On a two-objective front the child then walks the upper half of the ε-chain down from its end
while the parent walks the lower half up from end 0 (:mod:`codesign.pareto_chain`: each half from
the state both ends leave, so the halves are the ones solved in turn, to the bit).  It hands back
the points' analyses; a child that fails, dies or hangs there is again the same as no child.
"""

from __future__ import annotations

import gc
import os
import pickle
import signal
import sys
import time
import traceback

import numpy as np

__all__ = ["ENV", "LaterEnds", "core_free", "die_with_parent", "fork_setting", "forkable", "worth_forking"]


#: "0": the command forks no child (the front's figure drawn and every end solved in its own process:
#: the one-process route, to compare against); "1": it forks them whatever the load; unset: only with a
#: core free (:func:`worth_forking`).
ENV = "CODESIGN_FORK"


_OFF, _ON = ("0", "false", "no", "off"), ("1", "true", "yes", "on")


def fork_setting() -> str | None:
    """``CODESIGN_FORK`` read: ``"0"`` (never fork), ``"1"`` (fork whatever the load) or None (unset:
    fork where a core is free).  Any other value is refused in one line (:class:`ValueError`)."""
    raw = os.environ.get(ENV)
    if raw is None or not raw.strip():
        return None
    word = raw.strip().lower()
    if word in _OFF:
        return "0"
    if word in _ON:
        return "1"
    raise ValueError(f"{ENV}={raw!r}: expected 0 (one process; also off, no, false) or 1 (fork the children "
                     "whatever the load; also on, yes, true), or leave it unset")


def forkable() -> bool:
    """Whether a child may be forked here: Linux (``fork`` is the platform's own start method),
    unless ``CODESIGN_FORK=0``."""
    return sys.platform.startswith("linux") and fork_setting() != "0"


def die_with_parent(parent: int) -> None:
    """In a forked child: be killed when the parent dies (Linux's ``PR_SET_PDEATHSIG``), so that a
    command ended by SIGKILL, SIGTERM or a closed terminal leaves no child waiting on its pipe; a
    parent already gone before the call ends the child at once."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no prctl: the pipes' ends still end the child in time
        pass
    if os.getppid() != parent:
        os._exit(1)


def core_free(cores: int) -> bool:
    """Whether a core is free for a child by the 1-minute load average: below ``cores`` less a half
    (no load average to read: free)."""
    try:
        return os.getloadavg()[0] < cores - 0.5
    except OSError:
        return True


def worth_forking() -> bool:
    """Whether the command's children may pay off: :func:`forkable`, and a core free by the 1-minute
    load average (below the core count less a half), unless ``CODESIGN_FORK=1`` asks for them anyway.

    A child saves wall time only on a free core; on a saturated machine it costs its fork (about
    5 % more CPU) for nothing.  The files are the same either way (tests/test_pareto_ends.py).
    """
    if not forkable():
        return False
    return fork_setting() == "1" or core_free(os.cpu_count() or 1)


def _state(fs):
    nlp = fs.nlp
    return {"extra": {k: v.copy() for k, v in nlp.extra.items()}, "dual": getattr(fs, "_dual", None),
            "lam_x": getattr(nlp, "last_lam_x", None), "solves": nlp.solves}


def _work(conn, fs, n, solve_end, parent, chain):
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends this process
    gc.freeze()  # the objects it inherits are never scanned here: their pages stay shared with the parent's
    try:
        xs = []
        for k in range(1, n):
            got = solve_end(k)
            xs.append(None if got is None else got[0])
            if got is None:  # the parent raises for it, as the sequential code does
                break
        reply = ("ok", xs, _state(fs))
    except BaseException:  # noqa: BLE001 - any failure: the parent solves the later ends itself
        reply = ("error", traceback.format_exc(), None)
    try:
        conn.send(reply)
    except OSError:  # the parent went away
        return
    if chain and reply[0] == "ok" and len(xs) == 1 and xs[0] is not None:
        _walk_upper(conn, fs, xs[0])


def _walk_upper(conn, fs, x):
    """The child's second task: the upper half of the front's ε-chain, walked down from its end
    (:mod:`codesign.pareto_chain`), once the parent sends that half's grid (None: nothing to walk)."""
    from .parallel_fork import dumps
    from .pareto_chain import walk

    try:
        grid = conn.recv()
    except (EOFError, OSError):  # the parent went away, or walks every point itself
        return
    if grid is None:
        return
    try:
        before = fs.nlp.solves
        data = dumps(("walked", walk(fs, grid, x), fs.nlp.solves - before))  # analyses' read-only mappings too
    except BaseException:  # noqa: BLE001 - any failure: the parent walks the half itself
        data = pickle.dumps(("error", traceback.format_exc(), None))
    try:
        conn.send_bytes(data)
    except OSError:
        pass


class LaterEnds:
    """Ends 1…n−1 of a front solved in a forked child (see the module docstring).

    Parameters
    ----------
    fs : codesign.pareto._FrontSolver
        The front's solver, in the state before end 0.
    n : int
        The number of objectives (ends).
    solve_end : callable
        ``solve_end(k)``: end k as the sequential code solves it, ``(x, analysis)`` or None.
    chain : bool, optional
        Two objectives: the child then waits to walk the upper half of the ε-chain from its end
        (:meth:`walk`, :meth:`walked`; :mod:`codesign.pareto_chain`).
    """

    def __init__(self, fs, n: int, solve_end, chain: bool = False):
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        self._chain = bool(chain) and n == 2
        ours, theirs = ctx.Pipe(duplex=self._chain)
        self._conn = ours
        self._before = {k: v.copy() for k, v in fs.nlp.extra.items()}
        self._solves = fs.nlp.solves
        for stream in (sys.stdout, sys.stderr):  # the child inherits their buffers: empty them first
            try:
                stream.flush()
            except (OSError, ValueError, AttributeError):
                pass
        self._proc = ctx.Process(target=_work, args=(theirs, fs, n, solve_end, os.getpid(), self._chain),
                                 name="codesign-ends", daemon=True)
        self._proc.start()
        theirs.close()
        self._start, self._n = time.perf_counter(), n

    def result(self, fs):
        """The child's design vectors of ends 1…n−1 (None entries: no start solved), its state taken
        over by ``fs``; or None where they are not the sequential answers (end 0 refined a grid) or
        the child failed or is far slower than end 0 was here: then solve them here.  With
        ``chain``, a child that answered waits for :meth:`walk` (or :meth:`cancel`)."""
        keep = False
        try:
            same = all(np.array_equal(fs.nlp.extra[k], v) for k, v in self._before.items())
            if not same:
                return None
            # A child that hangs (never seen; a fork of a threaded process could) must not hang the command.
            if not self._conn.poll(max(30.0, 20.0 * (time.perf_counter() - self._start) * (self._n - 1))):
                return None
            try:
                kind, xs, state = self._conn.recv()
            except (EOFError, OSError):
                return None
            if kind != "ok":
                return None
            nlp = fs.nlp
            nlp.extra = state["extra"]
            fs._dual = state["dual"]
            if state["lam_x"] is not None:
                nlp.last_lam_x = state["lam_x"]
            nlp.solves += state["solves"] - self._solves
            keep = self._chain and len(xs) == 1 and xs[0] is not None
            if not keep:
                self.cancel(wait=True)  # it has answered: let it leave on its own
            return xs
        finally:
            if not keep:
                self.cancel()

    def walk(self, grid) -> bool:
        """Send the child the upper half of the ε-chain to walk from its end; False where it cannot
        be sent (no child waits: then walk it here)."""
        if self._proc is None or not self._chain:
            return False
        try:
            self._conn.send(np.asarray(grid, dtype=float))
        except (OSError, ValueError):
            self.cancel()
            return False
        self._sent = time.perf_counter()
        return True

    def ready(self) -> bool:
        """Whether the child's answer to :meth:`walk` is there to read (or the child has gone)."""
        if self._proc is None:
            return True
        try:
            return self._conn.poll(0)
        except (OSError, ValueError):
            return True

    def walked(self, fs):
        """The analyses of the half sent to :meth:`walk`, in the child's walking order, its solves
        counted on ``fs``; or None where the child failed, died or hangs: then walk it here."""
        try:
            if self._proc is None:
                return None
            # The half takes about as long as the parent's half: far longer is a hang.
            if not self._conn.poll(max(30.0, 20.0 * (time.perf_counter() - self._sent))):
                return None
            try:
                kind, found, solves = pickle.loads(self._conn.recv_bytes())
            except (EOFError, OSError, pickle.UnpicklingError):
                return None
            if kind != "walked":
                return None
            fs.nlp.solves += solves
            self.cancel(wait=True)
            return found
        finally:
            self.cancel()

    def cancel(self, wait: bool = False) -> None:
        """End the child (at once, or ``wait`` a moment for it to leave) and reap it."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            if wait:
                proc.join(5.0)
            if proc.is_alive():
                proc.terminate()
            proc.join(5.0)
        finally:
            self._conn.close()
