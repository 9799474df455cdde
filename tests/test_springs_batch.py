"""The spring search's batched evaluations against the one-at-a-time ones they replace.

``rows_many`` against ``rows`` at each point, and :func:`codesign.springs_jacobian.slsqp_jacobian`
against SciPy's own two-point ``approx_derivative`` called as SLSQP calls it without a ``jac``
(one point after another): equal to the last bit, so SLSQP's path is unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize._constraints import old_bound_to_new
from scipy.optimize._numdiff import approx_derivative
from scipy.optimize._slsqp_py import _epsilon

from codesign.spec import load_problem
from codesign.springs_jacobian import slsqp_jacobian
from codesign.springs_solve import _LEVEL_CAP, _Search

TASK = Path(__file__).resolve().parents[1] / "problems" / "springs" / "dual_rate_spring.yaml"


def test_batched_rows_and_jacobian_equal_slsqps_own():
    search = _Search(load_problem(TASK))
    names = search.names
    held, active = {names[0]: 0.5}, set(names[1:3])
    rng = np.random.default_rng(5)
    nf = len(search.free)
    bounds = [(0.0, 1.0)] * nf + [(-30.0, _LEVEL_CAP)]
    fun = lambda z: search.rows(z, held, active)
    jac = slsqp_jacobian(fun, lambda zs: search.rows_many(zs, held, active), bounds)
    # interior points, and one on the upper bounds (the steps turn inwards there)
    points = [np.append(rng.random(nf), rng.uniform(-1, 1)) for _ in range(3)] + [np.append(np.ones(nf), _LEVEL_CAP)]
    for z, got in zip(points, search.rows_many(points, held, active)):
        np.testing.assert_array_equal(got, search.rows(z, held, active))
    for z in points:
        own = approx_derivative(fun, z, method="2-point", abs_step=_epsilon, bounds=old_bound_to_new(bounds))
        np.testing.assert_array_equal(jac(z), own)


def _fresh(search, us):
    """The analyses at ``us`` computed anew, as the search made them before it kept them."""
    from codesign.springs_analysis import analyze_profiles

    return analyze_profiles(search.problem, [search.values_of(u) for u in us], smooth=True, dense=False,
                            extra=search.extra)


def _figures(a):
    return {n: [(F, m.margin) for F, m in pairs] for n, pairs in a.per_force.items()}


def test_kept_analyses_are_fresh_ones_and_follow_the_added_forces():
    search = _Search(load_problem(TASK))
    rng = np.random.default_rng(11)
    us = [rng.random(len(search.free)) for _ in range(3)]
    first = search.analyses(us)
    again = search.analyses([us[1], us[0].copy(), us[2]])  # repeats (a copy: the same numbers)
    assert again[0] is first[1] and again[1] is first[0] and search.analyses.computed == 3
    for got, u in zip(first, us):
        assert _figures(got) == _figures(_fresh(search, [u])[0])
    # an added operating force changes the analysis: nothing kept from before it
    name = search.names[0]
    search.extra[name] = (0.5 * first[0].worst_force[name] + 1.0,)
    after = search.analyses(us[:1])
    assert search.analyses.computed == 4
    assert _figures(after[0]) == _figures(_fresh(search, us[:1])[0])


def test_an_slsqp_run_with_kept_analyses_is_the_run_without():
    problem = load_problem(TASK)
    search, plain = _Search(problem), _Search(problem)
    made = []

    def every(us):  # every evaluation computed, as before
        made.extend(us)
        return _fresh(plain, us)

    plain.analyses = every
    active = tuple(search.weights)
    u0 = np.full(len(search.free), 0.5)
    got, want = search.run(u0, {}, active), plain.run(u0, {}, active)
    np.testing.assert_array_equal(got.x, want.x)
    assert (got.status, got.nit, got.nfev) == (want.status, want.nit, want.nfev)
    assert search.analyses.computed < len(made)


def test_the_linear_comparison_without_relaxations_is_the_diagnosed_ones():
    """linear_comparison skips the relaxations of an infeasible linear spring: its numbers are those of
    the full solve with its diagnosis (the route it replaced)."""
    import math

    from codesign.optimize import solve
    from codesign.springs_solve import _FLOOR, linear_comparison, linear_problem

    problem = load_problem(TASK)
    got = linear_comparison(problem)
    sol = solve(linear_problem(problem))  # with the diagnosis, as before
    assert sol.status == got["status"] == "infeasible" and got["leximin"] == "infeasible"
    assert got["spring_rate"] == sol.analysis.design.spring_rate
    logs = [math.log(m.margin) if m.margin and m.margin > 0 else _FLOOR for m in sol.analysis.requirements.values()]
    assert got["closest_smallest_log_margin"] == min(logs)


def test_operating_force_margins_against_a_plant_per_force():
    """analyze_profile (one plant per rate, one Margin per rate) against a plant built and evaluated for
    every (requirement, force) pair on its own: the same figures to the last bit."""
    from codesign import springs
    from codesign.metrics import Design, evaluate, margin_of
    from codesign.springs_analysis import _forces_for, analyze_profile

    problem = load_problem(TASK)
    search = _Search(problem)
    rng = np.random.default_rng(21)
    for smooth, dense in ((True, False), (False, True)):
        values = search.values_of(rng.random(len(search.free)))
        got = analyze_profile(problem, values, smooth=smooth, dense=dense)
        profile = springs.profile_of(problem, values)
        at_zero = dict(values, spring_rate=profile.stiffness(0.0, smooth))
        for r in problem.requirements:
            if r.metric == "spring_travel":
                continue
            want = []
            for F in _forces_for(problem, at_zero, profile, r, {}, dense):
                plant = springs.design_at_force(at_zero, profile, F, smooth)
                names = {k: v for k, v in plant.items() if k in Design.__dataclass_fields__}
                metric = evaluate(problem, Design.from_mapping(names)).metrics[r.metric]
                want.append((F, margin_of(r, metric)))
            assert got.per_force[r.name] == tuple(want), r.name
