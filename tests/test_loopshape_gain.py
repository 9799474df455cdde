"""The gain margin of the paper's loop alone (:func:`codesign.loopshape.gain_margin_db`) against the whole
loop-shape analysis (:func:`codesign.loopshape.loop_shape`), and the tolerance scenarios' metrics that use it.

On a scenario of a toleranced task in the paper's model, :func:`codesign.metrics._instance_metrics` takes
the dynamic figures from the exact polynomial analysis and, of the loop shape, only the gain margin; the
reference here is the route it replaced: the whole :func:`~codesign.loopshape.loop_shape` of the instance,
its figures overwritten by :func:`codesign.metrics._ideal_metrics`'.  Equal means equal to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from codesign import loopshape, metrics, plant, robust, scenarios
from codesign.spec import load_problem

KNEE = Path(__file__).resolve().parents[1] / "problems" / "quadruped_knee_toleranced.yaml"


def _loops(n, seed):
    rng = np.random.default_rng(seed)
    for i in range(n):
        kappa, I, V = 10 ** rng.uniform(-1.5, 2.5), 10 ** rng.uniform(-2.5, 1.5), 10 ** rng.uniform(-1.5, 2.5)
        if i % 3 == 0:  # the integral zero at the valve's pole: the phase sits at −180° over a band
            I = (1.0 / V) * (1.0 + rng.uniform(-1e-3, 1e-3))
        yield kappa, I, V, 10 ** rng.uniform(-2, 1)


def test_the_gain_margin_alone_is_the_loop_shapes():
    for kappa, I, V, band in _loops(200, 3):
        whole = loopshape.loop_shape(kappa, I, V, {}, band)
        assert loopshape.gain_margin_db(kappa, I, V) == whole.gain_margin_db


def _reference(problem, values):
    """An instance's metrics by the whole loop shape, overwritten by the exact polynomial figures."""
    power, impedance = problem.requirement("power"), problem.requirement("impedance")
    static = plant.static_expressions(values["spring_rate"], values["piston_area"], values["supply_pressure"],
                                      values["valve_rated_flow"], values["valve_time_constant"],
                                      power.point_force if power else 0.0, values.get("sensor_resolution", math.nan))
    omega_o, V = float(static["omega_o"]), float(static["V"])
    band = (impedance.band if impedance else omega_o) / omega_o
    shape = loopshape.loop_shape(values["kappa"], values["I"], V, {}, band)
    ideal = metrics._ideal_metrics(problem, metrics.Design.from_mapping(values))
    return {**ideal, "gain_margin_db": shape.gain_margin_db, "passivity_index": shape.passivity_index,
            "hydraulic_stiffness": math.inf, "oil_resonance": None}


@pytest.mark.parametrize("design", [
    {"spring_rate": 909.09e3, "piston_area": 1.7361e-4, "valve_rated_flow": 1.3333e-4, "kappa": 3.2523, "I": 0.66539},
    {"spring_rate": 2e5, "piston_area": 3e-4, "valve_rated_flow": 1.2e-4, "kappa": 60.0, "I": 8.0},
])
def test_a_scenarios_metrics_are_the_whole_loop_shapes(design):
    knee = load_problem(KNEE)
    coords = tuple(robust._coords(knee, row) for row in robust.box_points(knee, 4, seed=1))
    problem = replace(knee, scenarios=coords)
    values = knee.baseline_values()
    values.update(design)
    insts = scenarios.instances(problem, values)
    assert len(insts) == len(coords)
    for inst in insts:
        got = metrics._instance_metrics(problem, inst.values, inst.name)
        for key, value in _reference(problem, inst.values).items():
            assert got[key] == value or (value is None and got[key] is None), key
    # and the analysis over the scenarios: the worst gain margin of the instances' whole loop shapes
    worst = min(_reference(problem, inst.values)["gain_margin_db"] for inst in insts)
    assert metrics.evaluate(problem, metrics.Design.from_mapping(values)).metrics["gain_margin_db"] == worst


def _values_reference(kappa, I, V, groups, kinds, W):
    """The polished functions from the whole response (T, Z/k_s, L), kind by kind."""
    T, Z, L = loopshape.response(kappa, I, V, groups, W)
    fns = {loopshape._T2: lambda m: np.abs(T[m]) ** 2 - 0.5, loopshape._LNL2: lambda m: np.log(np.abs(L[m]) ** 2),
           loopshape._IML: lambda m: L[m].imag / np.abs(L[m]), loopshape._Z2: lambda m: np.abs(Z[m]) ** 2,
           loopshape._PASS: lambda m: loopshape._index(Z[m], W[m])}
    out = np.empty(len(W))
    for kind, fn in fns.items():
        m = kinds == kind
        if m.any():
            out[m] = fn(m)
    return out


@pytest.mark.parametrize("groups", [{}, {"Wv": 30.0, "zv": 0.2, "th": 0.08, "td": 0.015, "r": 0.95, "Wh": 50.0, "zh": 0.1},
                                    {"th": 0.05, "td": 0.01}])
def test_the_polished_functions_are_the_whole_responses(groups):
    """:func:`codesign.loopshape._values` computes only what its kinds need: the same numbers, also on
    one-element arrays (where numpy's in-place complex product rounds otherwise than on longer ones)."""
    rng = np.random.default_rng(5)
    kappa, I, V = 2.0, 0.3, 4.4
    for n in (1, 2, 3, 17, 160):
        W = np.exp(rng.uniform(-5.0, 8.0, n))
        for kinds in ([loopshape._T2], [loopshape._LNL2], [loopshape._IML], [loopshape._T2, loopshape._LNL2,
                      loopshape._IML], [loopshape._Z2], [loopshape._PASS], [loopshape._T2, loopshape._Z2, loopshape._PASS]):
            k = rng.choice(np.array(kinds), n)
            got = loopshape._values(kappa, I, V, groups, k, W)
            want = _values_reference(kappa, I, V, groups, k, W)
            assert np.array_equal(got, want, equal_nan=True), (n, kinds)
