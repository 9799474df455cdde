"""The batched box check (:mod:`codesign.robust_batch`) against the one-at-a-time route.

Each point's margins by :func:`codesign.robust.margins_each` (one :func:`codesign.metrics.evaluate` per
built plant, ``numpy.polynomial`` root finding) are the reference; the batched arrays must give the same
figures to rounding and the same worst point per requirement.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from codesign import robust, robust_batch, robust_front
from codesign.spec import parse_problem

ROOT = Path(__file__).resolve().parents[1]
KNEE = ROOT / "problems" / "quadruped_knee_toleranced.yaml"
#: A design near the task's robust optimum and the task's own stiff baseline.
DESIGNS = [
    {"spring_rate": 909.09e3, "piston_area": 1.7361e-4, "valve_rated_flow": 1.3333e-4, "kappa": 3.2523, "I": 0.66539},
    {"spring_rate": 1e6, "piston_area": 1.8e-4, "valve_rated_flow": 8.333e-5, "kappa": 2.0, "I": 0.3},
    # a loose loop (high gain, large integral zero): unstable on part of the box
    {"spring_rate": 2e5, "piston_area": 3e-4, "valve_rated_flow": 1.2e-4, "kappa": 60.0, "I": 8.0},
]


def _task(**changes):
    data = yaml.safe_load(KNEE.read_text())
    for key, value in changes.items():
        if value is None:
            data.get("requirements", {}).pop(key, None)
            data.get("design", {}).pop(key, None)
            data["objective"]["weights"].pop(key, None)
        else:
            data.setdefault("requirements", {})[key] = value
    return parse_problem(data, "knee", base=KNEE.parent)


def _values(problem, design):
    values = problem.baseline_values()
    values.update(design)
    return values


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("variant", ["as written", "objective rows", "no power, no sensor, no impedance",
                                     "no force bandwidth"])
def test_batched_margins_match_the_one_at_a_time_route(design, variant):
    if variant == "no power, no sensor, no impedance":
        problem = _task(power=None, impedance=None, force_resolution=None, sensor_resolution=None)
    elif variant == "no force bandwidth":  # the closed-loop bandwidth is then not computed
        problem = _task(force_bandwidth=None)
    else:
        problem = _task()
    if variant == "objective rows":
        problem = robust_front._augmented(problem, ("large_force_bandwidth", "impedance", "force_bandwidth",
                                                    "hydraulic_power"))
    values = _values(problem, design)
    pts = robust.box_points(problem, 150, seed=7)
    each = robust.margins_each(problem, values, pts)
    fast = robust_batch.margins(problem, values, pts)
    assert fast is not None and fast.shape == each.shape
    np.testing.assert_array_equal(fast, each)  # the same arithmetic: equal to the last bit
    # the batched worst point of each requirement is a worst point of the reference (the box has exact
    # ties, e.g. vertices apart only in the supply pressure)
    for j in range(each.shape[1]):
        assert each[int(np.argmin(fast[:, j])), j] <= each[:, j].min() * (1.0 + 1e-12)
    # margins_at takes the batched route here
    np.testing.assert_array_equal(robust.margins_at(problem, values, pts), fast)


@pytest.mark.parametrize("variant", ["as written", "objective rows"])
def test_several_designs_checked_together_are_each_checked_alone(variant):
    """A front's point checks in one batch (margins_many) against margins of each design alone."""
    problem = _task()
    if variant == "objective rows":
        problem = robust_front._augmented(problem, ("large_force_bandwidth", "impedance"))
    designs = [_values(problem, d) for d in DESIGNS]
    pts = robust.box_points(problem, 40, seed=9)
    together = robust_batch.margins_many(problem, designs, pts)
    assert together is not None and len(together) == len(designs)
    for got, values in zip(together, designs):
        np.testing.assert_array_equal(got, robust_batch.margins(problem, values, pts))
    for got, values in zip(robust.margins_at_many(problem, designs, pts), designs):
        np.testing.assert_array_equal(got, robust.margins_at(problem, values, pts))
    # the objective values too, as the front reads them
    objectives = ("large_force_bandwidth", "impedance")
    base = _task()
    for (rm, ov), values in zip(robust_front.worst_objectives_many(base, designs, objectives, pts), designs):
        rm1, ov1 = robust_front.worst_objectives(base, values, objectives, pts)
        np.testing.assert_array_equal(rm, rm1)
        np.testing.assert_array_equal(ov, ov1)


def test_several_completed_plants_are_left_to_the_one_at_a_time_route():
    problem = _task()
    designs = [_values(problem, d) | {"rod_diameter": 0.006} for d in DESIGNS[:2]]
    pts = robust.box_points(problem, 2)
    assert robust_batch.margins_many(problem, designs, pts) is None
    for got, values in zip(robust.margins_at_many(problem, designs, pts), designs):
        np.testing.assert_array_equal(got, robust.margins_each(problem, values, pts))


def test_the_completed_plant_is_left_to_the_one_at_a_time_route():
    problem = _task()
    values = _values(problem, DESIGNS[0]) | {"rod_diameter": 0.006}
    assert not robust_batch.supported(problem, values)
    assert robust_batch.margins(problem, values, robust.box_points(problem, 3)) is None
    assert robust_batch.margins(replace(problem, scenarios=({"spring_rate": 0.5},)), _values(problem, DESIGNS[0]),
                                np.zeros((1, len(problem.tolerances)))) is None


SPRING = ROOT / "problems" / "springs" / "dual_rate_spring.yaml"


@pytest.mark.parametrize("smooth, dense", [(True, False), (False, True)])
def test_a_nonlinear_springs_operating_forces_match_one_evaluate_each(monkeypatch, smooth, dense):
    """analyze_profile's batched plants (every operating force at once) against one evaluate per plant."""
    from codesign import springs_solve
    from codesign.spec import load_problem

    problem = load_problem(SPRING)
    rng = np.random.default_rng(3)
    for _ in range(4):
        values = {"supply_pressure": 7e6, "valve_time_constant": 1 / (2 * np.pi * 100),
                  "valve_rated_flow": float(rng.uniform(1e-5, 3e-4)), "piston_area": float(rng.uniform(1e-4, 1e-3)),
                  "kappa": float(np.exp(rng.uniform(-2, 4))), "I": float(np.exp(rng.uniform(-4, 2))),
                  "soft_rate": float(rng.uniform(5e3, 5e5)), "stiff_rate": float(rng.uniform(5e5, 5e6)),
                  "transition_force": float(rng.uniform(50, 1500))}
        assert robust_batch.plants_supported(problem, [values])  # the batched route is the one taken
        fast = springs_solve.analyze_profile(problem, values, smooth=smooth, dense=dense)
        with monkeypatch.context() as m:
            m.setattr("codesign.robust_batch.plants_supported", lambda *a: False)
            each = springs_solve.analyze_profile(problem, values, smooth=smooth, dense=dense)
        assert fast.per_force == each.per_force  # every (force, Margin), to the last bit
        assert fast.worst_force == each.worst_force


def test_roots_found_together_are_each_stacks_own():
    """Stacks of polynomials of several widths (padded with zeros) and upper ends, their roots found in one
    call, against one call per stack: the same (row, root) pairs to the last bit."""
    rng = np.random.default_rng(4)
    stacks = [rng.normal(size=(7, 4)), rng.normal(size=(5, 6)), rng.normal(size=(6, 2))]
    stacks[1][2, 4:] = 0.0  # a row whose own degree is lower (trailing zeros, as polyroots trims)
    stacks[0][3] = [1.0, -3.0, 3.0, -1.0]  # a triple root at 1
    uppers = [math.inf, rng.uniform(0.5, 3.0, size=5), 2.0]
    together = robust_batch._positive_roots_of(stacks, uppers)
    assert all(len(rows) > 0 for rows, _ in together)
    for c, u, (rows, x) in zip(stacks, uppers, together):
        want_rows, want_x = robust_batch._positive_roots(c, u)
        got = sorted(zip(rows.tolist(), x.tolist()))
        assert got == sorted(zip(want_rows.tolist(), want_x.tolist()))
