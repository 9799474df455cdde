"""A cold first leximin stage whose GP start is solved at a negative level still runs the Latin
hypercube's eight starts before it hands the task to the feasibility phase (codesign.stages._Stager):
on the completed plant with an 80 Hz valve the GP's start meets no design while hypercube starts do
(each checked here on its own), and the solve must take the best of those, not pay for the
feasibility phase and a second first stage from every start (a fresh-clone comparison found that
route 1.5-2.3 times slower on such tasks, for the same optimum).
"""

from __future__ import annotations

from pathlib import Path

import yaml

from codesign import optimize, parse_problem, size, solve
from codesign.nlp import CoDesignNLP
from codesign.optimize import _starts
from codesign.stages import _Stager

FULL = Path("problems/mit_leglab_full.yaml")


def test_a_negative_gp_start_does_not_send_a_feasible_task_to_the_feasibility_phase(monkeypatch):
    data = yaml.safe_load(FULL.read_text(encoding="utf-8"))
    data["design"]["valve_bandwidth"] = "80 Hz"
    problem = parse_problem(data, source="slow_valve.yaml", base=FULL.parent)
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))
    stager = _Stager(nlp, dict(problem.weights), starts)
    levels = []
    for x0 in starts:  # until a hypercube start meets a design
        got = stager.first_level(x0)
        levels.append(None if got is None else float(got[0][nlp.n_free]))
        if len(levels) > 1 and levels[-1] is not None and levels[-1] >= 0.0:
            break
    assert levels[0] is not None and levels[0] < 0.0  # the GP's start: solved, meeting no design
    assert levels[-1] is not None and levels[-1] >= 0.0 and len(levels) > 1  # a hypercube start meets one
    asked = []
    real = optimize._feasibility
    monkeypatch.setattr(optimize, "_feasibility", lambda *a, **k: asked.append(1) or real(*a, **k))
    solution = solve(problem)
    assert solution.status == "optimal" and not asked
