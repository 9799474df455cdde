"""The ``yield`` method: a chance constraint by scenarios (sampled actuators).

A yield target ``1 − ε`` ("at least 99 % of the actuators built meet every
requirement") is a chance constraint.  The scenario approach (Campi & Garatti,
*SIAM J. Optim.* 19, 2008; with discarding, *J. Optim. Theory Appl.* 148,
2011) replaces it by the requirements imposed on ``N`` actuators sampled
uniformly in the tolerance box: if the design that meets every requirement on
the ``N − k`` kept samples is the optimum of a convex program in ``d``
variables, then

    P[ V > ε ] ≤ C(k+d−1, k) · Σ_{i<k+d} C(N, i) ε^i (1 − ε)^{N−i} =: β,

where ``V`` is the probability that a fresh actuator falls below one of the
design's levels on the kept samples (``P`` over the draw of the samples).  So
with confidence ``1 − β`` the yield is at least ``1 − ε`` when those levels
are at least 1.  :func:`scenario_count` gives the smallest ``N`` (``k = 0``;
the closed form ``N ≥ (2/ε)(ln(1/β) + d)`` is a looser bound of the same
sum); ``d`` is the free parameters plus the leximin level.  The co-design NLP
is not convex in general (log space makes most of it so, the loop shape does
not), so the bound is stated as the scenario theory's, for the design found.

The NLP imposes the requirements on every one of the ``N`` samples by
constraint generation, with the scenario machinery of ``worst_case``
(``Problem.scenarios``): start from each requirement's worst sample at the
nominal-optimal design, solve the leximin on those, evaluate every sample,
add each requirement's worst samples below the solution's level, re-solve,
until none is (then the design is the scenario program's: the samples left
out are inactive).  The design's yield is then estimated on fresh samples
with its Clopper–Pearson interval (:func:`codesign.robust.report`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .spec import Problem

__all__ = ["ScenarioProgram", "closed_form_count", "scenario_count", "solve_yield", "violation_confidence"]

#: The confidence 1 − β of the scenario bound (the same as the yield intervals').
CONFIDENCE = 0.95
_ROUNDS = 12
_PER_ROUND = 3  # samples added per requirement and round (the worst ones below the level)
_TOL = 1e-3  # relative: a sample this far below the kept samples' level is added


def violation_confidence(n: int, epsilon: float, d: int, discard: int = 0) -> float:
    """β of the scenario bound: the probability (over the samples) that the violation exceeds ``epsilon``."""
    from scipy.stats import binom

    return min(1.0, math.comb(discard + d - 1, discard) * float(binom.cdf(discard + d - 1, n, epsilon)))


def scenario_count(epsilon: float, beta: float, d: int, discard: int = 0) -> int:
    """The smallest sample count ``N`` whose scenario bound is at most ``beta`` (see the module docstring)."""
    if not (0.0 < epsilon < 1.0 and 0.0 < beta < 1.0 and d >= 1):
        raise ValueError("scenario_count: 0 < epsilon < 1, 0 < beta < 1, d >= 1")
    lo = discard + d  # the bound is 1 below this
    hi = max(lo + 1, closed_form_count(epsilon, beta, d) + discard * math.ceil(2.0 / epsilon))
    while violation_confidence(hi, epsilon, d, discard) > beta:
        hi *= 2
    while lo < hi:  # the bound falls with N: bisection
        mid = (lo + hi) // 2
        if violation_confidence(mid, epsilon, d, discard) <= beta:
            hi = mid
        else:
            lo = mid + 1
    return lo


def closed_form_count(epsilon: float, beta: float, d: int) -> int:
    """``⌈(2/ε)(ln(1/β) + d)⌉``, the textbook sufficient count (Calafiore 2010), never below :func:`scenario_count`."""
    return math.ceil(2.0 / epsilon * (math.log(1.0 / beta) + d))


@dataclass(frozen=True)
class ScenarioProgram:
    """The scenario program a ``yield`` design solves.

    Attributes
    ----------
    samples : int
        ``N``, actuators sampled uniformly in the box.
    discarded : int
        ``k``, samples removed (0: every sample kept).
    dimension : int
        ``d``, the free design parameters plus the leximin level.
    epsilon : float
        ``1 − target``: the violation probability bounded.
    confidence : float
        ``1 − β``: the probability (over the draw of the samples) that the bound holds.
    imposed : int
        Samples the final NLP carried (the rest inactive, checked).
    levels : dict
        Per requirement, the margin the program holds it to on the kept samples: a weighted one's worst
        over them (its leximin level), 1 for the others.  A fresh actuator *violates* when one of its
        margins is below its level; the bound is on the probability of that.
    converged : bool
        False when constraint generation stopped with a sample still below a level.
    """

    samples: int
    discarded: int
    dimension: int
    epsilon: float
    confidence: float
    imposed: int
    levels: dict
    converged: bool

    def to_json(self) -> dict:
        return {"samples": self.samples, "discarded": self.discarded, "dimension": self.dimension,
                "violation": self.epsilon, "confidence": self.confidence, "imposed": self.imposed,
                "levels": dict(self.levels), "converged": self.converged,
                "closed_form_samples": closed_form_count(self.epsilon, 1.0 - self.confidence, self.dimension)}


def sample_points(problem: Problem, n: int, seed: int) -> np.ndarray:
    """``n`` uniform box coordinates, from a stream apart from the dense check's (``seed``, 'scen')."""
    rng = np.random.default_rng([seed, 0x5CE])
    return rng.random((n, len(problem.tolerances)))


def solve_yield(problem: Problem, solve_fn, seed: int, nominal):
    """The scenario program of ``problem.robust`` (``method: yield``), see the module docstring.

    Returns (solution, scenarios imposed, :class:`ScenarioProgram`); the solution is the nominal one's
    status when that failed.
    """
    from .robust import _coords, margins_at

    settings = problem.robust
    eps = 1.0 - settings.target
    d = len(problem.free) + 1
    n = scenario_count(eps, 1.0 - CONFIDENCE, d)
    pts = sample_points(problem, n, seed)
    base = replace(problem, scenarios=())
    m = margins_at(base, nominal.analysis.design.to_dict(), pts)
    active: list[int] = []
    for j in range(m.shape[1]):
        k = int(np.argmin(m[:, j]))
        if k not in active:
            active.append(k)
    sol, converged, levels = nominal, False, {}
    weighted = {name for name, w in problem.weights if w > 0}
    for _ in range(_ROUNDS):
        sol = solve_fn(replace(problem, scenarios=tuple(_coords(base, pts[i]) for i in active)))
        if sol.status != "optimal":
            break
        m = margins_at(base, sol.analysis.design.to_dict(), pts)
        added = False
        levels = {}
        for j, r in enumerate(base.requirements):
            level = sol.analysis.requirements[r.name].margin
            # The program's constraint: a weighted margin at its leximin level, the others at 1.
            levels[r.name] = float(m[:, j].min()) if r.name in weighted else 1.0
            below = [int(i) for i in np.argsort(m[:, j]) if m[i, j] < level * (1.0 - _TOL)]
            for i in [i for i in below if i not in active][:_PER_ROUND]:
                active.append(i)
                added = True
        if not added:
            converged = True
            break
    program = ScenarioProgram(n, 0, d, eps, CONFIDENCE, len(active), levels, converged)
    return sol, tuple(_coords(base, pts[i]) for i in active), program
