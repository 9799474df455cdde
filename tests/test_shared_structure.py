"""The report's front and its spring window on one built NLP (issue 17).

The front's NLP carries the window's two virtual rows (inactive) and the window's the front's
objective rows, so the two share one structure (:mod:`codesign.nlp_structure`).  Checked
against the separate structures each had before (``SHARE_ROWS`` off, every NLP built afresh):
the same window and the same front to the solver's tolerance; and against a fresh build of the
shared structure itself, bit for bit.
"""

import math
from pathlib import Path

import pytest

from codesign import load_problem, nlp_structure, optimize
from codesign.review import fronts

PROTOTYPE = Path("problems/mit_leglab_prototype.yaml").resolve()
KNEE = Path("problems/quadruped_knee.yaml").resolve()


def _fresh(monkeypatch, share: bool):
    """No built solver to reuse and no window remembered; the rows shared or not."""
    monkeypatch.setattr(nlp_structure, "BUILT", {})
    from codesign import nlp as nlp_module

    monkeypatch.setattr(nlp_module, "_BUILT", nlp_structure.BUILT)
    from codesign import window

    monkeypatch.setattr(window, "_WINDOW_CACHE", {})
    monkeypatch.setattr(nlp_structure, "SHARE_ROWS", share)


def _report_numbers(solution):
    through, plain = fronts(solution)
    window = optimize.spring_window(solution.problem, solution.analysis, solution.sizing)
    return through, plain, window


def _same_window(a, b, rel):
    assert math.isclose(a.lower, b.lower, rel_tol=rel) and math.isclose(a.upper, b.upper, rel_tol=rel)
    assert dict(a.binding) == dict(b.binding)
    assert a.exact == b.exact


def _same_front(a, b, rel):
    if a is None or b is None:
        assert a is None and b is None
        return
    assert len(a.points) == len(b.points)
    for p, q in zip(a.points, b.points):
        assert all(math.isclose(x, y, rel_tol=rel) for x, y in zip(p.values, q.values))
    assert math.isclose(a.hypervolume, b.hypervolume, rel_tol=rel)
    assert a.recommended == b.recommended


@pytest.mark.parametrize("task", [PROTOTYPE, KNEE], ids=["prototype", "knee"])
def test_front_and_window_share_one_build_and_agree_with_separate_builds(task, monkeypatch):
    problem = load_problem(task)
    _fresh(monkeypatch, share=False)
    solution = optimize.solve(problem)
    builds_solve = len(nlp_structure.BUILT)
    separate = _report_numbers(solution)
    assert len(nlp_structure.BUILT) == builds_solve + 2  # the front's and the window's structures

    _fresh(monkeypatch, share=True)
    again = optimize.solve(problem)
    assert again.leximin == solution.leximin  # the solve's own NLP is untouched, bit for bit
    assert len(nlp_structure.BUILT) == builds_solve
    shared = _report_numbers(again)
    assert len(nlp_structure.BUILT) == builds_solve + 1  # one structure for the front and the window
    _same_front(shared[0], separate[0], 1e-6)
    _same_front(shared[1], separate[1], 1e-6)
    _same_window(shared[2], separate[2], 1e-7)


def test_window_on_the_fronts_solver_is_a_fresh_build_of_it(monkeypatch):
    """The window computed on the front's built solver (after the front) against the window computed
    first, on a fresh build of the same structure: bit for bit."""
    problem = load_problem(PROTOTYPE)
    _fresh(monkeypatch, share=True)
    solution = optimize.solve(problem)
    first = optimize.spring_window(problem, solution.analysis, solution.sizing)
    _fresh(monkeypatch, share=True)
    fronts(solution)
    after = optimize.spring_window(problem, solution.analysis, solution.sizing)
    assert (first.lower, first.upper) == (after.lower, after.upper)
    assert dict(first.ends) == dict(after.ends)
    assert dict(first.binding) == dict(after.binding)
