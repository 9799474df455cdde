"""Runs started before it is known that they are needed, on a core that would otherwise wait (issue 17).

A multi-start's first run decides whether the others are spent at all: the cold first leximin stage
runs the GP's start alone (if it fails, the feasibility phase decides before the hypercube's eight
starts are spent), and a sweep point's warm first stage runs its neighbour's start before the cold
probe (if it fails or meets no design, the cold solve answers and the probe is not run).  With a
forked child beside this process (:mod:`codesign.parallel`), the first run leaves the second core
idle: :func:`runs` starts the later runs with it, and the caller takes the first run's answer and
then, only where the one-process route would have run them, the later ones (else the children are
ended as soon as the first run is in).  A run is the same on
either core (the same built solver, copied by the fork), so every answer and choice is the one in
turn, to the bit; what a run records on the NLP (``solves``, ``last_lam_x``) is folded in only for
the runs taken (:func:`take`).  A run that was not needed costs the idle core its CPU, never the
answer.

Only where :func:`codesign.parallel.run_all` would fork (its rule: Linux, one thread, a core free by
the load average, ``CODESIGN_FORK`` not 0): on one core the later runs would cost their time in
turn for nothing, so :func:`runs` returns None and the caller goes the one-process way.
"""

from __future__ import annotations

import os

__all__ = ["runs", "take"]

#: Run numbers go through the pipe as two bytes (as in :mod:`codesign.parallel_fork`).
_MAX_RUNS = 2048


def runs(nlp, calls: list[tuple[tuple, dict]], needed) -> list[tuple] | None:
    """The runs ``calls`` (``(args, kwargs)`` of :meth:`codesign.nlp.CoDesignNLP.run`), the later
    ones started beside the first and kept only where ``needed(first)`` says the one-process route
    runs them; nothing recorded on ``nlp``.  None where :func:`codesign.parallel.run_all` would run
    them in turn (then the caller runs what it needs, as before).

    This process solves the first run itself while forked children take the later ones from a pipe
    of run numbers (:mod:`codesign.parallel_fork`'s children, the same code); where the first is
    not ``needed``, the children are ended at once (their runs, never taken, cost the idle core
    only what they ran meanwhile); else this process joins them on the later runs, and a run a
    child did not return is solved here, in order.

    Returns
    -------
    list of (run, lam_x, solves), in the order of ``calls``, of the first run alone where the later
    ones were not needed: hand those taken to :func:`take`.  A later run that raised raises here
    (the first in order), as it does in turn.
    """
    from . import parallel

    n = min(parallel.pool_size(), len(calls))
    if n < 2 or parallel._backend() != "fork" or len(calls) > _MAX_RUNS:  # run_all's own choice of route
        return None
    from .parallel_fork import _answers, _child, _claim, end_child

    claims_r, claims_w = os.pipe()
    os.write(claims_w, b"".join(i.to_bytes(2, "little") for i in range(1, len(calls))))  # not the first
    os.close(claims_w)
    children: dict[int, int] = {}  # pid -> the read end of its answers
    parent = os.getpid()
    try:
        for _ in range(n - 1):
            answers_r, answers_w = os.pipe()
            pid = os.fork()
            if pid == 0:  # the child: never returns
                os.close(answers_r)
                _child(nlp, calls, claims_r, answers_w, parent)
            os.close(answers_w)
            children[pid] = answers_r
        before = nlp.solves
        try:
            first = nlp.run(*calls[0][0], **calls[0][1])
        finally:
            solves, nlp.solves = nlp.solves - before, before
        got = {0: (first, nlp.last_lam_x, solves, None)}
        if not needed(first):
            return [got[0][:3]]
        got.update({i: item for i, *item in _claim(nlp, calls, claims_r)})
        for pid, fd in list(children.items()):
            for i, *item in _answers(fd):
                got[i] = item
            os.close(fd)
            del children[pid]
            end_child(pid)
    finally:
        os.close(claims_r)
        for pid, fd in children.items():  # not needed, interrupted, or an error: the children end now
            os.close(fd)
            end_child(pid)
    done = []
    for i, (args, kwargs) in enumerate(calls):
        if i not in got:  # its child died: solved here
            before = nlp.solves
            out = nlp.run(*args, **kwargs)
            got[i] = (out, nlp.last_lam_x, nlp.solves - before, None)
            nlp.solves = before
        out, lam_x, solves, exc = got[i]
        if exc is not None:
            raise exc
        done.append((out, lam_x, solves))
    return done


def take(nlp, done: list[tuple]) -> list[tuple]:
    """Record ``done`` (:func:`runs`' items for the runs the one-process route runs, in its order) on
    ``nlp`` as :func:`codesign.parallel.run_all` does, and return their ``(ok, status, x, lam_g,
    objective, params)``."""
    for _, lam_x, solves in done:
        nlp.solves += solves
        nlp.last_lam_x = lam_x
    return [out for out, _, _ in done]
