"""A duty cycle's bounds are parameters of the built NLP: tasks of one cycle that differ in them share a solver.

The reference is a solve of the same task with the NLP built afresh (the structure cache emptied), so the
shared solver is not on its side; the analysis checks the bound of the task itself.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from codesign import nlp_structure
from codesign.metrics import Design, evaluate
from codesign.nlp import CoDesignNLP
from codesign.optimize import solve
from codesign.spec import load_problem

TASK = Path(__file__).resolve().parents[1] / "problems" / "hopping_leg.yaml"


def _bounds(problem, **required):
    return replace(problem, requirements=tuple(replace(r, required=required[r.name]) if r.name in required else r
                                               for r in problem.requirements))


def test_a_duty_bound_changes_the_values_not_the_built_solver():
    base = load_problem(TASK)
    power = base.requirement("duty_power").required
    variant = _bounds(base, duty_power=0.9 * power, duty_tracking=0.12)
    nlp_structure.BUILT.clear()
    assert CoDesignNLP(variant).solver is CoDesignNLP(base).solver  # one nlpsol for both bounds
    shared = solve(variant)
    nlp_structure.BUILT.clear()  # the variant's own build
    fresh = solve(variant)
    assert shared.status == fresh.status == "optimal"
    for name, level in fresh.levels.items():
        assert math.isclose(shared.levels[name], level, rel_tol=1e-6, abs_tol=1e-8), name
    for key, value in fresh.analysis.design.to_dict().items():
        assert math.isclose(shared.analysis.design.to_dict()[key], value, rel_tol=1e-6), key
    # the variant's own bounds hold on an analysis of the shared solver's design
    again = evaluate(variant, Design.from_mapping(shared.analysis.design.to_dict()))
    assert again.metrics["duty_mean_power"] <= 0.9 * power * (1 + 1e-6)
    assert again.metrics["duty_tracking_error"] <= 0.12 * (1 + 1e-6)
    assert again.feasible
