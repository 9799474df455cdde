"""A catalog combination's first leximin level from one local NLP stage (issue 17).

:func:`codesign.catalog.choose_parts` solves in full (the multi-started leximin with the
dense check) only the combinations that can still win.  The GP's bound on the first level
is global but knows nothing of the dynamic requirements; this screen runs the full solve's
own first stage — the same NLP structure, the same rows — from the GP's start and from the
chosen combination's design, which is what the solve's first stage also finds from those
starts (it adds eight Latin-hypercube starts, which on the shipped catalogs converge to the
same level or fail).  Being local, a screen level is not a bound: the search skips a
combination by it only when it falls short of the chosen one's by :data:`SCREEN_MARGIN`.
"""

from __future__ import annotations

from collections.abc import Mapping

from .nlp import CoDesignNLP
from .optimize import _Stager
from .spec import Problem

__all__ = ["SCREEN_MARGIN", "first_stage", "screen_level"]

#: A combination is skipped by its screen only when its first level is this far (in ln
#: margin / weight, ~5 %) below the chosen combination's first level.
SCREEN_MARGIN = 0.05


def screen_level(problem: Problem, sizing, also: Mapping[str, float] | None = None) -> float | None:
    """The first-stage level of ``problem``'s leximin NLP from the GP's start (or from ``also``).

    Parameters
    ----------
    problem : Problem
        A combination's variant (its parts' values fixed).
    sizing : Sizing
        Its GP sizing (feasible): the start.
    also : mapping, optional
        Another design (SI) to start from instead, e.g. the chosen combination's;
        this combination's fixed values replace its own.

    Returns
    -------
    float or None
        The level ``t`` (ln margin / weight of the lowest weighted requirement), or
        None when the problem has no weights or no start converged (IPOPT's status is
        checked: only a solved run counts).
    """
    found = first_stage(problem, sizing, also)
    return None if found is None else found[0]


def first_stage(problem: Problem, sizing, also: Mapping[str, float] | None = None):
    """:func:`screen_level` with the stage's answer: ``(level, (x, lam_g, params))`` or None.

    From the GP's start (no ``also``) it is the cold solve's first run, bit for bit, so it can
    seed the combination's full solve (:func:`codesign.optimize_warm.solve_seeded`).
    """
    weights = dict(problem.weights)
    if not weights:
        return None
    nlp = CoDesignNLP(problem)  # the structure's built solver, shared with the full solves
    values = dict(sizing.start)
    if also is not None:
        values.update({p.name: also[p.name] for p in nlp.free if p.name in also})
    # What _starts puts first: the GP's start, with the paper's loop.
    best = _Stager(nlp, weights, []).first_level(nlp.x0(values))
    return None if best is None else (float(best[0][nlp.n_free]), best)
