"""Runs started before it is known that they are needed, on a core that would otherwise wait (issue 17).

A multi-start's first run decides whether the others are spent at all: the cold first leximin stage
runs the GP's start alone (if it fails, the feasibility phase decides before the hypercube's eight
starts are spent), and a sweep point's warm first stage runs its neighbour's start before the cold
probe (if it fails or meets no design, the cold solve answers and the probe is not run).  With a
forked child beside this process (:mod:`codesign.parallel`), the first run leaves the second core
idle: :func:`runs` starts the later runs with it, and the caller takes the first run's answer and
then, only where the one-process route would have run them, the later ones.  A run is the same on
either core (the same built solver, copied by the fork), so every answer and choice is the one in
turn, to the bit; what a run records on the NLP (``solves``, ``last_lam_x``) is folded in only for
the runs taken (:func:`take`).  A run that was not needed costs the idle core its CPU, never the
answer.

Only where :func:`codesign.parallel.run_all` would fork (its rule: Linux, one thread, a core free by
the load average, ``CODESIGN_FORK`` not 0): on one core the later runs would cost their time in
turn for nothing, so :func:`runs` returns None and the caller goes the one-process way.
"""

from __future__ import annotations

__all__ = ["runs", "take"]


def runs(nlp, calls: list[tuple[tuple, dict]]) -> list[tuple] | None:
    """The runs ``calls`` (``(args, kwargs)`` of :meth:`codesign.nlp.CoDesignNLP.run`) shared with
    forked children, nothing recorded on ``nlp``; None where :func:`codesign.parallel.run_all` would
    run them in turn (then the caller runs what it needs, as before).

    Returns
    -------
    list of (run, lam_x, solves), in the order of ``calls``: hand those taken to :func:`take`.
    """
    from . import parallel

    n = min(parallel.pool_size(), len(calls))
    if n < 2 or parallel._backend() != "fork":  # run_all's own choice of route
        return None
    from .parallel_fork import run_forked

    try:
        return run_forked(nlp, calls, n)
    except Exception:  # noqa: BLE001 - a run raised, maybe one the one-process route never runs: go that way
        return None


def take(nlp, done: list[tuple]) -> list[tuple]:
    """Record ``done`` (:func:`runs`' items for the runs the one-process route runs, in its order) on
    ``nlp`` as :func:`codesign.parallel.run_all` does, and return their ``(ok, status, x, lam_g,
    objective, params)``."""
    for _, lam_x, solves in done:
        nlp.solves += solves
        nlp.last_lam_x = lam_x
    return [out for out, _, _ in done]
