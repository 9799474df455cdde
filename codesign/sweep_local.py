"""The in-process sweep (``--workers 1``): the points in grid order, an infeasible one's diagnosis beside the next.

Each point starts from its nearest solved neighbour's design (or, while none is solved, from the
nearest infeasible point's closest design), as :func:`codesign.sweep.run_sweep` describes.  What a
later point reads of an earlier one is its status and its design (the start), never its diagnosis:
the relaxations of an infeasible point (:func:`codesign.diagnosis.diagnose`, a quarter to a third of
such a point's solving on the completed plant) only fill that point's own ``diagnosis`` column.  So
where a cold solve ends infeasible on the NLP, its verdict and closest design come back at once
(:func:`codesign.optimize.solve` with ``defer``) and the diagnosis is computed in a forked child
(:class:`codesign.review_fork.Beside`: the same code on the very NLP the solve left, so the same
sentences to the bit) while this process goes on with the next points.  At most one diagnosis is
out at a time; it is taken in (its row written) before the next one starts and at the end.

A child that raises, dies or hangs leaves the diagnosis to this process, which computes it from the
same state (the point's NLP instance is its own: later points build theirs); a diagnosis that raises
makes that point's row ``failed``, as in turn — and from then on its closest design is no start for
later points (the points between may have started from it, under the guard of
:func:`codesign.optimize_warm.solve_from`).  Where nothing is forked (off Linux, ``CODESIGN_FORK=0``,
no core free by the load average when the sweep starts, threads running) every point is solved in
turn, its diagnosis with it.  Ctrl-C ends the child; the point it was diagnosing is not written (a
rerun solves it again).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

from .sweep import _closest_of, _nearest, _start_of, failed_solve, point_row, point_solution

__all__ = ["beside_possible", "run_local"]


def beside_possible() -> bool:
    """Whether a diagnosis may be computed in a forked child (:func:`codesign.review_fork.worth_forking`,
    asked once when the sweep starts, before its own processes weigh on the load average)."""
    from .review_fork import worth_forking

    return worth_forking()


def _solve(point, problem, start, defer: bool):
    """``(row, finish)``: the point's row, and None or (its diagnosis deferred) ``finish()`` giving the
    whole row; a solve that raises is a ``failed`` row, as :func:`codesign.sweep.solve_point` makes it."""
    from .optimize import Deferred

    try:
        sol = point_solution(problem, start, defer=defer)
    except Exception as exc:  # noqa: BLE001 - any failure of one point is that point's row
        return failed_solve(point, exc), None
    if not isinstance(sol, Deferred):
        return point_row(point, sol), None

    def finish() -> dict:
        try:
            return point_row(point, sol.finish())
        except Exception as exc:  # noqa: BLE001 - as in turn: the point's row says why
            return failed_solve(point, exc)

    return point_row(point, sol.solution), finish


def run_local(axes, points, problems, rows: list, todo: list[int], record: Callable[[int, dict], None],
              beside: bool | None = None) -> None:
    """Solve the points ``todo`` in this process, in order, filling ``rows`` through ``record(k, row)``.

    Parameters
    ----------
    axes, points, problems
        The sweep's axes, its grid (:func:`codesign.sweep.grid`) and each point's parsed task.
    rows : list
        The rows so far (None where not yet solved), in grid order; filled in place.
    todo : list of int
        The points to solve, in grid order.
    record : callable
        Called once with each point's final row.
    beside : bool, optional
        Diagnose infeasible points in a forked child (default :func:`beside_possible`).
    """
    from .review_fork import Beside

    beside = beside_possible() if beside is None else beside
    index = list(itertools.product(*(range(len(a.values)) for a in axes)))  # grid() order
    solved = {index[j]: j for j, r in enumerate(rows) if _start_of(r) is not None}
    closest = {index[j]: j for j, r in enumerate(rows) if _closest_of(r) is not None}
    pending: list = []  # [(k, Beside)]: the diagnosis out, at most one

    def take_in() -> None:
        k, pool = pending.pop()
        row = pool.results()["row"]
        if _closest_of(row) is None:  # its diagnosis raised: the row is failed, as in turn
            closest.pop(index[k], None)
        record(k, row)

    try:
        for k in todo:
            near = _nearest(solved, index[k])
            start = _start_of(rows[near]) if near is not None else None
            if start is None:  # no solved point yet: the nearest infeasible one's closest design
                near = _nearest(closest, index[k])
                start = _closest_of(rows[near]) if near is not None else None
            row, finish = _solve(points[k], problems[k], start, defer=beside)
            if finish is None:
                record(k, row)
            else:
                if pending:
                    take_in()
                rows[k] = row  # the verdict and the closest design: all that later points read
                pending.append((k, Beside([("row", finish)])))
            if _start_of(rows[k]) is not None:
                solved[index[k]] = k
            elif _closest_of(rows[k]) is not None:
                closest[index[k]] = k
        if pending:
            take_in()
    finally:
        for _, pool in pending:  # an exception or Ctrl-C: the child ends, its point is not written
            pool.cancel()
