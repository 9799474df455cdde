"""A two-objective front's ε-chain walked from both ends toward the middle (issue 17).

Between the front's two ends (:func:`codesign.pareto._end`) ε runs on a uniform grid of the second
objective's log-margin, each point warm-started from its neighbour (from the secant of the last
two, once there are two).  The grid is cut in two halves: the lower half is walked up from end 0,
the upper half down from end 1, each from the same state of the NLP, the one both ends leave
(:func:`state`: the grids' refinement slots and the duals the first warm start reads).  A half
never reads what the other did, so the two can be solved in turn (:func:`walk_halves` without a
child) or at once, the upper half in the forked child that solved end 1
(:class:`codesign.pareto_ends.LaterEnds`), with the same numbers to the bit either way: the
parent keeps the lower half's state at the end, as in turn; a child that fails or dies is the
same as no child (the parent walks the upper half itself, from the saved state).  A child still
walking when the parent's half is done (its core busy with other work) is overtaken: the parent
walks the upper half too, from the same state, and takes whichever answer is complete first
(the same points either way), so the command's wall time is never much above the one-process
route's.

Walking down from end 1 starts from a design and duals of the same scalarised problem (end 1's
last stage maximises objective 0 with objective 1 held, as every chain point does), so its
first point takes as few IPOPT iterations as the lower half's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["halves", "restore", "state", "walk", "walk_halves"]


def halves(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lower half of ``grid`` (walked up from end 0, the larger when odd) and the upper half,
    reversed (walked down from end 1)."""
    h = (len(grid) + 1) // 2
    return grid[:h], grid[h:][::-1]


def state(fs) -> tuple:
    """What a half's solves read of the front solver beyond their arguments: the refinement slots
    and the last solve's duals (a warm start's)."""
    return ({k: v.copy() for k, v in fs.nlp.extra.items()}, getattr(fs, "_dual", None))


def restore(fs, saved: tuple) -> None:
    """Put :func:`state`'s ``saved`` back on ``fs`` (copies: ``saved`` may be restored again)."""
    extra, dual = saved
    fs.nlp.extra = {k: v.copy() for k, v in extra.items()}
    fs._dual = dual


def walk(fs, grid, x, progress=None, stop=None) -> list | None:
    """The chain's points over ``grid`` from the design vector ``x`` (a neighbour of the first),
    each warm-started from the last; a point whose warm solve fails is multi-started from the
    front's starts.  Returns the analyses found (a point with no solution is left out).
    ``progress``: called once per ε, solved or not; ``stop``: asked before each point, True
    ends the walk (then None is returned)."""
    found = []
    # The last two points in a row, (x, dual) each: the next one's warm start is their secant
    # (the grid is uniform), which IPOPT finishes in one iteration where the last point took two.
    history: list = []
    for eps in grid:
        if stop is not None and stop():
            return None
        guess = None
        if len(history) == 2:
            (x1, d1), (x2, d2) = history
            guess = (2.0 * x2 - x1, tuple(2.0 * p - q for p, q in zip(d2, d1)))
        got = fs.maximise(0, {1: eps}, [x], warm=True, guess=guess) or fs.maximise(0, {1: eps}, fs.starts)
        if got is not None:
            x, analysis = got
            found.append(analysis)
            history = [*history, (x, fs._dual)][-2:]
        else:
            history = []
        if progress:
            progress()
    return found


def walk_halves(fs, grid, ends, child=None, progress=None) -> list:
    """Every point of the chain over ``grid`` between ``ends`` ((x, analysis) of end 0 and end 1):
    the lower half's analyses, then the upper half's (in its walking order, from end 1).

    ``child``: a :class:`codesign.pareto_ends.LaterEnds` whose child solved end 1 and waits to
    walk the upper half; it is sent that half at once and its answer taken after the lower
    half is walked here, or, while it is not there yet, the half is walked here too until it
    comes (the first complete answer is taken); None (or a child that fails): the upper half
    is walked here.
    ``progress(done, total)``: after each ε (the child's half at once, when it answers).
    """
    lower, upper = halves(np.asarray(grid))
    total, done = len(grid), [0]

    def tick():
        done[0] += 1
        if progress:
            progress(done[0], total)

    both = state(fs)  # the state the ends leave: each half starts from it
    if child is not None and len(upper) and not child.walk(upper):
        child = None
    found = walk(fs, lower, ends[0][0], tick)
    kept = state(fs)  # the lower half's: the state the front leaves, with the child or without
    if child is not None and len(upper):
        if not child.ready():
            # The child is behind (its core is busy): walk its half here too, the same points
            # from the same state, until its answer comes; whichever is first is the answer.
            restore(fs, both)
            solves = fs.nlp.solves
            ours = walk(fs, upper, ends[1][0], stop=child.ready)
            if ours is not None:
                child.cancel()
                restore(fs, kept)
                return found + _ticked(ours, upper, done, total, progress)
            fs.nlp.solves = solves  # the child's solves are counted instead of these
        theirs = child.walked(fs)
        if theirs is not None:
            restore(fs, kept)
            return found + _ticked(theirs, upper, done, total, progress)
    restore(fs, both)
    found += walk(fs, upper, ends[1][0], tick)
    restore(fs, kept)
    return found


def _ticked(half, upper, done, total, progress):
    """``half`` (the upper half's analyses, walked elsewhere or unseen), its ε counted as done."""
    done[0] += len(upper)
    if progress:
        progress(done[0], total)
    return half
