"""The GPs kept per structure (cvxpy DPP, codesign.gp_cache) against fresh plain-number GPs.

Every comparison re-solves a kept GP that was last loaded with *another* problem's numbers
(the catalog's and the sweep's use), and compares it with the same problem's GPs built afresh
with plain numbers and not kept (``gp_cache.PARAMETRIC = False``): the same verdict, windows,
levels and start.  Where the leximin leaves a direction free (random tasks), the start is not
unique; there both starts are checked to reach the same static levels, by the formulas here.
"""

import math
from pathlib import Path

import pytest
from random_tasks import random_tasks

from codesign import SpecError, gp_cache, load_problem, parse_problem
from codesign.catalog import Candidate, ValvePart, _variant, load_springs
from codesign.sizing import size

SHIPPED = sorted(str(p) for p in Path("problems").glob("*.yaml"))
REL = 1e-6


def _rel(a, b):
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def _fresh(problem):
    """The sizing with every GP built afresh from plain numbers."""
    saved = gp_cache.PARAMETRIC
    gp_cache.PARAMETRIC = False
    try:
        return size(problem)
    finally:
        gp_cache.PARAMETRIC = saved


def _kept(problem, other):
    """The sizing from the kept GPs, last loaded with ``other``'s numbers."""
    size(other)
    return size(problem)


def _same(a, b, start=True):
    assert a.feasible == b.feasible and a.status == b.status
    assert a.windows.keys() == b.windows.keys()
    for k, (lo, hi) in a.windows.items():
        assert _rel(lo, b.windows[k][0]) < REL and _rel(hi, b.windows[k][1]) < REL, k
    assert a.levels.keys() == b.levels.keys()
    for k, v in a.levels.items():
        assert abs(v - b.levels[k]) < REL, k
    if start:
        for k, v in a.start.items():
            assert _rel(v, b.start[k]) < REL, k


def _other(problem, factor=1.3):
    """The same structure with other numbers: every free range moved, every requirement scaled."""
    from dataclasses import replace

    params = tuple(replace(p, lower=p.lower * factor, upper=p.upper * factor) if not p.fixed else
                   replace(p, lower=p.value * factor, upper=p.value * factor) for p in problem.parameters)
    reqs = tuple(replace(r, required=r.required / factor) for r in problem.requirements)
    return replace(problem, parameters=params, requirements=reqs)


@pytest.mark.parametrize("path", SHIPPED)
def test_kept_gp_equals_a_fresh_plain_one_on_the_shipped_tasks(path):
    problem = load_problem(path)
    _same(_kept(problem, _other(problem)), _fresh(problem))


def test_catalog_candidates_reuse_one_gp_and_equal_fresh_ones():
    """Fixed spring rates and valves are numbers of one structure: one kept GP each, same answers."""
    problem = load_problem("problems/mit_leglab_parts.yaml")
    springs = load_springs("problems/catalogs/die_springs_iso10243.yaml")[:3]
    valves = [ValvePart("V-a", 3.8e-3 / 60, 7e6, 2 * math.pi * 160), ValvePart("V-b", 9.5e-3 / 60, 7e6, 2 * math.pi * 90)]
    candidates = [Candidate(s, n, v) for s in springs for n in (1, 3) for v in valves]
    size(_variant(problem, candidates[-1]))
    kept = len(gp_cache._CACHE)
    verdicts = set()
    for c in candidates:
        variant = _variant(problem, c)
        got, want = size(variant, windows=False), _fresh(variant)
        verdicts.add(got.feasible)
        assert got.feasible == want.feasible
        assert got.levels.keys() == want.levels.keys()
        for k, v in got.levels.items():
            assert abs(v - want.levels[k]) < REL
        for k, v in got.start.items():
            assert _rel(v, want.start[k]) < REL
        full = size(variant)
        _same(full, want)
    assert verdicts == {True, False}  # the kept GPs also answer 'infeasible' (their status checked)
    assert len(gp_cache._CACHE) <= kept + 2  # stages a new candidate's multipliers may ask for; no rebuilds


def _static_levels(problem, start):
    """ln(margin) of each static requirement at ``start``, from the model's formulas."""
    k_s, A, P_s = start["spring_rate"], start["piston_area"], start["supply_pressure"]
    Q_o = start["valve_rated_flow"]
    out = {}
    for r in problem.requirements:
        if r.name == "force":
            rod = problem.parameter("rod_diameter")
            area = A - (math.pi * rod.lower**2 / 4 if rod is not None else 0.0)
            m = P_s * area / r.required
        elif r.name == "speed":
            m = Q_o / A / r.required
        elif r.name == "power":
            m = Q_o / (A * r.required) * math.sqrt(max(1.0 - r.point_force / (P_s * A), 0.0))
        elif r.name == "large_force_bandwidth":
            m = k_s * Q_o / (P_s * A**2) / r.required
        elif r.name == "force_resolution":
            m = r.required / (k_s * start["sensor_resolution"])
        elif r.name == "spring_travel":
            m = r.required / (P_s * A / k_s)
        else:
            continue
        out[r.name] = math.log(m) if m > 0 else -math.inf
    return out


def test_kept_gp_equals_a_fresh_plain_one_on_random_tasks():
    tasks = []
    for task in random_tasks(24, seed=5):
        try:
            tasks.append(parse_problem(task, source="random.yaml"))
        except SpecError:  # a task the parser refuses is not this test's subject
            pass
    assert len(tasks) >= 15
    feasible = 0
    for problem in tasks:
        got, want = _kept(problem, _other(problem)), _fresh(problem)
        _same(got, want, start=False)
        if not got.feasible:
            continue
        feasible += 1
        # Where the leximin fixes every weighted level but leaves a direction free, the two forms may
        # stop at different points of the optimal set: the same static levels, every static requirement met.
        weights = dict(problem.weights)
        a, b = _static_levels(problem, got.start), _static_levels(problem, want.start)
        for name, lvl in a.items():
            if name in got.levels:  # at least its level (more where a stage was capped or cut short)
                w = weights.get(name, 1.0)
                assert lvl / w > got.levels[name] - 1e-5 and b[name] / w > want.levels[name] - 1e-5, name
            assert lvl > -1e-6 and b[name] > -1e-6, name
        if got.levels:  # the first level is reached exactly, by both
            first = min(got.levels.values())
            for levels in (a, b):
                reached = min(levels[n] / weights.get(n, 1.0) for n in got.levels)
                assert abs(reached - first) < 1e-5
    assert feasible >= 8


@pytest.mark.parametrize("path", ["problems/mit_leglab_prototype.yaml", "problems/mit_leglab_parts.yaml"])
def test_a_kept_gp_answers_bit_for_bit_as_a_fresh_build(path):
    """Solved cold, a kept GP's answer does not depend on what it was last loaded with."""
    problem = load_problem(path)
    gp_cache.clear()
    fresh = size(problem)
    for factor in (0.8, 1.3):
        size(_other(problem, factor))
    again = size(problem)
    assert again == fresh
