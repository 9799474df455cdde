"""Robust design (issue 14): tolerances, the worst case over the box, the yield.

The oracles are independent of codesign's scenario machinery: the toleranced
plants are rebuilt here from the paper's formulas (``tests/independent.py``),
with the software gains ``K = κ ω_o A/(k_s K_v)`` (``K_v ∝ Q_o``) and
``K_i = I ω_o`` held exact, and sampled with their own random numbers; the
toy's worst case is in closed form.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import independent as ind
import numpy as np
import pytest
import yaml

from codesign import robust
from codesign.metrics import analyze
from codesign.spec import SpecError, parse_problem

ROOT = Path(__file__).resolve().parents[1]
KNEE = ROOT / "problems" / "quadruped_knee.yaml"
TOLS = {"spring_rate": "10 %", "valve_rated_flow": "10 %", "supply_pressure": {"minus": "10 %", "plus": "0 %"},
        "valve_bandwidth": {"minus": "20 %", "plus": "10 %"}}


def _knee(**extra):
    data = yaml.safe_load(KNEE.read_text())
    data.update(extra)
    return parse_problem(data, "knee")


def _edges(problem):
    """Each toleranced key's (low, high) factor, from the task's own text (not the parsed records)."""
    out = {}
    for name, raw in TOLS.items():
        minus, plus = (raw["minus"], raw["plus"]) if isinstance(raw, dict) else (raw, raw)
        lo, hi = 1 - float(minus.split()[0]) / 100, 1 + float(plus.split()[0]) / 100
        if name == "valve_bandwidth":  # τ_v = 1/ω_v
            out["valve_time_constant"] = (1 / hi, 1 / lo)
        else:
            out[name] = (lo, hi)
    return out


def _plant(d, factors):
    """The built actuator: parameters scaled, the physical gains K, K_i exact (independent of codesign)."""
    w0 = ind.omega_o(d["spring_rate"], d["piston_area"], d["supply_pressure"], d["valve_rated_flow"])
    K = d["kappa"] * w0 * d["piston_area"] / (d["spring_rate"] * d["valve_rated_flow"])
    K_i = d["I"] * w0
    out = dict(d)
    for k, f in factors.items():
        out[k] = d[k] * f
    w1 = ind.omega_o(out["spring_rate"], out["piston_area"], out["supply_pressure"], out["valve_rated_flow"])
    out["kappa"] = K * out["spring_rate"] * out["valve_rated_flow"] / (w1 * out["piston_area"])
    out["I"] = K_i / w1
    return out


def _independent_box(problem, d, n=2000, seed=12345, vertices=True):
    """ln margins (points × requirements) at every vertex and ``n`` uniform interior points."""
    edges = _edges(problem)
    keys = list(edges)
    rng = np.random.default_rng(seed)
    pts = [list(v) for v in itertools.product((0.0, 1.0), repeat=len(keys))] if vertices else []
    pts += rng.random((n, len(keys))).tolist()
    rows = []
    for c in pts:
        f = {k: edges[k][0] + ci * (edges[k][1] - edges[k][0]) for k, ci in zip(keys, c)}
        m = ind.log_margins(problem, _plant(d, f))
        rows.append([m[r.name] for r in problem.requirements])
    return np.array(rows)


# -- the task file ------------------------------------------------------------------------------------
def test_tolerances_parse_to_factors_and_absolute_values():
    p = _knee(tolerances={"spring_rate": "10 %", "supply_pressure": {"min": "14 MPa", "max": "16 MPa"},
                          "valve_bandwidth": {"minus": "20 %", "plus": "10 %"}}, robust={"method": "worst_case"})
    t = {x.name: x for x in p.tolerances}
    assert (t["spring_rate"].lower, t["spring_rate"].upper) == pytest.approx((0.9, 1.1))
    assert not t["supply_pressure"].relative
    assert (t["supply_pressure"].lower, t["supply_pressure"].upper) == pytest.approx((14e6, 16e6))
    # a bandwidth 20 % low is a time constant 1/0.8 long
    assert (t["valve_time_constant"].lower, t["valve_time_constant"].upper) == pytest.approx((1 / 1.1, 1 / 0.8))
    assert p.robust.method == "worst_case"


@pytest.mark.parametrize("extra, field", [
    ({"tolerances": {"bulk_modulus": "10 %"}}, "tolerances.bulk_modulus"),  # the knee has no oil column
    ({"tolerances": {"spring_rate": {"minus": "100 %", "plus": "0 %"}}}, "tolerances.spring_rate"),
    ({"tolerances": {"spring_rate": "10 %"}, "robust": {"method": "yield", "target": 1.2}}, "robust.target"),
    ({"tolerances": {"spring_rate": "10 %"}, "robust": {"method": "yield", "target": 0}}, "robust.target"),
    ({"tolerances": {"kappa": "5 %"}}, "tolerances.kappa"),
    ({"tolerances": {"spring_rate": "10 m"}}, "tolerances.spring_rate"),
])
def test_bad_tolerances_are_refused_by_name(extra, field):
    with pytest.raises(SpecError) as info:
        _knee(**extra)
    assert any(f == field for f, _ in info.value.errors), info.value.errors


def test_a_minus_tolerance_is_echoed_in_percent():
    with pytest.raises(SpecError) as info:
        _knee(tolerances={"spring_rate": {"minus": "120 %", "plus": "0 %"}})
    (message,) = [m for f, m in info.value.errors if f == "tolerances.spring_rate"]
    assert message.endswith("got 120 %"), message


def test_bad_tolerance_exits_2_with_one_line(tmp_path):
    data = yaml.safe_load(KNEE.read_text())
    data["tolerances"] = {"oil_volume": "10 %"}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    run = subprocess.run([sys.executable, "-m", "codesign", "validate", str(path)], capture_output=True, text=True,
                         check=False)
    assert run.returncode == 2
    assert "tolerances.oil_volume" in run.stderr and "Traceback" not in run.stderr


def test_without_tolerances_the_numbers_are_unchanged():
    plain, tol = _knee(), _knee(tolerances=TOLS)
    assert plain.tolerances == () and plain.robust is None and plain.scenarios == ()
    a, b = analyze(plain).to_json(), analyze(tol).to_json()
    assert a["requirements"] == b["requirements"] and a["metrics"] == b["metrics"]


# -- analyze: worst case and yield against the independent box ----------------------------------------
def test_baseline_worst_case_and_yield_match_an_independent_monte_carlo():
    p = _knee(tolerances=TOLS)
    d = p.baseline_values()
    rep = robust.report(p, d)
    ours = rep.design
    box = _independent_box(p, d, n=3000, seed=99)
    # Worst case: ours over its own points can only be above the true minimum; on this box the minimum
    # of each margin sits at a vertex, which both check.
    for j, r in enumerate(p.requirements):
        assert math.log(ours.worst[r.name][0]) == pytest.approx(box[:, j].min(), abs=2e-3), r.name
    # Yield: the independent estimate within the two estimates' combined 99.9 % band.
    interior = box[16:]
    y_ind = float(np.mean(np.all(interior >= -1e-12, axis=1)))
    sd = math.sqrt(max(y_ind * (1 - y_ind), 1e-4) * (1 / ours.samples + 1 / len(interior)))
    assert abs(ours.yield_ - y_ind) < 3.3 * sd
    assert ours.interval[0] <= ours.yield_ <= ours.interval[1]
    assert 0.05 < y_ind < 0.95  # the baseline is a real test: neither all in nor all out


# -- solve: a toy with a closed-form worst case ---------------------------------------------------------
def _toy():
    # Only force and speed are weighted; a single free area.  Worst plant: P_s and Q_o both 10 % low, so
    # force margin 0.9 P_s A/F, speed margin 0.9 Q_o/(A v), and their leximin at A* = sqrt(Q_o F/(v P_s)),
    # both margins 0.9 sqrt(P_s Q_o/(F v)).
    return parse_problem(TOY, "toy")


TOY = {
    "requirements": {"force": "1000 N", "speed": "0.5 m/s"},
    "design": {"supply_pressure": "10 MPa", "valve_rated_flow": "6 L/min", "valve_time_constant": "1 ms",
               "spring_rate": "500 kN/m", "piston_area": {"min": "0.5 cm^2", "max": "5 cm^2"},
               "kappa": {"min": 0.1, "max": 30}, "I": {"min": 0.01, "max": 3}},
    "objective": {"weights": {"force": 1, "speed": 1}},
    "tolerances": {"supply_pressure": "10 %", "valve_rated_flow": "10 %", "spring_rate": "10 %"},
    "robust": {"method": "worst_case", "samples": 500},  # the yield estimate's fresh samples: enough here
}


def test_toy_worst_case_matches_the_closed_form():
    p = _toy()
    sol = robust.solve(p)
    assert sol.status == "optimal"
    P_s, Q_o, F, v = 10e6, 6e-3 / 60, 1000.0, 0.5
    d = sol.analysis.design.to_dict()
    assert d["piston_area"] == pytest.approx(math.sqrt(Q_o * F / (v * P_s)), rel=1e-4)
    expected = 0.9 * math.sqrt(P_s * Q_o / (F * v))
    for name in ("force", "speed"):
        assert sol.robust.design.worst[name][0] == pytest.approx(expected, rel=1e-4)
        assert sol.robust.nominal.worst[name][0] == pytest.approx(expected, rel=1e-4)  # same area, same worst
    # metrics: the nominal plant's (stall force P_s A), the requirements' achieved the worst corner's (0.9 of it)
    assert sol.analysis.metrics["max_force"] == pytest.approx(P_s * d["piston_area"], rel=1e-9)
    assert sol.analysis.requirements["force"].achieved == pytest.approx(0.9 * P_s * d["piston_area"], rel=1e-6)


# -- solve: the property on a real task ---------------------------------------------------------------
@pytest.fixture(scope="module")
def knee_solved():
    p = _knee(tolerances=TOLS)
    return p, robust.solve(p)


@pytest.mark.xdist_group("test_robust:knee_solved")  # one worker computes the shared result once
def test_worst_case_design_meets_every_requirement_on_an_independent_dense_check(knee_solved):
    p, sol = knee_solved
    assert sol.status == "optimal" and sol.robust.converged
    box = _independent_box(p, sol.analysis.design.to_dict(), n=2000, seed=2024)
    assert box.min() >= -1e-6, dict(zip([r.name for r in p.requirements], box.min(axis=0)))


@pytest.mark.xdist_group("test_robust:knee_solved")  # one worker computes the shared result once
def test_nominal_optimal_design_has_a_lower_yield(knee_solved):
    p, sol = knee_solved
    rob, nom = sol.robust.design, sol.robust.nominal
    assert nom is not None and nom.yield_ < rob.yield_
    # and independently, on fresh samples of the box
    y_rob, y_nom = (float(np.mean(np.all(_independent_box(p, dict(c.values), n=1000, seed=7, vertices=False)
                                         >= -1e-12, axis=1))) for c in (rob, nom))
    assert y_nom < y_rob
    out = sol.to_json()["robust"]
    assert set(out["worst_case"]) == {r.name for r in p.requirements}
    assert out["yield"]["samples"] == p.robust.samples
    assert out["yield"]["nominal_design"] == nom.yield_


# -- done when: a task never seen, four toleranced parts, against an independent scenario optimization --
NEVER_SEEN = {
    "name": "wrist flexor",
    "requirements": {"force": "600 N", "large_force_bandwidth": "15 Hz",
                     "impedance": {"max": "8 kN/m", "up_to": "3 Hz"}},
    "design": {"supply_pressure": "12 MPa", "valve_rated_flow": "3 L/min", "valve_bandwidth": "200 Hz",
               "spring_rate": {"min": "10 kN/m", "max": "1 MN/m"},
               "piston_area": {"min": "0.3 cm^2", "max": "3 cm^2"},
               "kappa": {"min": 0.1, "max": 50}, "I": {"min": 0.01, "max": 5}},
    "objective": {"weights": {"large_force_bandwidth": 1, "impedance": 1}},
    "tolerances": {"spring_rate": "10 %", "valve_rated_flow": "8 %",
                   "supply_pressure": {"minus": "10 %", "plus": "0 %"},
                   "valve_bandwidth": {"minus": "20 %", "plus": "10 %"}},
}


def test_never_seen_task_matches_an_independent_scenario_leximin(monkeypatch):
    p = parse_problem(NEVER_SEEN, "never")
    monkeypatch.setattr(sys.modules[__name__], "TOLS", NEVER_SEEN["tolerances"])
    sol = robust.solve(p)
    assert sol.status == "optimal"
    d = sol.analysis.design.to_dict()
    # everywhere in the box, on the independent check
    box = _independent_box(p, d, n=2000, seed=77)
    assert box.min() >= -1e-6
    # the independent optimizer (SLSQP leximin) imposes every requirement on all 16 vertices and the two
    # worst interior samples of each requirement that the independent check found
    edges = _edges(p)
    keys = list(edges)
    rng = np.random.default_rng(77)
    pts = [list(v) for v in itertools.product((0.0, 1.0), repeat=len(keys))] + rng.random((2000, len(keys))).tolist()
    chosen = set(range(16))
    for j in range(box.shape[1]):
        chosen |= set(np.argsort(box[:, j])[:2].tolist())
    factors = [{k: edges[k][0] + c * (edges[k][1] - edges[k][0]) for k, c in zip(keys, pts[i])}
               for i in sorted(chosen)]
    single = ind.log_margins

    def worst_margins(problem, dd):
        ms = [single(problem, _plant(dd, f)) for f in factors]
        return {k: min(m[k] for m in ms) for k in ms[0]}

    monkeypatch.setattr(ind, "log_margins", worst_margins)
    levels, _ = ind.independent_leximin(p, n_starts=2)
    ours = sorted(math.log(sol.robust.design.worst[name][0]) / w for name, w in p.weights)
    assert np.max(np.abs(np.array(ours) - levels)) < 0.01


def test_report_tolerance_section_states_the_closed_form_price_of_robustness(tmp_path):
    import xml.etree.ElementTree as ET

    from codesign.report import write_report
    from codesign.review import prepare

    sol = robust.solve(_toy())
    review = prepare(sol, None)
    out = write_report(review, tmp_path / "toy")
    stall = next(c.text for c in review.checks if c.name == "stall force")
    assert stall.startswith(f"stall force {10e6 * sol.analysis.design.piston_area:.4g} N (nominal plant) is")
    cl = analyze(_untoleranced_toy(), sol.analysis.design.to_dict()).metrics["closed_loop_bandwidth"]
    valve = next(c.text for c in review.checks if c.name == "valve bandwidth")
    assert f"bandwidth {cl / (2 * math.pi):.4g} Hz (nominal plant)" in valve
    md = (out / "report.md").read_text()
    price = md[md.index("Price of robustness"):]
    # the toy's price: the nominal optimum's margin sqrt(P_s Q_o/(F v)) against 0.9 of it, ln(1/0.9) given up
    nominal = math.sqrt(10e6 * 1e-4 / (1000.0 * 0.5))
    for name in ("force", "speed"):
        row = next(line for line in price.splitlines() if line.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert float(cells[1]) == pytest.approx(nominal, abs=1e-3)
        assert float(cells[2]) == pytest.approx(0.9 * nominal, abs=1e-3)
        assert float(cells[3]) == pytest.approx(math.log(1 / 0.9), abs=1e-3)
    ET.fromstring((out / "figures" / "tolerance_spread.svg").read_text())
    # §2: nominal lines and worst-case margins labelled; §5: scenarios in units (the worst force at 9 MPa)
    assert "spring travel at stall force (nominal plant)" in md and "ω_o (large-force bandwidth, eq 11) (nominal" in md
    assert "recommended (worst case over the tolerance box)" in md
    tol = md[md.index("Tolerances"):]
    force = next(line for line in tol.splitlines() if line.startswith("| force |"))
    cells = [c.strip() for c in force.strip("|").split("|")]
    assert "supply_pressure 9 MPa" in cells[4]
    A = sol.analysis.design.piston_area
    assert float(cells[2]) == pytest.approx(10e6 * A / 1000.0, abs=1e-3)  # the design on the nominal plant


def test_scenario_count_is_the_smallest_meeting_the_binomial_bound():
    from codesign.robust_yield import closed_form_count, scenario_count

    def beta(n, eps, d):  # Campi & Garatti 2008, Theorem 1, summed here by hand
        return sum(math.comb(n, i) * eps**i * (1 - eps) ** (n - i) for i in range(d))

    for eps, b, d in ((0.1, 0.05, 4), (0.01, 0.05, 6), (0.05, 1e-3, 3)):
        n = scenario_count(eps, b, d)
        assert beta(n, eps, d) <= b < beta(n - 1, eps, d)
        assert n <= math.ceil(2 / eps * (math.log(1 / b) + d)) == closed_form_count(eps, b, d)


@pytest.fixture(scope="module")
def toy_yield():
    from codesign.spec import RobustSettings

    p = _toy()
    p = type(p)(**{**p.__dict__, "robust": RobustSettings("yield", 0.9, 400, 0)})
    return p, robust.solve(p)


@pytest.mark.xdist_group("test_robust:toy_yield")
def test_yield_by_scenarios_holds_its_stated_bound_on_an_independent_monte_carlo(toy_yield, monkeypatch):
    from codesign.robust_yield import scenario_count

    p, sol = toy_yield
    monkeypatch.setattr(sys.modules[__name__], "TOLS", {"supply_pressure": "10 %", "valve_rated_flow": "10 %",
                                                       "spring_rate": "10 %"})
    assert sol.status == "optimal"
    prog = sol.robust.program
    d_free = 3  # piston_area, kappa, I, and the leximin level
    assert prog.samples == scenario_count(0.1, 0.05, d_free + 1) and prog.converged
    out = sol.to_json()["robust"]["yield"]
    assert out["scenario_program"]["samples"] == prog.samples and out["samples"] == 400
    # The scenario theorem: with confidence 95 % a fresh actuator falls below one of the program's levels
    # (the leximin's for force and speed, 1 for the rest) with probability at most 0.1.  Measured on fresh actuators rebuilt independently:
    design = sol.analysis.design.to_dict()
    box = _independent_box(p, design, n=2000, seed=4242, vertices=False)
    levels = np.log([prog.levels[r.name] for r in p.requirements])
    violation = float(np.mean(np.any(box < levels - 1e-9, axis=1)))
    assert violation <= 0.1
    # (a design imposed on the nominal plant alone would not hold it: half the box is below its force margin)
    assert prog.levels["phase_margin"] == prog.levels["resonance_peak"] == 1.0  # unweighted: held at 1
    y = float(np.mean(np.all(box >= -1e-12, axis=1)))
    assert y >= 0.9
    lo, hi = sol.robust.design.interval
    assert lo - 3.3 * math.sqrt(max(y * (1 - y), 1e-4) / 2000) <= y <= hi + 1e-12


def _untoleranced_toy():
    return parse_problem({k: v for k, v in TOY.items() if k not in ("tolerances", "robust")}, "toy")


@pytest.mark.xdist_group("test_robust:toy_yield")
def test_yield_design_metrics_are_its_nominal_analysis_and_the_worst_case_is_labelled(toy_yield):
    from codesign.report.text import solution_summary
    from codesign.units import format_quantity

    _, sol = toy_yield
    out = sol.to_json()
    d = out["design"]
    A, P_s, k_s = d["piston_area"], 10e6, 500e3
    # metrics: the design's nominal analysis (the task without tolerances), by hand the stall force P_s A
    # and the spring's travel at it P_s A / k_s
    nominal = analyze(_untoleranced_toy(), d).metrics
    for key, value in out["metrics"].items():
        assert value == (pytest.approx(nominal[key], rel=1e-9) if isinstance(value, float) else nominal[key]), key
    assert out["metrics"]["max_force"] == pytest.approx(P_s * A, rel=1e-9)
    assert out["metrics"]["spring_travel"] == pytest.approx(P_s * A / k_s, rel=1e-9)
    # requirements: the worst of the imposed samples, by hand the lowest supply pressure among them
    lows = [P_s * (0.9 + 0.2 * c["supply_pressure"]) * A for c in sol.robust.coords]
    assert out["requirements"]["force"]["achieved"] == pytest.approx(min(lows), rel=1e-6)
    assert out["requirements"]["force"]["achieved"] < out["metrics"]["max_force"]
    # each requirement's worst scenario by its values, not "scenario k"
    worst = min(sol.robust.coords, key=lambda c: c["supply_pressure"])
    assert out["directions"]["force"].startswith(
        f"supply_pressure {format_quantity(P_s * (0.9 + 0.2 * worst['supply_pressure']), 'pressure')}, ")
    assert all("scenario" not in v for v in out["directions"].values())
    assert "nominal plant" in out["robust"]["labels"]["metrics"]
    text = solution_summary(sol)
    assert f"spring travel at stall {format_quantity(P_s * A / k_s, 'length')} (nominal plant)" in text
    assert f"achieved (worst of the {sol.robust.program.samples} sampled actuators)" in text


def test_box_table_has_the_design_on_the_nominal_plant_and_scenarios_in_units():
    p = _toy()
    A, P_s, Q_o, F, v = 1.2e-4, 10e6, 1e-4, 1000.0, 0.5
    values = {"spring_rate": 500e3, "piston_area": A, "supply_pressure": P_s, "valve_rated_flow": Q_o,
              "valve_time_constant": 1e-3, "kappa": 2.0, "I": 0.3}
    lines = robust.report(p, values).lines()
    row = {ln.split()[0]: ln.split() for ln in lines if ln.startswith("  ") and ln.split()[0] in ("force", "speed")}
    # by hand: margins P_s A/F and Q_o/(A v) on the nominal plant, 0.9 of them at the worst corner
    assert float(row["force"][1]) == pytest.approx(0.9 * P_s * A / F, abs=1e-3)
    assert float(row["force"][2]) == pytest.approx(P_s * A / F, abs=1e-3)
    assert float(row["speed"][2]) == pytest.approx(Q_o / (A * v), abs=1e-3)
    force_line = next(ln for ln in lines if ln.startswith("  force "))
    assert "supply_pressure 9 MPa" in force_line and "valve_rated_flow" in force_line
    assert "=" not in force_line  # no raw SI assignments


def test_time_constant_scenario_shows_the_valve_bandwidth_in_hz():
    text = robust.format_scenario({"valve_time_constant": 1.0 / (2 * math.pi * 200.0)})
    assert text.startswith("valve_time_constant ") and text.endswith(" ms (200 Hz)")


# -- fronts of worst-case metrics -------------------------------------------------------------------------
def _independent_box_metrics(problem, d, n, seed):
    """ln margins and (ω_o, impedance peak) at every vertex and ``n`` interior points, by the paper's formulas."""
    edges = _edges(problem)
    keys = list(edges)
    rng = np.random.default_rng(seed)
    pts = [list(v) for v in itertools.product((0.0, 1.0), repeat=len(keys))] + rng.random((n, len(keys))).tolist()
    power, imp = problem.requirement("power"), problem.requirement("impedance")
    margins, metrics = [], []
    for c in pts:
        dd = _plant(d, {k: edges[k][0] + ci * (edges[k][1] - edges[k][0]) for k, ci in zip(keys, c)})
        m = ind.design_metrics(dd, power.point_force if power else None, imp.band if imp else None)
        row = []
        for r in problem.requirements:
            a = m[r.metric]
            if r.dimension == "decibel":
                row.append((r.required - a) * math.log(10) / 20)
            else:
                row.append(math.log(a / r.required) if r.sense == "min" else math.log(r.required / a))
        margins.append(row)
        metrics.append((m["omega_o"], m["impedance_peak"]))
    return np.array(margins), np.array(metrics)


def test_worst_case_front_meets_every_requirement_and_never_passes_the_nominal_front(knee_solved):
    from codesign.robust_front import robust_front

    p, sol = knee_solved
    front = robust_front(p, points=4, scenarios=sol.robust.coords)
    assert front.objectives == ("large_force_bandwidth", "impedance") and len(front.points) >= 3
    for k, pt in enumerate(front.points):
        lm, met = _independent_box_metrics(p, pt.design, n=600, seed=55 + k)
        assert lm.min() >= -1e-6, dict(zip([r.name for r in p.requirements], lm.min(axis=0)))
        # the point is valued by its worst case over the box
        w_omega, w_imp = met[:, 0].min(), met[:, 1].max()
        assert pt.values == pytest.approx((w_omega, w_imp), rel=2e-3)
        if 0 < k < len(front.points) - 1:
            continue
        # never beyond the nominal front (its two ends): an independent SLSQP on the nominal plant does as well
        best = ind.independent_max(p, "omega_o", "max", constraints=[("impedance_peak", "max", w_imp)], n_starts=2)
        assert best is not None and best >= w_omega * (1 - 1e-3)
        assert best > w_omega * 1.05  # and the tolerances do cost something here


def test_sensor_resolution_tolerance_is_imposed_in_the_nlp(monkeypatch):
    # The knee's leximin drives the spring to its resolution cap k_s = F_res/δ (2 N over 2 µm); a sensor
    # up to 20 % coarser caps it at 2 N/(2.4 µm) in the worst case: the closed form.
    monkeypatch.setattr(robust, "CHECK_SAMPLES", 100)  # a one-dimensional box: both ends and 100 between
    p = _knee(tolerances={"sensor_resolution": "20 %"}, robust={"method": "worst_case", "samples": 100})
    sol = robust.solve(p)
    assert sol.status == "optimal" and sol.robust.converged
    assert sol.analysis.design.spring_rate == pytest.approx(2.0 / 2.4e-6, rel=1e-4)
    margin, scenario = sol.robust.design.worst["force_resolution"]
    assert margin == pytest.approx(1.0, abs=1e-4)
    assert scenario["sensor_resolution"] == pytest.approx(2.4e-6, rel=1e-3)
    assert sol.robust.nominal.worst["force_resolution"][0] == pytest.approx(1 / 1.2, rel=1e-3)


def test_a_sweep_point_of_a_toleranced_task_is_a_worst_case_design(monkeypatch):
    from codesign.sweep import solve_point

    monkeypatch.setattr(sys.modules[__name__], "TOLS", TOY["tolerances"])
    monkeypatch.setattr(robust, "CHECK_SAMPLES", 300)  # the test's own check below is the dense one
    task = {**TOY, "robust": {"method": "worst_case", "samples": 100}}
    row = solve_point(task, str(ROOT), "toy", (("requirements.force", 1200.0, "1200 N"),))
    assert row["status"] == "optimal"
    P_s, Q_o, F, v = 10e6, 1e-4, 1200.0, 0.5
    assert row["piston_area"] == pytest.approx(math.sqrt(Q_o * F / (v * P_s)), rel=1e-4)  # the closed form
    p = parse_problem({**TOY, "requirements": {"force": "1200 N", "speed": "0.5 m/s"}}, "toy")
    d = {k: row[k] for k in ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow",
                             "valve_time_constant", "kappa", "I")}
    box = _independent_box(p, d, n=300, seed=8)
    assert box.min() >= -1e-6
    assert box[:, 0].min() == pytest.approx(math.log(0.9 * math.sqrt(P_s * Q_o / (F * v))), abs=1e-4)


def test_catalog_parts_of_a_toleranced_task_meet_every_requirement_on_the_box(tmp_path, monkeypatch):
    from codesign.robust_front import choose_parts_robust

    (tmp_path / "springs.yaml").write_text(yaml.safe_dump({"springs": [
        {"part": "soft", "rate": "150 N/mm", "max_travel": "20 mm"},
        {"part": "stiff", "rate": "900 N/mm", "max_travel": "10 mm"}]}))
    monkeypatch.setattr(robust, "CHECK_SAMPLES", 300)
    task = {**TOY, "catalog": {"springs": "springs.yaml"}, "robust": {"method": "worst_case", "samples": 100},
            "design": {**TOY["design"], "spring_rate": {"min": "100 kN/m", "max": "2 MN/m"}}}
    path = tmp_path / "task.yaml"
    path.write_text(yaml.safe_dump(task))
    from codesign import load_problem

    p = load_problem(path)
    monkeypatch.setattr(sys.modules[__name__], "TOLS", TOY["tolerances"])
    choice, sol = choose_parts_robust(p)
    assert sol.status == "optimal" and sol.robust is not None and sol.parts is choice
    d = sol.analysis.design.to_dict()
    assert d["spring_rate"] in (150e3, 900e3)
    box = _independent_box(p, d, n=300, seed=9)
    assert box.min() >= -1e-6
    # the worst case is the closed form's whichever spring (force and speed do not see it)
    assert math.exp(box[:, 0].min()) == pytest.approx(0.9 * math.sqrt(10e6 * 1e-4 / 500.0), rel=1e-4)


@pytest.mark.xdist_group("test_robust:knee_solved")
def test_report_plain_front_from_the_recommendation_is_the_multi_started_one(knee_solved):
    """The report's plain worst-case front starts its ends from the recommendation (issue 17): the same
    front as the multi-start from the hypercube, which it replaced, finds."""
    from codesign.robust_front import robust_front, solution_fronts

    p, sol = knee_solved
    _, plain = solution_fronts(sol)
    cold = robust_front(p, points=12, scenarios=sol.robust.coords)
    assert len(plain.points) == len(cold.points) >= 3
    for got, want in zip(plain.points, cold.points):
        assert got.values == pytest.approx(want.values, rel=1e-7)
        assert got.design == pytest.approx(want.design, rel=1e-6)
    assert plain.hypervolume == pytest.approx(cold.hypervolume, rel=1e-7)
    assert plain.solves < cold.solves
