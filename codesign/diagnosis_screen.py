"""The diagnosis's screen: may pushing one requirement alone make an infeasible task feasible?

Pushing a requirement alone (:meth:`codesign.diagnosis._Context.feasibility` with ``push``)
holds every other row at ``ln m ≥`` :data:`~codesign.nlp.BACKOFF`: that NLP has a solution
exactly where the feasibility phase without the pushed row can reach ``BACKOFF``.  The latter
always has a solution (its level is free), so IPOPT answers it in a few dozen iterations from the
feasibility phase's own ends, where the pushed NLP, when infeasible, costs a restoration phase
that fails from each start (on the completed plant 1–5 s a requirement).  Both are local answers
to the same question; the screen only says where the pushed NLP is not worth running, and a move
it lets through is still printed only once re-solved.

The diagnosis's independent runs from several starts (the feasibility phase's, the joint slacks')
are shared out over free cores by :func:`shared_runs`, taken in start order.
"""

from __future__ import annotations

import math

import numpy as np

from .nlp import INACTIVE, CoDesignNLP

__all__ = ["SCREEN_ALONE", "SCREEN_LEVEL", "distinct", "level_without", "shared_runs"]

#: Ask the feasibility NLP without a requirement's row before pushing that requirement alone;
#: ``codesign.diagnosis.SCREEN_ALONE = False`` runs the pushed NLP from every start, as before
#: (the tests' reference route).
SCREEN_ALONE = True

#: Below this level of the feasibility phase without a row, pushing that row alone is not tried:
#: some other row still falls short by more than 0.1 % (in log-margin) at the best point reached.
SCREEN_LEVEL = -1e-3


def level_without(nlp: CoDesignNLP, rows, name: str, points, enough: float = math.inf) -> float | None:
    """The largest smallest log-margin of every row but ``name``'s, reached from ``points``.

    Parameters
    ----------
    nlp : CoDesignNLP
    rows : tuple
        ``(a, b, u_bounds)`` of the feasibility phase (:meth:`codesign.diagnosis._Context.rows`).
    name : str
        The requirement whose row is dropped (made inactive).
    points : sequence of arrays
        Starting points, run in order.
    enough : float
        Stop at the first level at or above this (the rest are not run).

    Returns
    -------
    float or None
        The best level of the converged runs (IPOPT's status checked), or None if none converged.
    """
    a, b, ub = rows
    a, b = a.copy(), b.copy()
    j = nlp.index(name)
    a[j], b[j] = 0.0, INACTIVE
    best = None
    for x0 in points:
        ok, _, x, *_ = nlp.run(x0, a, b, u_bounds=ub)
        if ok and (best is None or x[nlp.n_free] > best):
            best = float(x[nlp.n_free])
            if best >= enough:
                break
    return best


def distinct(points, tol: float = 1e-6) -> list[np.ndarray]:
    """``points`` without those equal to an earlier one to ``tol`` (the same end, reached twice)."""
    out: list[np.ndarray] = []
    for x in points:
        if not any(x.shape == y.shape and np.allclose(x, y, rtol=0.0, atol=tol) for y in out):
            out.append(x)
    return out


#: The fewest independent runs worth sharing out over forked children: two short runs (the settle's
#: re-solves take 10–50 ms each) gain less than the fork costs.
_SHARE_FROM = 3


def shared_runs(nlp: CoDesignNLP, calls) -> list:
    """``[(nlp.run(*args, **kwargs), its last_lam_x) for args, kwargs in calls]``: from
    :data:`_SHARE_FROM` runs on, shared out by :func:`codesign.parallel.run_all` (the same runs,
    in order, the same counters), else in turn."""
    if len(calls) >= _SHARE_FROM:
        from .parallel import run_all

        return run_all(nlp, calls, lam_x=True)
    return [(nlp.run(*args, **kwargs), nlp.last_lam_x) for args, kwargs in calls]
