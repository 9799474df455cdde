"""Pareto fronts: an analytic front, non-dominance and feasibility re-checked independently,
the front against an independent optimizer, warm points against cold solves on a fresh NLP,
the report's plain front against the multi-started one, hypervolume against inclusion–exclusion."""

import csv
import itertools
import json
import math
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import yaml

import independent as ind
from codesign import load_problem, parse_problem
from codesign.pareto import hypervolume, nondominated, pareto_front

PROTOTYPE = "problems/mit_leglab_prototype.yaml"

TOY = {
    "name": "toy: bandwidth against hydraulic power",
    "requirements": {"force": "1000 N", "force_resolution": "1 N"},
    "design": {
        "supply_pressure": {"min": "5 MPa", "max": "20 MPa"},
        "valve_rated_flow": {"min": "2 L/min", "max": "10 L/min"},
        "valve_bandwidth": "300 Hz",
        "sensor_resolution": "2 um",
        "spring_rate": {"min": "10 kN/m", "max": "2 MN/m"},
        "piston_area": {"min": "0.3 cm^2", "max": "5 cm^2"},
        "kappa": {"min": 0.1, "max": 100},
        "I": {"min": 0.01, "max": 10},
    },
    "pareto": {"objectives": ["large_force_bandwidth", "hydraulic_power"], "points": 12},
}


def test_toy_front_is_the_analytic_line():
    """ω_o = k_s P_s Q_o/(P_s A)² ≤ (F_res/δ) P_s Q_o / F²: the force and resolution bounds bind,
    so along the front ω_o/(P_s Q_o) = F_res/(δ F²), from the least to the most hydraulic power."""
    front = pareto_front(parse_problem(TOY))
    c = 1.0 / (2e-6 * 1000.0**2)
    assert len(front.points) >= 10
    for p in front.points:
        w, hp = p.values
        assert abs(math.log(w / (c * hp))) < 1e-4
    hps = [p.values[1] for p in front.points]
    assert math.isclose(min(hps), 5e6 * 2e-3 / 60, rel_tol=1e-4)
    assert math.isclose(max(hps), 20e6 * 10e-3 / 60, rel_tol=1e-4)


@lru_cache(maxsize=None)
def prototype_front(points=16):
    return pareto_front(load_problem(PROTOTYPE), points=points)


@pytest.mark.xdist_group("test_pareto:prototype_front")  # one worker computes the shared result once
def test_points_are_nondominated_and_meet_every_requirement():
    front = prototype_front()
    problem = load_problem(PROTOTYPE)
    y = np.array([[math.log(w), -math.log(z)] for w, z in (p.values for p in front.points)])
    for i, j in itertools.permutations(range(len(y)), 2):
        assert not (np.all(y[j] >= y[i]) and np.any(y[j] > y[i] + 1e-9))
    for p in front.points:
        lm = ind.log_margins(problem, p.design)
        assert min(lm.values()) >= 0.0
        d = ind.design_metrics(p.design, 2000.0, 2 * math.pi * 3)
        assert math.isclose(d["omega_o"], p.values[0], rel_tol=1e-9)
        assert math.isclose(d["impedance_peak"], p.values[1], rel_tol=1e-6)


@pytest.mark.xdist_group("test_pareto:prototype_front")  # one worker computes the shared result once
def test_front_matches_an_independent_optimizer():
    """At impedance ceilings across the span, SLSQP's best ω_o against the front's (log–log interpolation)."""
    front = prototype_front()
    problem = load_problem(PROTOTYPE)
    w = np.log([p.values[0] for p in front.points])
    z = np.log([p.values[1] for p in front.points])
    gaps = []
    for frac in np.linspace(0.05, 0.95, 7):
        z_eps = z[0] + frac * (z[-1] - z[0])
        ours = np.interp(z_eps, z, w)
        theirs = ind.independent_max(problem, "omega_o", "max", [("impedance_peak", "max", math.exp(z_eps))])
        gaps.append(ours - math.log(theirs))
    assert np.median(np.abs(gaps)) < 2e-3
    # the independent optimizer never beats the front by more than interpolation error
    assert max(gaps) > -2e-3


@pytest.mark.xdist_group("test_pareto:prototype_front")  # one worker computes the shared result once
def test_front_stops_where_the_resolution_cap_binds():
    front = prototype_front()
    top = front.points[-1].design
    # beyond the last point a stiffer spring breaks force_resolution (2 N at 1.6 um)
    assert math.isclose(top["spring_rate"] * 1.6e-6, 2.0, rel_tol=1e-5)


def test_three_objective_front():
    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    data["design"]["valve_rated_flow"] = {"min": "5 L/min", "max": "15 L/min"}
    problem = parse_problem(data)
    front = pareto_front(problem, objectives=("large_force_bandwidth", "impedance", "hydraulic_power"), points=9)
    assert len(front.points) >= 4
    y = front.y()
    assert len(nondominated(y)) == len(y)
    for p in front.points:
        assert min(ind.log_margins(problem, p.design).values()) >= 0.0


def _union_volume(points, ref):
    """Volume of the union of boxes [ref, p] by inclusion–exclusion."""
    total = 0.0
    for k in range(1, len(points) + 1):
        for subset in itertools.combinations(points, k):
            corner = np.min(np.array(subset), axis=0)
            total += (-1) ** (k + 1) * np.prod(np.maximum(corner - ref, 0.0))
    return total


@pytest.mark.parametrize("dim", [2, 3])
def test_hypervolume_against_inclusion_exclusion(dim):
    rng = np.random.default_rng(dim)
    pts = rng.uniform(0, 1, (9, dim))
    ref = np.full(dim, -0.2)
    assert math.isclose(hypervolume(pts, ref), _union_volume(pts, ref), rel_tol=1e-12)


def test_pareto_command_writes_csv_png_and_keeps_other_results(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "design.json").write_text("{}")
    proc = subprocess.run([sys.executable, "-m", "codesign", "pareto", PROTOTYPE, "--points", "6", "-o", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (out / "design.json").read_text() == "{}"
    with open(out / "pareto.csv") as fh:
        rows = list(csv.reader(fh))
    from codesign.metrics import METRIC_KEYS

    header = rows[0]
    assert len(set(header)) == len(header)
    assert set(METRIC_KEYS) <= set(header)
    assert {"spring_rate", "piston_area", "kappa", "I"} <= set(header)
    meta = json.loads((out / "pareto.json").read_text())
    assert len(rows) - 1 == meta["points"] >= 5
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the CSV's numbers are the designs' own: ω_o recomputed from its design columns
    col = {k: i for i, k in enumerate(header)}
    for r in rows[1:]:
        d = {k: float(r[col[k]]) for k in ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow")}
        w = ind.omega_o(d["spring_rate"], d["piston_area"], d["supply_pressure"], d["valve_rated_flow"])
        assert math.isclose(float(r[col["omega_o"]]), w, rel_tol=1e-12)


def test_pareto_command_refuses_bad_objectives():
    proc = subprocess.run([sys.executable, "-m", "codesign", "pareto", PROTOTYPE, "--objectives", "impedance,mass"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "mass" in proc.stderr


def test_pareto_csv_has_a_margin_per_requirement_and_flags_the_recommendation(tmp_path):
    """Each margin column is the row's design re-analysed independently (eqs 7, 11–14 of
    tests/independent.py); exactly one row is flagged recommended, and it is the recommended design,
    which lies on the front through it (nothing on the front dominates it)."""
    from codesign import prepare, solve, write_report
    from codesign.review import fronts

    problem = load_problem(PROTOTYPE)
    solution = solve(problem)
    front, context = fronts(solution)
    write_report(prepare(solution, front, context), tmp_path / "r")
    with open(tmp_path / "r" / "pareto.csv") as fh:
        rows = list(csv.DictReader(fh))
    names = [r.name for r in problem.requirements]
    assert [k for k in rows[0] if k.startswith("margin_")] == [f"margin_{n}" for n in names]
    design_keys = ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow", "valve_time_constant",
                   "kappa", "I", "sensor_resolution")
    for row in rows:
        d = {k: float(row[k]) for k in design_keys}
        ref = ind.log_margins(problem, d)
        for n in names:
            assert math.isclose(math.log(float(row[f"margin_{n}"])), ref[n], abs_tol=1e-6), (n, row[f"margin_{n}"])
            assert float(row[f"margin_{n}"]) >= 1 - 1e-7  # every point of the front meets every requirement
    flagged = [r for r in rows if r["recommended"] == "1"]
    assert len(flagged) == 1 and all(r["recommended"] in ("0", "1") for r in rows)
    rec = solution.analysis.design.to_dict()
    assert all(math.isclose(float(flagged[0][k]), rec[k], rel_tol=1e-12) for k in design_keys)
    # on the front: no other row is better on both objectives (ω_o up, impedance down)
    w, z = float(flagged[0]["omega_o"]), float(flagged[0]["impedance_peak"])
    assert not any(float(r["omega_o"]) > w * (1 + 1e-6) and float(r["impedance_peak"]) < z * (1 - 1e-6) for r in rows)


@pytest.mark.xdist_group("test_pareto:prototype_front")  # one worker computes the shared result once
def test_warm_points_are_cold_solves_of_the_same_scalarised_problem(monkeypatch):
    """Interior points (warm-started from their neighbour's primal and dual point) against a cold
    multi-start on a freshly built NLP: max ω_o at the point's own impedance log-margin."""
    from codesign import nlp as nlp_module
    from codesign.pareto import front_solver

    front = prototype_front()
    problem = load_problem(PROTOTYPE)
    monkeypatch.setattr(nlp_module, "_BUILT", {})  # no solver of the front's structure to reuse
    fresh = front_solver(problem, tuple(problem.pareto_objectives))
    assert len(nlp_module._BUILT) == 1  # built here, not taken from the front's
    interior = front.points[1:-1]
    for p in interior[:: max(1, len(interior) // 4)]:
        eps = fresh.margin(1, p.analysis)
        got = fresh.maximise(0, {1: eps - 1e-9}, fresh.starts)
        assert got is not None
        cold = got[1]
        assert math.isclose(cold.metrics["omega_o"], p.values[0], rel_tol=1e-6)
        assert cold.metrics["impedance_peak"] <= p.values[1] * (1 + 1e-6)


def test_review_plain_front_from_the_recommendation_is_the_multi_started_front():
    """The report's plain front starts its ends from the recommendation; the same front from
    the multi-start (no start given)."""
    from codesign.optimize import solve
    from codesign.review import fronts

    problem = load_problem(PROTOTYPE)
    solution = solve(problem)
    _, plain = fronts(solution)
    multi = pareto_front(problem, points=12)
    assert len(plain.points) == len(multi.points) >= 10
    for a, b in zip(plain.points, multi.points):
        for x, y in zip(a.values, b.values):
            assert math.isclose(x, y, rel_tol=1e-7)


def test_a_design_found_twice_is_listed_once_as_the_recommendation():
    """front_order on rows worked out by hand: (1, 3), (2, 2) and (3, 1) are a front; the offered row
    (3 + 1e-11, 1 − 1e-11) is the third found again, so it stands for it; an offered row 1e-4 away is a
    design of its own; a dominated offered row is not on the front."""
    from codesign.pareto import front_order

    y = np.array([[2.0, 2.0], [3.0, 1.0], [1.0, 3.0], [0.5, 0.5]])
    assert front_order(y) == ([2, 0, 1], None)
    again = np.vstack([y, [3.0 + 1e-11, 1.0 - 1e-11]])
    assert front_order(again, offered=4) == ([2, 0, 4], 2)
    apart = np.vstack([y, [3.0 - 1e-4, 1.0 + 1e-4]])
    assert front_order(apart, offered=4) == ([2, 0, 4, 1], 2)
    assert front_order(y, offered=3) == ([2, 0, 1], None)


def test_the_hopping_leg_s_front_lists_each_design_once(tmp_path):
    """The hopping leg's recommendation is an end of its front: pareto.csv holds it once, marked, and that
    row is design.json's design."""
    from codesign.cli import main

    assert main(["solve", "problems/hopping_leg.yaml", "-o", str(tmp_path / "r")]) == 0
    with open(tmp_path / "r" / "pareto.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    keys = ("spring_rate", "piston_area", "kappa", "I")
    for a, b in itertools.combinations(rows, 2):
        assert not all(math.isclose(float(a[k]), float(b[k]), rel_tol=1e-6) for k in keys)
    (mine,) = [r for r in rows if r["recommended"] == "1"]
    design = json.loads((tmp_path / "r" / "design.json").read_text())["design"]
    for k in keys:
        assert math.isclose(float(mine[k]), design[k], rel_tol=1e-9), k
    assert len(rows) == load_problem("problems/hopping_leg.yaml").pareto_points
