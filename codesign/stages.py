"""The leximin's stages and the feasibility phase on one NLP (:mod:`codesign.optimize`'s multi-starts).

:class:`_Stager` runs a leximin stage (:func:`codesign.leximin.leximin` calls it): the first from
every start (the GP's, then the Latin hypercube's), the later ones warm from the previous stage's
point.  :func:`_feasibility` is the feasibility phase (``max t`` with every requirement at
``ln m ≥ t``), asked when a first stage fails from every start.  The runs of a multi-start are
independent and shared out over free cores (:func:`codesign.parallel.run_all`), taken in start order, so every choice is the one in turn.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .leximin import Stage
from .multistart import excess_violation
from .nlp import CoDesignNLP
from .parallel import run_all

__all__ = ["_HOLD_RETRY", "_HOLD_TOL", "_StageFailed", "_Stager", "_feasibility"]

#: How far below its own stage's level a requirement may be held later.
_HOLD_TOL = 1e-9
#: Looser holds tried when a warm stage fails at ``_HOLD_TOL`` (log-margin).
_HOLD_RETRY = (1e-7, 1e-5)


class _StageFailed(Exception):
    """A leximin stage found no design: either the task is infeasible or IPOPT failed."""


class _Stager:
    """Leximin stages on the NLP: the first multi-started, the rest warm.

    A warm stage that fails (IPOPT finding the holds of the earlier stages
    infeasible, which they are not: the previous stage's point meets them) is
    retried with the holds loosened a little and from the previous point; if
    it still fails, the previous stage's point is the answer for the rest.
    ``extra`` is a further per-row back-off, learned from the dense check.
    """

    def __init__(self, nlp: CoDesignNLP, weights: Mapping[str, float], starts: list[np.ndarray]):
        self.nlp, self.weights, self.starts = nlp, dict(weights), starts
        self.stage_sensitivities: list[dict[str, float]] = []
        self.extra = np.zeros(nlp.n_req)

    def ab(self, fixed, active, hold_tol=_HOLD_TOL):
        nlp = self.nlp
        a, b = nlp.base_ab()
        for j, req in enumerate(nlp.requirements):
            if not nlp.real(j):
                continue
            b[j] += self.extra[j]
            if req.name in active:
                a[j] = self.weights[req.name]
            elif req.name in fixed:
                # Held at the log-margin its stage reached (w t + BACKOFF, the
                # push rows' own form) to within the solver's accuracy: a hold
                # any looser lets a flat optimum drift and the next level gain.
                b[j] += self.weights[req.name] * fixed[req.name] - hold_tol
        return a, b

    def first_level(self, start: np.ndarray):
        """The first leximin stage (every weighted requirement pushed, nothing held) from ``start``
        alone, as the multi-start runs it from each of its starts.

        Returns ``(x, lam_g, params)`` of a solved run (IPOPT's status checked), or None; the
        level is ``x[nlp.n_free]``.
        """
        a, b = self.ab({}, tuple(self.weights))
        best, _ = self._best([(start, None)], a, b)
        return best

    def _best(self, candidates, a, b, incumbent=None, runs=None):
        """The best run over ``candidates`` (the first best kept) and every run's status.

        ``incumbent``: an earlier run's ``(best, status)``, the one to beat.  A run beats another when
        its level, less its rows' excess violation (:func:`codesign.multistart.excess_violation`: 0
        unless it is only ``Solved_To_Acceptable_Level``), is higher by more than 1e-9.
        The runs are independent: they are shared out (:func:`codesign.parallel.run_all`, forked
        children), which returns them in the candidates' order, so the choice is the sequential one.
        ``runs``: the candidates' runs, already done (:func:`codesign.parallel.run_all`'s).
        """
        n = self.nlp.n_free
        best, held, statuses = None, -math.inf, []
        if runs is None:
            runs = run_all(self.nlp, [((x0, a, b), {"lam": lam}) for x0, lam in candidates])
        for ok, status, x, lam_g, fval, params in runs:
            statuses.append(status)
            if not ok:
                continue
            level = x[n] - excess_violation(self.nlp, status, x, params)
            if best is None or level > held + 1e-9:
                best, held = (x, lam_g, params), level
        if incumbent is not None:  # kept unless the candidates' best beats it
            (x, _, params), status = incumbent
            if best is None or held <= x[n] - excess_violation(self.nlp, status, x, params) + 1e-9:
                best = incumbent[0]
        return best, statuses

    def __call__(self, fixed, active, warm):
        nlp = self.nlp
        a, b = self.ab(fixed, active)
        if warm is None:
            # The GP's start first: if even it fails, the feasibility phase decides (infeasible, or a
            # point to restart from) before the other starts are spent; shared out, they start beside it
            # and are dropped unread should it fail (codesign.parallel.run_all's first_decides).
            # The hypercube's starts stop when lost in restoration (codesign.nlp._IPOPT_HYPERCUBE); the
            # variant is built here, before the runs are forked, so the children share it.
            nlp.hypercube_solver()
            runs = run_all(nlp, [((x0, a, b), {"lam": None, "hypercube": k > 0}) for k, x0 in enumerate(self.starts)],
                           first_decides=lambda run: run[0])
            best, statuses = self._best([(self.starts[0], None)], a, b, runs=runs[:1])
            if best is not None:
                best, more = self._best([(x0, None) for x0 in self.starts[1:]], a, b, incumbent=(best, statuses[0]),
                                        runs=runs[1:])
                statuses += more
            if best is None:
                raise _StageFailed(", ".join(sorted(set(statuses))))
            if best[0][nlp.n_free] < 0.0:
                raise _StageFailed("a weighted requirement cannot be met")
            self.stage_sensitivities = []
        else:
            best, _ = self._best([(warm[0], warm[1])], a, b)
            for tol in _HOLD_RETRY:
                if best is not None:
                    break
                a, b = self.ab(fixed, active, hold_tol=tol)
                best, _ = self._best([(warm[0], None)] + [(x0, None) for x0 in self.starts[:2]], a, b)
            if best is None:
                # The previous point meets every hold and puts each active row at
                # or above the previous level: keep it, fixing the rest there.
                x = warm[0]
                self.stage_sensitivities.append({})
                return Stage(float(x[nlp.n_free]), {r: 1.0 for r in active}, warm)
        x, lam_g, params = best
        share, sens = nlp.requirement_multipliers(x, lam_g, params)
        self.stage_sensitivities.append(sens)
        return Stage(float(x[nlp.n_free]), {r: share[r] for r in active}, (x, lam_g, params))


def _feasibility(nlp: CoDesignNLP, starts, hypercube=()):
    """max t with every requirement at ``ln m ≥ t``: t* ≥ 0 iff feasible (the feasibility phase).

    A start equal to an earlier one is not run again: IPOPT is deterministic, the
    same NLP from the same point ends at the same point.  ``hypercube``: per start, whether it is a
    Latin hypercube point, stopped when lost in IPOPT's restoration phase as in the first leximin
    stage (:data:`codesign.nlp._IPOPT_HYPERCUBE`); missing flags are False (the GP's start, a
    previous round's point: IPOPT's defaults).

    Returns the best ``(level, x, lam_g, params, lam_x, ends)``, or None when no start
    converged; ``ends`` holds the point every converged start ended at, in start order
    (the diagnosis asks its questions from each, :mod:`codesign.diagnosis`).
    """
    a, b = nlp.base_ab()
    for j in range(nlp.n_req):
        if nlp.real(j):
            a[j], b[j] = 1.0, 0.0
    flags = list(hypercube) + [False] * (len(starts) - len(hypercube))
    seen, capped = [], []
    for x0, flag in zip(starts, flags):
        if not any(np.array_equal(x0, y) for y in seen):
            seen.append(x0)
            capped.append(bool(flag))
    if any(capped):
        nlp.hypercube_solver()  # built before the runs are forked, so the children share it
    best, ends = None, []
    # The starts are independent: shared out over free cores (codesign.parallel), taken in start order.
    calls = [((x0, a, b), {"hypercube": True} if flag else {}) for x0, flag in zip(seen, capped)]
    for (ok, status, x, lam_g, fval, params), lam_x in run_all(nlp, calls, lam_x=True):
        if ok:
            ends.append(x)
        if ok and (best is None or x[nlp.n_free] > best[0]):
            best = (float(x[nlp.n_free]), x, lam_g, params, lam_x.copy())
    return None if best is None else best + (tuple(ends),)
