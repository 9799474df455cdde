"""The solve's report computed on both cores: its independent parts shared with a forked child (issue 17).

After a solve, :func:`codesign.review.fronts` and :func:`codesign.review.prepare` compute, one
after another, parts that do not depend on each other: the fronts (the one through the
recommendation, then the plain one on the same front solver), the spring window's two ends
(:func:`codesign.window.window_end`, each on its own NLP instance), the completed plant's
re-solve on the paper's model (:mod:`codesign.plant_review`) and the duty cycle's
bandwidth–impedance middle (:mod:`codesign.duty_review`); with tolerances the two robust fronts
are independent too (each on its own front solvers).  None of them reads what another leaves
behind: each makes its own NLP instance (built, or taken from
:data:`codesign.nlp_structure.BUILT` as built, with the initial refinement slots), and IPOPT
iterates the same on a copied built solver, so each part's numbers are the same to the bit
wherever it is computed.  The one exception is checked: the plain front on the paper's model
solves on the same front solver after the front through the recommendation and reads the
refinement slots that front leaves; computed beside it from the slots before it, the child's
plain front is taken only where the parent's front refined none (as
:mod:`codesign.pareto_ends` does for a front's later ends), else computed again in the parent.

:func:`review` forks one child once the front solver is built (so that the child inherits the
build, which the window shares on the paper's model).  The parent computes the front through
the recommendation (its progress bar stays on its terminal), then the nonlinear check when
asked; the other parts are handed out one at a time through a pipe of part numbers to whichever
process is free, as :mod:`codesign.parallel_fork` hands out a multi-start's runs.  The child
sends its parts back pickled.  A part the child did not return — it raised, died, hung, or its
answer does not pickle — is computed in the parent instead (and raises there what it raises);
Ctrl-C in the parent ends the child (it ignores SIGINT itself and dies with the parent, as round
6's children do), and so does dropping the :class:`Beside` unread.  Nothing is written until
every part is in hand (:func:`codesign.report.write_report` comes after), so a failure writes
nothing.

The parts that read the task alone — the middle's and the ideal model's solves — need not wait
for the solve: :func:`early` starts them in a child of their own before it, and :func:`review`
takes them from there when the solution solves that very task.  That child asks its GPs of the
command's sizing child through a connection of its own (:func:`codesign.sizing_child.channel`),
so it neither imports cvxpy nor compiles a GP (0.5–0.8 s of CPU while both cores are busy).
:func:`window` solves ``design.json``'s spring window's two ends likewise when there is no report.

Each child is forked under round 6's rules (:func:`codesign.pareto_ends.worth_forking`: Linux,
a core free by the 1-minute load average unless ``CODESIGN_FORK=1``; never with
``CODESIGN_FORK=0``), and only from a process running one thread.  Inside the child
``CODESIGN_FORK=0``: its own solves do not fork again (it is the second core).
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import threading
import traceback
import weakref
from collections.abc import Callable, Sequence

from .parallel_fork import dumps, end_child, read_pickled

__all__ = ["PATIENCE", "Beside", "early", "review", "window", "worth_forking"]

#: Seconds the parent waits for the child's parts after its own work before it computes the
#: missing ones itself (a child that hangs, never seen, must not hang the command).
PATIENCE = 300.0

#: Part numbers go through the pipe as one byte each.
_MAX_PARTS = 255


def worth_forking() -> bool:
    """Whether the report's child may pay off: :func:`codesign.pareto_ends.worth_forking` and this
    process on one thread (a lock another thread held at the fork would stay held in the child)."""
    from .pareto_ends import worth_forking as rule

    return threading.active_count() == 1 and rule()


def _forkable() -> bool:
    from .pareto_ends import forkable

    return threading.active_count() == 1 and forkable()


class Beside:
    """Named parts computed by this process and one forked child, each by whichever is free.

    Parameters
    ----------
    parts : sequence of (str, callable) or (str, callable, callable)
        ``(name, compute)``: independent computations (none reads what another leaves behind),
        in the order the one-process route computes them.  The child starts on the first at
        once; the parent takes the next free one when it calls :meth:`results`.  A third
        element ``valid()``, asked in the parent when :meth:`results` takes the child's value,
        says whether that value is still the one-process route's (else it is computed here).

    setup : callable, optional
        Called first in the child (:func:`early`'s: its GPs asked through a connection of its own
        to the command's sizing child, :func:`codesign.sizing_child.adopt`).

    Use as a context manager, or call :meth:`cancel` on every way out.
    """

    def __init__(self, parts: Sequence[tuple[str, Callable[[], object]]], setup: Callable[[], None] | None = None):
        if len(parts) > _MAX_PARTS:
            raise ValueError(f"at most {_MAX_PARTS} parts")
        self.parts = list(parts)
        claims_r, claims_w = os.pipe()
        os.write(claims_w, bytes(range(len(self.parts))))
        os.close(claims_w)  # the pipe ends once every number is read
        self._claims = claims_r
        answers_r, answers_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # the child inherits their buffers: empty them first
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            os.close(answers_r)
            _child(self.parts, claims_r, answers_w, parent, setup)
        os.close(answers_w)
        self._pid, self._answers = pid, answers_r
        # Dropped on a way out that never asked for the results (an exception or Ctrl-C in the
        # solve before the report): the child is ended and reaped then, not left to run on.
        self._end = weakref.finalize(self, _end_child, pid, (claims_r, answers_r))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cancel()

    def results(self) -> dict[str, object]:
        """Every part's value by name: the parent computes the parts still unclaimed, then takes
        the child's; a part the child did not return is computed here, in the parts' order (an
        exception it raises here is raised)."""
        got: dict[int, object] = {}
        while True:
            raw = os.read(self._claims, 1)
            if not raw:
                break
            i = raw[0]
            got[i] = self.parts[i][1]()  # here: after this process's own work, as in turn
        answers = _read_answers(self._answers)
        self.cancel()
        for i, kind, value in answers:
            valid = self.parts[i][2] if len(self.parts[i]) > 2 else None
            if kind == "ok" and (valid is None or valid()):
                got.setdefault(i, value)
        return {part[0]: got[i] if i in got else part[1]() for i, part in enumerate(self.parts)}

    def cancel(self) -> None:
        """End the child (it has answered, or it will not) and reap it; close the pipes."""
        self._pid = None
        self._end()


def _end_child(pid: int, fds) -> None:
    end_child(pid)
    for fd in fds:
        with contextlib.suppress(OSError):
            os.close(fd)


def _child(parts, claims_r, answers_w, parent, setup=None) -> None:
    """A forked child's whole life: claim parts until the pipe is empty (or one raised), send them
    back pickled, ``os._exit`` (no exit handlers, no flushing of the parent's buffers)."""
    code = 1
    try:
        from .pareto_ends import ENV, die_with_parent

        die_with_parent(parent)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends this process
        os.environ[ENV] = "0"  # this process is the second core: its own solves fork no further
        gc.freeze()  # the objects it inherits are never scanned here: their pages stay shared with the parent's
        if setup is not None:
            setup()
        done = []
        while True:
            raw = os.read(claims_r, 1)
            if not raw:
                break
            i = raw[0]
            try:
                done.append((i, "ok", parts[i][1]()))
            except BaseException:  # noqa: BLE001 - the parent computes it again, and raises what it raises
                done.append((i, "error", traceback.format_exc()))
                break  # as in turn: nothing after a part that raised (the parent takes the rest)
        try:
            data = dumps(done)
        except Exception:  # noqa: BLE001 - a value that does not pickle: that part is left to the parent
            kept = []
            for item in done:
                try:
                    dumps(item)
                    kept.append(item)
                except Exception:  # noqa: BLE001
                    kept.append((item[0], "error", "its value does not pickle"))
            data = dumps(kept)
        with os.fdopen(answers_w, "wb") as stream:
            stream.write(data)
        code = 0
    finally:
        os._exit(code)


def _read_answers(fd) -> list:
    """The child's pickled parts, or none when it died, sent half, or did not answer in time."""
    return read_pickled(fd, PATIENCE)


def early(problem) -> Beside | None:
    """The report's parts that read the task alone (:func:`codesign.review.task_parts`: the duty
    review's middle, the plant review's ideal-model solve) started now in a forked child, beside
    the solve, where :func:`worth_forking`; else None (they are computed after the solve).

    Hand the result to :func:`review` (``early=``); dropped unread, its child is ended.
    """
    from .review import task_parts

    if problem.catalog:  # the recommendation solves another task (the chosen parts'): nothing to start ahead
        return None
    parts = task_parts(problem)
    if not parts or not worth_forking():
        return None
    from . import sizing_child

    # The ideal-model solve's GP asked of the command's sizing child (cvxpy imported there already,
    # 0.5-0.8 s of CPU less in this child), through a connection only that child holds.
    conn = sizing_child.channel()
    try:
        pool = Beside(parts, setup=None if conn is None else (lambda: sizing_child.adopt(conn)))
    finally:
        if conn is not None:
            conn.close()  # the child's copy stays open: it alone holds that end now
    pool.problem = problem
    return pool


def review(solution, front_of=None, progress=None, simulation: Callable[[], object] | None = None,
           fork: bool | None = None, early: Beside | None = None):
    """:func:`codesign.review.fronts` then :func:`codesign.review.prepare` of ``solution``, their
    independent parts shared with a forked child (see the module docstring): the same Review.

    Parameters
    ----------
    solution : codesign.optimize.Solution
    front_of : Solution, optional
        The solution whose fronts are drawn (a catalog task's continuous one); ``solution`` by default.
    progress : callable, optional
        The fronts' progress (``progress(done, total)``), called in this process only.
    simulation : callable, optional
        Computes the nonlinear check (in this process, after the fronts), or None.
    fork : bool, optional
        Fork the child (by default :func:`worth_forking`; True: where it may be forked at all,
        whatever the load); False: everything in this process.
    early : Beside, optional
        :func:`early` of the task, started before the solve: its parts are taken from it where
        ``solution`` solves that very task (a catalog's chosen parts are another: then they are
        computed here as the others), and it is ended in any case.
    """
    from .review import front_parts, prepare, prepare_parts

    try:
        ahead = early is not None and early.problem is solution.problem and solution.status == "optimal"
        skip = {name for name, *_ in early.parts} if ahead else set()
        if early is not None and not ahead:
            early.cancel()
        main, beside = front_parts(front_of if front_of is not None else solution, progress)
        parts = list(beside) + prepare_parts(solution, skip=skip)
        if parts and (worth_forking() if fork is None else fork and _forkable()):
            with Beside(parts) as pool:
                front, context = main()
                checked = simulation() if simulation is not None else None
                computed = pool.results()
        else:
            front, context = main()
            checked = simulation() if simulation is not None else None
            computed = {part[0]: part[1]() for part in parts}
        if ahead:
            computed.update(early.results())
    finally:
        if early is not None:
            early.cancel()
    if "context_front" in computed:
        context = computed.pop("context_front")
    return prepare(solution, front, context, checked, computed=computed)


def window(solution, fork: bool | None = None) -> None:
    """The spring window of ``solution`` (what ``design.json`` reads, :func:`codesign.window.spring_window`)
    with its two ends solved one here and one in a forked child where :func:`worth_forking` (``fork``
    as for :func:`review`), and kept for ``design.json``; nothing to do where it is not computed or
    kept already.  Each end is :func:`codesign.window.window_end` on its own NLP instance, the same
    numbers wherever it is solved; an end the child does not return is solved here."""
    from .review import prepare_parts
    from .window import assemble, remember

    parts = [part for part in prepare_parts(solution) if part[0].startswith("window.")]
    if len(parts) != 2 or not (worth_forking() if fork is None else fork and _forkable()):
        return  # computed where design.json asks for it, as before
    with Beside(parts) as pool:
        ends = pool.results()
    problem, a, sizing = solution.problem, solution.analysis, solution.sizing
    remember(problem, a, sizing, assemble(problem, a, sizing, {k: ends[f"window.{k}"] for k in ("lower", "upper")}))
