"""The solve's screened first-stage multi-start against every start solved in full on a freshly
built NLP (the route before the screen), and the shared screen's choice on hand-made results."""

import math

import numpy as np
import pytest

from codesign import load_problem, multistart, optimize
from codesign import nlp as nlp_module

PROTOTYPE = "problems/mit_leglab_prototype.yaml"
KNEE = "problems/quadruped_knee.yaml"  # a start IPOPT finds infeasible
FULL = "problems/mit_leglab_full.yaml"  # starts at IPOPT's iteration limit, one infeasible


def _every_start_in_full(self, fixed, active, warm):
    """The first stage before the screen: the GP's start, then every other start solved in full."""
    if warm is not None:
        return _stager_call(self, fixed, active, warm)
    nlp = self.nlp
    a, b = self.ab(fixed, active)
    best, statuses = self._best([(self.starts[0], None)], a, b)
    if best is not None:
        rest, more = self._best([(x0, None) for x0 in self.starts[1:]], a, b)
        statuses += more
        if rest is not None and rest[0][nlp.n_free] > best[0][nlp.n_free] + 1e-9:
            best = rest
    if best is None:
        raise optimize._StageFailed(", ".join(sorted(set(statuses))))
    if best[0][nlp.n_free] < 0.0:
        raise optimize._StageFailed("a weighted requirement cannot be met")
    self.stage_sensitivities = []
    x, lam_g, params = best
    share, sens = nlp.requirement_multipliers(x, lam_g, params)
    self.stage_sensitivities.append(sens)
    return optimize.Stage(float(x[nlp.n_free]), {r: share[r] for r in active}, (x, lam_g, params))


_stager_call = optimize._Stager.__call__


def _solve(problem, monkeypatch, calls):
    monkeypatch.setattr(nlp_module, "_BUILT", {})  # a fresh build: no grid refined by an earlier solve
    calls.clear()
    return optimize.solve(problem)


@pytest.mark.parametrize("path", [PROTOTYPE, KNEE, FULL])
def test_screened_first_stage_gives_the_solve_of_every_start_in_full(path, monkeypatch):
    problem = load_problem(path)
    calls = []
    run = nlp_module.CoDesignNLP.run

    def counted(self, *args, **kwargs):
        calls.append(bool(kwargs.get("screen")))
        return run(self, *args, **kwargs)

    monkeypatch.setattr(nlp_module.CoDesignNLP, "run", counted)
    screened = _solve(problem, monkeypatch, calls)
    screens, full_screened = sum(calls), len(calls) - sum(calls)
    monkeypatch.setattr(optimize._Stager, "__call__", _every_start_in_full)
    full = _solve(problem, monkeypatch, calls)
    assert sum(calls) == 0 and screens > 0 and full_screened < len(calls)  # the screen replaced full solves
    assert screened.status == full.status == "optimal"
    mine, theirs = screened.analysis.design.to_dict(), full.analysis.design.to_dict()
    assert mine.keys() == theirs.keys()
    for key in theirs:
        assert math.isclose(mine[key], theirs[key], rel_tol=1e-9, abs_tol=0.0), key
    assert screened.levels.keys() == full.levels.keys()
    for name, level in full.levels.items():
        assert math.isclose(screened.levels[name], level, rel_tol=1e-9, abs_tol=1e-12), name


def _fake(levels, screens):
    """``full``/``screen`` over start indices: the full solve's level (None: failed), the screen's."""
    solved = []

    def full(i):
        solved.append(i)
        return None if levels[i] is None else (i, levels[i])

    def screen(i):
        ok, level = screens[i]
        return ok, "Solve_Succeeded" if ok else "Infeasible_Problem_Detected", np.array([level])

    return full, screen, solved


def test_best_start_solves_in_full_only_where_the_screen_may_beat_the_best():
    levels = [1.0, 0.5, 2.0, 1.0 + 1e-12, None, 3.0]
    screens = [(True, 1.0), (True, 0.5), (True, 1.9), (True, 1.0 + 1e-5), (False, 9.0), (True, 2.0)]
    full, screen, solved = _fake(levels, screens)
    got = multistart.best_start(range(6), full, screen, lambda r: r[1], 0, improve=1e-9)
    assert got == (2, 2.0)
    assert solved == [0, 2]  # 1 lower, 3 a tie, 4 infeasible, 5 not above 2.0 by the margin
    # The first start failing: every start in full, as without the screen.
    levels[0] = None
    full, screen, solved = _fake(levels, screens)
    got = multistart.best_start(range(6), full, screen, lambda r: r[1], 0)
    assert got == (2, 2.0) and solved == [0, 1, 2]
