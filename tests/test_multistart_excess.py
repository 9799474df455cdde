"""The multi-start's choice (``optimize._Stager._best``) discounts a merely acceptable point's infeasibility.

A run ``Solved_To_Acceptable_Level`` may violate its rows by more than IPOPT's ``constr_viol_tol``
and so reach a level above the true optimum; it must not win the stage for a gain within that
excess (the next stage would hold an unreachable level).  The check is on the NLP's own rows: a
solved point with its level pushed up by 5e-9 violates the weighted rows by about as much, which
``nlp_g`` measures independently of the rule.  A ``Solve_Succeeded`` run is chosen exactly as before.
"""

import numpy as np
import pytest

from codesign import optimize, stages
from codesign.nlp import CoDesignNLP
from codesign.sizing import size
from codesign.spec import load_problem

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


@pytest.fixture(scope="module")
def solved():
    problem = load_problem(PROTOTYPE)
    nlp = CoDesignNLP(problem)
    starts = optimize._starts(nlp, size(problem))
    stager = optimize._Stager(nlp, dict(problem.weights), starts)
    a, b = stager.ab({}, tuple(stager.weights))
    ok, status, x, lam_g, _, params = nlp.run(starts[0], a, b)
    assert ok, status
    return nlp, stager, a, b, (x, lam_g, params)


def _fake_runs(monkeypatch, runs):
    monkeypatch.setattr(stages, "run_all", lambda nlp, calls, **kw: runs[:len(calls)])  # where _Stager._best runs them


def _pushed(point, nlp, dt):
    x, lam_g, params = point
    up = x.copy()
    up[nlp.n_free] += dt
    return up, lam_g, params


def test_an_acceptable_point_above_the_optimum_by_its_own_violation_does_not_win(solved, monkeypatch):
    nlp, stager, a, b, point = solved
    x, lam_g, params = point
    up = _pushed(point, nlp, 5e-9)
    g = np.array(nlp.solver.get_function("nlp_g")(up[0], params)).ravel()
    assert np.max(nlp.lbg - g) > 2.5e-9  # the pushed level is not reached: its rows say so
    runs = [(True, "Solve_Succeeded", x, lam_g, 0.0, params), (True, "Solved_To_Acceptable_Level", *up[:2], 0.0, params)]
    _fake_runs(monkeypatch, runs)
    best, statuses = stager._best([(None, None)] * 2, a, b)
    assert best[0] is x and statuses == ["Solve_Succeeded", "Solved_To_Acceptable_Level"]
    # nor as the rest's best against the GP start's run
    _fake_runs(monkeypatch, runs[1:])
    best, _ = stager._best([(None, None)], a, b, incumbent=(point, "Solve_Succeeded"))
    assert best[0] is x


def test_succeeded_runs_are_chosen_as_before(solved, monkeypatch):
    nlp, stager, a, b, point = solved
    params = point[2]
    levels = [0.0, 0.6e-9, 1.5e-9, 2.7e-9, 2.0e-9]
    pts = [_pushed(point, nlp, d) for d in levels]
    runs = [(True, "Solve_Succeeded", p[0], p[1], 0.0, params) for p in pts]

    def old_rule(points):  # the rule before: the first best by more than 1e-9
        best = None
        for p in points:
            if best is None or p[0][nlp.n_free] > best[0][nlp.n_free] + 1e-9:
                best = p
        return best

    _fake_runs(monkeypatch, runs)
    best, _ = stager._best([(None, None)] * len(runs), a, b)
    assert best[0] is old_rule(pts)[0]
    # the GP start's run as the incumbent: the rest's best replaces it only when better by 1e-9
    for inc_dt in (0.0, 1.0e-9, 2.0e-9):
        inc = _pushed(point, nlp, inc_dt)
        _fake_runs(monkeypatch, runs)
        best, _ = stager._best([(None, None)] * len(runs), a, b, incumbent=(inc, "Solve_Succeeded"))
        rest = old_rule(pts)
        want = rest if rest[0][nlp.n_free] > inc[0][nlp.n_free] + 1e-9 else inc
        assert best[0] is want[0]
