"""A multi-start's independent IPOPT runs on several cores (issue 17).

:func:`run_all` is ``[nlp.run(*args, **kwargs) for args, kwargs in calls]`` with the runs shared
out: with forked children on Linux (:mod:`codesign.parallel_fork`; threads do not pay off for
IPOPT under CasADi's binding, see there), on threads where fork is not the platform's way and more
than one is asked for.  Either way the runs come back in the order of ``calls`` and what
:meth:`codesign.nlp.CoDesignNLP.run` records (``solves``, ``last_lam_x``) is folded into the NLP
in that order, so a caller choosing among them by its own rule gets the sequential route's answer
to the bit: every child solves on the parent's built solver (copied by the fork), every thread on
its own instance with the cold options (the cold solver or a variant on its derivative functions,
:meth:`codesign.nlp.CoDesignNLP._variant`, which iterates bit for bit as it does).

How many: ``CODESIGN_THREADS=1`` solves in turn, ``N`` asks for ``N`` workers (at most
:data:`MAX_THREADS`, shared out whatever the load); unset, one per core this process may use (at
most :data:`MAX_THREADS`), forked only when a core is free by the 1-minute load average (on a
saturated machine a fork costs CPU for no wall time) and never with ``CODESIGN_FORK=0``.  A
process running more than one thread never forks (a lock held by another thread would stay held
in the child): it solves in turn.

One ``nlpsol`` instance must never run on two threads at once (casadi 3.8 segfaults):
:func:`exclusive` guards every solver call, the sequential ones too, and :func:`checkout` gives
each thread its own instance.  Ctrl-C: the parent solves runs in its main thread, where SIGINT
reaches IPOPT as before; the children end at SIGINT or are killed; pool threads block SIGINT,
so it reaches the main thread, which waits for them in short slices.
"""

from __future__ import annotations

import contextlib
import copy
import os
import signal
import sys
import threading

__all__ = ["ENV", "MAX_THREADS", "checkout", "exclusive", "meanwhile", "pool_size", "run_all", "run_meanwhile",
           "threads_setting"]

#: The environment variable that sets how many workers share a multi-start out ("1": in turn).
ENV = "CODESIGN_THREADS"

#: The most workers a multi-start uses (a first leximin stage has 8 starts after the GP's).
MAX_THREADS = 4

#: The main thread's wait for a run, in seconds: a signal delivered elsewhere is still handled.
_POLL = 0.1

_LOCK = threading.Lock()
_BUSY: dict[int, int] = {}  # id of a solver being called -> the thread calling it
_MEANWHILE: list[tuple[int, object]] = []  # (pid of the process that asked, job): see meanwhile()


@contextlib.contextmanager
def meanwhile(*jobs):
    """Within the block, have this process run each of ``jobs`` once, in order, at the first moments
    it would otherwise wait (:func:`run_meanwhile`): for the sizing child's first answer
    (:func:`codesign.sizing_child.later`: until it comes), then while the children of its first forked
    multi-start take the first runs (:func:`codesign.parallel_fork.run_forked`: the rest).  For work
    the command needs later anyway (the report's solvers, which it would otherwise build after the
    solve with the other core idle).

    A job must not touch what the solve reads (it builds another NLP: every run is as in turn).
    None runs where nothing waits or is forked (the command then does that work where it always did),
    nor in a process forked from this one, nor after the block.  An exception in a job is dropped:
    the work is done again where it is needed, and raises there.
    """
    entries = [(os.getpid(), job) for job in jobs]
    _MEANWHILE.extend(entries)
    try:
        yield
    finally:
        for entry in entries:
            with contextlib.suppress(ValueError):
                _MEANWHILE.remove(entry)


def run_meanwhile(until=None) -> None:
    """Run (once each, in order, and forget) the jobs :func:`meanwhile` left for this process, which is
    about to wait; with ``until``, only while ``until()`` is False (asked before each job)."""
    me = os.getpid()
    while until is None or not until():
        job = next((entry for entry in _MEANWHILE if entry[0] == me), None)
        if job is None:
            return
        _MEANWHILE.remove(job)
        with contextlib.suppress(Exception):  # done again where it is needed, and raised there
            job[1]()


def pool_size() -> int:
    """The workers a multi-start may use: ``CODESIGN_THREADS`` when set (at least 1, at most
    :data:`MAX_THREADS`), else the cores this process may run on, at most :data:`MAX_THREADS`."""
    asked = threads_setting()
    if asked is not None:
        return min(MAX_THREADS, asked)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(MAX_THREADS, cores))


def threads_setting() -> int | None:
    """``CODESIGN_THREADS`` read: a whole number of workers (0 or 1: in turn), or None when unset.  Any
    other value is refused in one line (:class:`ValueError`)."""
    env = os.environ.get(ENV, "").strip()
    if not env:
        return None
    try:
        n = int(env)
    except ValueError:
        n = -1
    if n < 0:
        raise ValueError(f"{ENV}={env!r}: expected a whole number of workers (0 or 1: in turn), "
                         "or leave it unset")
    return max(1, n)


@contextlib.contextmanager
def exclusive(solver):
    """Around one call of ``solver``: raise RuntimeError rather than let a second thread call the
    same ``nlpsol`` instance while another runs it (which crashes the process)."""
    key, me = id(solver), threading.get_ident()
    with _LOCK:
        # Only another thread is refused: an entry of this very thread can only be one that a
        # KeyboardInterrupt left behind between the check and the try below.
        if _BUSY.get(key, me) != me:
            raise RuntimeError("an nlpsol instance was called from two threads at once")
        _BUSY[key] = me
    try:
        yield solver
    finally:
        with _LOCK:
            _BUSY.pop(key, None)


@contextlib.contextmanager
def checkout(nlp, hypercube: bool = False):
    """A cold-option solver of ``nlp``'s structure that no other thread holds: the cold solver
    when free, else a kept variant, else a new one (kept for the next multi-start); with
    ``hypercube``, one with a hypercube start's options (:data:`codesign.nlp._IPOPT_HYPERCUBE`)."""
    with _LOCK:
        first = nlp.hypercube_solver() if hypercube else nlp.solver
        free = nlp._warm_solver.setdefault("threads:hypercube" if hypercube else "threads", [first])
        solver = free.pop() if free else None
    if solver is None:
        from .nlp import _IPOPT, _IPOPT_HYPERCUBE

        solver = nlp._variant("codesign_thread", _IPOPT_HYPERCUBE if hypercube else _IPOPT)
    try:
        yield solver
    finally:
        with _LOCK:
            free.append(solver)


def _block_sigint() -> None:
    """A pool thread's initializer: SIGINT goes to the main thread, which raises it."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


def run_all(nlp, calls: list[tuple[tuple, dict]], lam_x: bool = False, first_decides=None) -> list[tuple]:
    """``[nlp.run(*args, **kwargs) for args, kwargs in calls]``, the runs shared out (see the module docstring).

    Parameters
    ----------
    nlp : codesign.nlp.CoDesignNLP
    calls : list of (args, kwargs)
        Independent runs (none depends on another's result).  On threads, runs with a warm start
        or a screen (the NLP's one shared variant of those options) go in turn.
    lam_x : bool
        Return each run's bound multipliers beside it (``last_lam_x`` after that run in turn).
    first_decides : callable, optional
        ``first_decides(run)`` of the first run: False when the others are not wanted (in turn they
        would not be asked for: the first leximin stage's GP start failing sends the task to the
        feasibility phase).  The first run is solved in this process, the others shared out beside it
        where children are forked (and dropped unread, uncounted, where it says False), in turn after
        it otherwise.  The returned list then holds the first run alone.

    Returns
    -------
    list of tuple
        Each run's ``(ok, status, x, lam_g, objective, params)`` (with ``lam_x``: the pair of it
        and its bound multipliers), in the order of ``calls``;
        ``nlp.solves`` counts every solve and ``nlp.last_lam_x`` is the last run's, as in turn.
        A run that raises raises here (the first in order), after the runs before it are counted.
    """
    n = min(pool_size(), len(calls))
    backend = _backend() if n > 1 else None
    if first_decides is not None and backend != "fork":
        return _first_then_rest(nlp, calls, lam_x, first_decides)
    done = None
    if backend == "fork":
        from .parallel_fork import run_forked

        done = run_forked(nlp, calls, n, first_decides)
        if done is None and first_decides is not None:  # not forked after all (too many runs)
            return _first_then_rest(nlp, calls, lam_x, first_decides)
    elif backend == "threads" and not any(kw.get("warm") is not None or kw.get("screen") for _, kw in calls):
        done = _run_threaded(nlp, calls, n)
    if done is None:
        if not lam_x:
            return [nlp.run(*args, **kwargs) for args, kwargs in calls]
        return [(nlp.run(*args, **kwargs), nlp.last_lam_x) for args, kwargs in calls]
    _fold(nlp, done)
    return [(out, multipliers) if lam_x else out for out, multipliers, _ in done]


def _first_then_rest(nlp, calls, lam_x, first_decides) -> list[tuple]:
    """:func:`run_all` with ``first_decides`` where nothing is forked: the first run in turn, then the
    others (shared out as :func:`run_all` shares them) only where it says so."""
    first = run_all(nlp, calls[:1], lam_x)
    if len(calls) < 2 or not first_decides(first[0][0] if lam_x else first[0]):
        return first
    return first + run_all(nlp, calls[1:], lam_x)


def _backend() -> str | None:
    """How a multi-start of several runs shares them out: ``"fork"`` (Linux, this process on one
    thread, a core free by the 1-minute load average unless ``CODESIGN_THREADS`` asks for a
    number or ``CODESIGN_FORK=1`` for children whatever the load, and not ``CODESIGN_FORK=0``),
    ``"threads"`` where fork is not the platform's way but ``CODESIGN_THREADS`` asks for more than
    one, else None (in turn)."""
    from .pareto_ends import core_free, fork_setting, forkable

    asked = threads_setting() is not None
    if forkable() and threading.active_count() == 1:
        return "fork" if asked or fork_setting() == "1" or core_free(pool_size()) else None
    return "threads" if asked and not sys.platform.startswith("linux") else None


def _run_threaded(nlp, calls, n):
    """The runs on ``n`` threads, each on its own solver instance: ``(run, lam_x, solves)`` each,
    in order.  Slower than in turn by CPU (see :mod:`codesign.parallel_fork`), kept for a
    platform without fork where more than one thread is asked for."""
    from concurrent.futures import ThreadPoolExecutor, TimeoutError, wait

    stop = threading.Event()

    def task(args, kwargs):
        if stop.is_set():
            raise KeyboardInterrupt  # never seen by a caller: the main thread raised already
        with checkout(nlp) as solver, checkout(nlp, hypercube=True) if kwargs.get("hypercube") else \
                contextlib.nullcontext() as capped:
            view = _view(nlp, solver, capped)
            out = view.run(*args, **kwargs)
            return out, view.last_lam_x, view.solves

    pool = ThreadPoolExecutor(n, thread_name_prefix="codesign-start", initializer=_block_sigint)
    futures = [pool.submit(task, args, kwargs) for args, kwargs in calls]
    done = []
    try:
        for fut in futures:
            while True:
                try:
                    done.append(fut.result(timeout=_POLL))
                    break
                except TimeoutError:
                    continue
    except Exception:
        stop.set()
        wait(futures)  # the later runs are ignored, as in turn they never ran
        pool.shutdown()
        _fold(nlp, done)
        raise
    except BaseException:  # Ctrl-C: no waiting for the runs inside IPOPT
        stop.set()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return done


def _view(nlp, solver, capped=None):
    """``nlp`` as one thread sees it: the same NLP (a shallow copy: its grids, values and
    derivative functions shared, read only by a run) on the thread's own solver (and its own
    hypercube start's solver ``capped``, when given), counting its own solves;
    :meth:`codesign.nlp.CoDesignNLP.run` itself runs on it (also where a test replaced it)."""
    view = copy.copy(nlp)
    view.solver, view.solves = solver, 0
    if capped is not None:
        view._warm_solver = {**nlp._warm_solver, "hypercube": capped}
    return view


def _fold(nlp, done) -> None:
    """What each run records on the NLP, in the order of the runs."""
    for _, lam_x, solves in done:
        nlp.solves += solves
        nlp.last_lam_x = lam_x
