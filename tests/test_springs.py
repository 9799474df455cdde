"""Issue 16: nonlinear springs.  Every expected value is computed here by hand (closed forms,
series springs, the paper's eqs 11–14 in tests/independent.py), never copied from the code."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import independent as ind
import numpy as np
import pytest

from codesign import springs
from codesign.errors import SpecError
from codesign.metrics import Design, evaluate
from codesign.spec import parse_problem
from codesign.springs_solve import analyze_profile, linear_problem

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "springs" / "dual_rate_spring.yaml"

SOFT, STIFF, FT = 30e3, 300e3, 200.0
SERIES = 1.0 / (1.0 / SOFT + 1.0 / STIFF)


def _dual(soft=SOFT, stiff=STIFF, ft=FT):
    return springs.Profile("dual_rate", soft_rate=soft, stiff_rate=stiff, transition_force=ft)


def test_dual_rate_stiffness_away_from_the_transition():
    p = _dual()
    for F in (0.0, 50.0, -150.0, 190.0):
        assert math.isclose(p.stiffness(F), SERIES, rel_tol=1e-12)
    for F in (200.0, 400.0, -1500.0):
        assert math.isclose(p.stiffness(F), STIFF, rel_tol=1e-12)
    # The smoothed profile the optimizer sees is the exact one a few widths away from F_t.
    w = springs.SMOOTH_WIDTH * FT
    for F, k in ((FT - 15 * w, SERIES), (FT + 15 * w, STIFF), (0.0, SERIES)):
        assert math.isclose(p.stiffness(F, smooth=True), k, rel_tol=1e-5)


def test_travel_and_stored_energy_by_hand():
    p = _dual()
    F = 1000.0
    # The soft spring compresses until solid at F_t, the stiff one all the way.
    soft_travel = FT / SOFT
    stiff_travel = F / STIFF
    assert math.isclose(p.deflection(F), soft_travel + stiff_travel, rel_tol=1e-12)
    assert math.isclose(p.deflection(-F), -(soft_travel + stiff_travel), rel_tol=1e-12)
    # Energy: the soft spring holds F_t²/(2 k_soft), the stiff one F²/(2 k_stiff).
    assert math.isclose(p.energy(F), FT**2 / (2 * SOFT) + F**2 / (2 * STIFF), rel_tol=1e-12)
    assert math.isclose(p.energy(100.0), 100.0**2 / (2 * SOFT) + 100.0**2 / (2 * STIFF), rel_tol=1e-12)


def test_table_of_a_dual_rate_spring(tmp_path):
    # Points of the dual-rate profile above, by hand; the PCHIP's slope away from the knee is exact
    # (PCHIP reproduces a straight line between collinear points).
    forces = [0, 50, 100, 150, 200, 400, 600, 800]
    rows = ["force_N,deflection_m"] + [f"{f},{f / SERIES if f <= FT else FT / SERIES + (f - FT) / STIFF}"
                                       for f in forces]
    csv = tmp_path / "spring.csv"
    csv.write_text("\n".join(rows) + "\n")
    f, d = springs.read_table(csv)
    p = springs.Profile("table", forces=f, deflections=d)
    assert math.isclose(p.stiffness(25.0), SERIES, rel_tol=1e-9)
    assert math.isclose(p.stiffness(600.0), STIFF, rel_tol=1e-9)
    assert math.isclose(p.deflection(800.0), FT / SERIES + 600.0 / STIFF, rel_tol=1e-9)


@pytest.mark.parametrize("text, where", [
    ("0,0\n10,0.001\n5,0.002\n", "row 3"),
    ("0,0\n10,abc\n", "row 2"),
    ("0,0\n10,0.001,7\n", "row 2"),
    ("0,0\n10,-0.5\n", "row 2 column 2"),
])
def test_table_errors_name_the_row(tmp_path, text, where):
    csv = tmp_path / "bad.csv"
    csv.write_text(text)
    with pytest.raises(SpecError) as exc:
        springs.read_table(csv)
    assert where in str(exc.value)


def _task(**spring):
    return {
        "requirements": {"force": "1500 N",
                         "impedance": {"max": "25 kN/m", "up_to": "30 Hz", "force_range": ["0 N", "100 N"]},
                         "large_force_bandwidth": {"min": "20 Hz", "at_force": "1500 N"}},
        "design": {"spring": {"type": "dual_rate", **spring} if spring else None,
                   "supply_pressure": "7 MPa", "valve_rated_flow": "10 L/min", "valve_bandwidth": "100 Hz",
                   "piston_area": "3 cm^2", "kappa": 2.0, "I": 0.3},
    }


def test_a_missing_table_file_is_named_by_its_key(tmp_path):
    data = _task()
    data["design"]["spring"] = {"type": "table", "file": "nothere.csv"}
    with pytest.raises(SpecError) as exc:
        parse_problem(data, base=tmp_path)
    assert [f for f, _ in exc.value.errors] == ["design.spring.file"]
    assert "nothere.csv" in exc.value.errors[0][1]


def test_spec_spring_and_rate_together_is_an_error():
    data = _task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N")
    data["design"]["spring_rate"] = "100 kN/m"
    with pytest.raises(SpecError) as exc:
        parse_problem(data)
    assert "design.spring" in str(exc.value) and "not both" in str(exc.value)


def test_spec_missing_profile_key_and_forms():
    with pytest.raises(SpecError) as exc:
        parse_problem(_task(soft_rate="30 kN/m", stiff_rate="300 kN/m"))
    assert "design.spring.transition_force" in str(exc.value)
    p = parse_problem(_task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N"))
    assert p.requirement("impedance").forces == (0.0, 100.0)
    assert p.requirement("large_force_bandwidth").forces == (1500.0,)
    assert math.isclose(p.parameter("spring_rate").value, SERIES, rel_tol=1e-12)


def _values(**extra):
    v = {"supply_pressure": 7e6, "valve_rated_flow": 10e-3 / 60, "valve_time_constant": 1 / (2 * math.pi * 100),
         "piston_area": 3e-4, "kappa": 2.0, "I": 0.3, "soft_rate": SOFT, "stiff_rate": STIFF, "transition_force": FT}
    v.update(extra)
    return v


def test_operating_force_plant_keeps_the_physical_gains():
    v = _values()
    A, P_s, Q_o, K_v = v["piston_area"], v["supply_pressure"], v["valve_rated_flow"], 1.0
    w0 = ind.omega_o(SERIES, A, P_s, Q_o)
    # Physical gains at zero force: K = κ ω_o A/(k K_v) (A/N), K_i = I ω_o (rad/s).
    K, K_i = v["kappa"] * w0 * A / (SERIES * K_v), v["I"] * w0
    at = springs.design_at_force(v, _dual(), 1000.0)
    wF = ind.omega_o(STIFF, A, P_s, Q_o)
    assert math.isclose(at["spring_rate"], STIFF, rel_tol=1e-12)
    assert math.isclose(at["kappa"], K * K_v * STIFF / (wF * A), rel_tol=1e-12)
    assert math.isclose(at["I"], K_i / wF, rel_tol=1e-12)
    m = evaluate(parse_problem(_task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N")),
                 Design.from_mapping(at)).metrics
    assert math.isclose(m["omega_o"], STIFF * Q_o / (P_s * A**2), rel_tol=1e-12)
    assert math.isclose(m["V"], 1.0 / (v["valve_time_constant"] * wF), rel_tol=1e-12)


def test_equal_rates_in_series_equal_the_linear_spring():
    # soft = stiff = 2k in series is k below the transition; with the transition beyond every
    # operating force the profile is the linear spring k, whose margins the first wave computes.
    k = 150e3
    problem = parse_problem(_task(soft_rate="300 kN/m", stiff_rate="300 kN/m", transition_force="1 MN"))
    v = _values(soft_rate=2 * k, stiff_rate=2 * k, transition_force=1e6)
    prof = analyze_profile(problem, v)
    lin = dict(v, spring_rate=k)
    for key in springs.SPRING_KEYS:
        lin.pop(key)
    ref = evaluate(linear_problem(problem), Design.from_mapping(lin))
    for name, m in ref.requirements.items():
        assert math.isclose(prof.margins[name].margin, m.margin, rel_tol=1e-9), name
    # And a soft spring of (nearly) infinite rate is the stiff spring alone.
    prof = analyze_profile(problem, _values(soft_rate=1e15, stiff_rate=k, transition_force=1e3))
    for name, m in ref.requirements.items():
        assert math.isclose(prof.margins[name].margin, m.margin, rel_tol=1e-6), name


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "codesign", *args], capture_output=True, text=True, cwd=ROOT, check=False,
                          timeout=300)


def test_linear_springs_infeasible_dual_rate_feasible(tmp_path):
    # Every linear spring in the profile's span of rates: exit 3.
    text = TASK.read_text()
    start, stop = text.index("  spring:\n"), text.index("  supply_pressure:")
    linear = tmp_path / "linear.yaml"
    linear.write_text(text[:start] + "  spring_rate: {min: 4.5 kN/m, max: 5 MN/m}\n" + text[stop:])
    assert _cli("solve", str(linear), "-o", str(tmp_path / "lin"), "--no-report").returncode == 3
    # The dual-rate profile: exit 0, and the linear comparison says "infeasible".
    run = _cli("solve", str(TASK), "-o", str(tmp_path / "dual"))
    assert run.returncode == 0, run.stdout + run.stderr
    out = json.loads((tmp_path / "dual" / "design.json").read_text())
    assert out["linear_comparison"]["leximin"] == "infeasible"
    assert "best linear spring [infeasible, closest misses by" in run.stdout
    report = (tmp_path / "dual" / "report.md").read_text()
    html = (tmp_path / "dual" / "report.html").read_text()
    for text in (report, html):
        assert "No linear spring meets every requirement" in text and "eased the trade by a factor" in text
    # The factor, by hand from design.json: the profile's smallest weighted margin over the closest
    # linear design's smallest margin.
    weighted = out["leximin"]["weights"]
    mine = min(out["requirements"][n]["margin"] for n in weighted)
    factor = mine / math.exp(out["linear_comparison"]["closest_smallest_log_margin"])
    assert f"eased the trade by a factor {factor:.4g}" in html
    for name in ("spring_profile", "spring_margins"):
        svg = (tmp_path / "dual" / "figures" / f"{name}.svg").read_text()
        assert svg.startswith("<svg") and svg[:200] in html  # the same drawing, inline in the HTML
    from codesign.report.files import read_manifest

    listed = set(read_manifest(tmp_path / "dual")["files"])
    assert {"report.html", "report.md", "design.json", "figures/spring_margins.svg"} <= listed
    # Independent check: two plants only (k is piecewise constant), by hand from the returned profile.
    d, s = dict(out["design"]), out["spring"]
    k0 = 1.0 / (1.0 / s["soft_rate"] + 1.0 / s["stiff_rate"])
    assert math.isclose(s["rate_at_zero"], k0, rel_tol=1e-9)
    A, P_s, Q_o = d["piston_area"], d["supply_pressure"], d["valve_rated_flow"]
    F_max = P_s * A
    K_i = d["I"] * ind.omega_o(k0, A, P_s, Q_o)

    def metrics_at(F):
        k = k0 if abs(F) < s["transition_force"] else s["stiff_rate"]
        plant = dict(d, spring_rate=k, I=K_i / ind.omega_o(k, A, P_s, Q_o))  # κ does not involve k
        return ind.design_metrics(plant, band=2 * math.pi * 30)

    tol = 1 - 1e-6
    assert F_max >= 1500 * tol
    # Travel at the largest force: the soft stage solid at F_t, the stiff one carrying F_max.
    assert s["transition_force"] / s["soft_rate"] + F_max / s["stiff_rate"] <= 0.040 / tol
    assert metrics_at(1500.0)["omega_o"] >= 2 * math.pi * 20 * tol
    for F in (0.0, 50.0, 100.0):
        assert metrics_at(F)["impedance_peak"] <= 25e3 / tol
    for F in (0.0, s["transition_force"], F_max):  # the loop shape over |F| ≤ max_force: both plants
        m = metrics_at(F)
        assert m["phase_margin_deg"] >= 45 * tol
        assert m["resonance_peak_db"] <= 3 + 1e-6


def test_table_profile_analysis_equals_the_dual_rate_away_from_the_knee(tmp_path):
    # A table drawn from the dual-rate profile by hand: where PCHIP is exact (collinear neighbours),
    # every operating-force margin is the dual-rate's.
    forces = [0, 50, 100, 150, 200, 400, 600, 800, 1200, 1600, 2000]
    rows = [f"{f},{f / SERIES if f <= FT else FT / SERIES + (f - FT) / STIFF}" for f in forces]
    (tmp_path / "k.csv").write_text("\n".join(rows) + "\n")
    data = _task()
    data["design"]["spring"] = {"type": "table", "file": "k.csv"}
    data["requirements"]["large_force_bandwidth"]["at_force"] = "1000 N"
    table = parse_problem(data, base=tmp_path)
    assert math.isclose(table.parameter("spring_rate").value, SERIES, rel_tol=1e-9)
    dual = parse_problem(_task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N"))
    dual = dataclasses.replace(dual, requirements=table.requirements)
    a_t = analyze_profile(table, _values())
    a_d = analyze_profile(dual, _values())
    for name in ("impedance", "large_force_bandwidth", "force"):
        assert math.isclose(a_t.margins[name].margin, a_d.margins[name].margin, rel_tol=1e-9), name


def _knee_pair_data():
    """The quadruped knee task's text twice: its linear spring, and a dual rate that is that spring
    (the stiff stage 1e12 N/m in series, the transition beyond every force)."""
    import copy

    import yaml

    data = yaml.safe_load((ROOT / "problems" / "quadruped_knee.yaml").read_text())
    data.pop("pareto")
    data.pop("baseline")
    dual = copy.deepcopy(data)
    dual["design"].pop("spring_rate")
    dual["design"]["spring"] = {"type": "dual_rate", "soft_rate": {"min": "20 kN/m", "max": "3 MN/m"},
                                "stiff_rate": "1e12 N/m", "transition_force": "1e9 N"}
    return data, dual


def _knee_pair():
    """:func:`_knee_pair_data`, parsed."""
    data, dual = _knee_pair_data()
    return parse_problem(data), parse_problem(dual)


def test_full_leximin_equals_the_linear_springs_on_an_equivalent_profile():
    # Every stage, not just the first: the knee's leximin has three distinct levels (power, then the
    # large-force bandwidth, then the impedance).  The linear spring's comes from IPOPT on the NLP
    # (codesign.optimize), the profile's from SLSQP on the operating-force analysis: two routes.
    from codesign.optimize import solve
    from codesign.springs_solve import solve_profile

    linear, dual = _knee_pair()
    ref = solve(linear)
    got = solve_profile(dual, starts=2, rounds=0, compare=False)
    assert ref.status == got.status == "optimal"
    levels = sorted(ref.levels.values())
    assert levels[1] - levels[0] > 0.1 and levels[2] - levels[1] > 0.1  # three stages really happen
    assert len(got.solver["stage_levels"]) >= 3
    for name, level in ref.levels.items():
        assert math.isclose(got.levels[name], level, abs_tol=2e-3), name
    # The margins reported are the exact analysis' at their worst force, here the linear spring's.
    for name, m in evaluate(linear, Design.from_mapping(dict(got.analysis.values, spring_rate=got.analysis.values[
            "spring_rate"]))).requirements.items():
        assert math.isclose(got.analysis.margins[name].margin, m.margin, rel_tol=1e-6), name


def test_simulate_a_profile_steady_travel_and_backdrive_by_hand(tmp_path):
    # `simulate` on a dual-rate task (every value fixed: the baseline is the design).  Independent routes:
    # the piston travel that holds each step's force, from the integrated valve flow, against
    # ∫ dF/k(F) by hand (soft and stiff in series up to F_t, the stiff one alone above); backdriving
    # through the soft stage against eq 6 at k(0) from tests/independent.py.
    import yaml

    data = _task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N")
    task = tmp_path / "dual.yaml"
    task.write_text(yaml.safe_dump(data))
    run = _cli("simulate", str(task), "-o", str(tmp_path / "sim"), "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert json.loads((tmp_path / "sim" / "simulation.json").read_text()) == out
    assert (tmp_path / "sim" / "simulation.png").read_bytes()[:4] == b"\x89PNG"
    st = out["step"]
    forces = st["force"]
    assert min(forces) < FT < max(forces)  # the steps cross the transition
    for F, held, travel in zip(forces, st["steady_force"], st["steady_travel"]):
        by_hand = F / SERIES if F <= FT else FT / SERIES + (F - FT) / STIFF
        assert math.isclose(held, F, rel_tol=2e-3)
        assert math.isclose(travel, by_hand, rel_tol=2e-3), F
    bd = out["backdrive"]
    A, P_s, Q_o = 3e-4, 7e6, 10e-3 / 60
    w0 = ind.omega_o(SERIES, A, P_s, Q_o)
    V = 2 * math.pi * 100 / w0
    assert bd["motion"] * SERIES < FT  # the soft stage only
    for w, k in zip(bd["frequency"], bd["stiffness"]):
        assert math.isclose(k, SERIES * abs(ind.Z_over_ks(1j * w / w0, 2.0, 0.3, V)), rel_tol=1e-2), w
    sines = out["large_force_sines"]
    assert max(sines["commanded"]) >= 0.85 * P_s * A  # large-force sines


def test_pareto_over_an_equivalent_profile_equals_the_linear_front():
    # The ε-constraint on the SLSQP path over the profile's parameters against codesign.pareto's front
    # of the linear spring (IPOPT on the NLP): a profile that is that spring gives the same front.
    import numpy as np

    from codesign.pareto import pareto_front
    from codesign.springs_front import pareto_profile

    linear, dual = _knee_pair()
    objectives = ("large_force_bandwidth", "impedance")
    ref = pareto_front(linear, objectives=objectives, points=6)
    got = pareto_profile(dual, objectives=objectives, points=6)
    assert len(got.points) >= 5 and all(a.feasible for a in got.points)
    r = np.log(np.array([p.values for p in ref.points]))
    g = np.log(np.array(got.values))
    for end in (0, -1):  # the lexicographic ends
        assert np.allclose(g[end], r[end], atol=5e-3), (g[end], r[end])
    for w, z in g:  # every point on the linear front (log–log interpolation between its points)
        assert abs(z - np.interp(w, r[:, 0], r[:, 1])) < 5e-3, (w, z)


def test_sweep_over_an_equivalent_profile_equals_the_linear_solves(tmp_path):
    # Each sweep point over the profile (SLSQP) against codesign.optimize.solve (IPOPT) of the same point
    # with the linear spring the profile is; the path parser takes design.spring.* and the usual paths.
    import copy

    import yaml

    from codesign.optimize import solve
    from codesign.springs_front import parse_spring_vary, sweep_profile

    data, dual = _knee_pair_data()
    task = tmp_path / "knee_dual.yaml"
    task.write_text(yaml.safe_dump(dual))
    axis = parse_spring_vary("requirements.large_force_bandwidth=8 Hz:14 Hz:2")
    rows = sweep_profile(task, [axis], starts=2)
    assert [r["status"] for r in rows] == ["optimal", "optimal"]
    for row, text in zip(rows, axis.texts):
        lin = copy.deepcopy(data)
        lin["requirements"]["large_force_bandwidth"] = text
        ref = solve(parse_problem(lin))
        assert ref.status == "optimal"
        assert len(row["leximin"]) == len(ref.leximin)
        for a, b in zip(row["leximin"], ref.leximin):
            assert math.isclose(a, b, abs_tol=2e-3), (text, row["leximin"], ref.leximin)
    with pytest.raises(ValueError, match="design.spring.soft_rate, stiff_rate or transition_force"):
        parse_spring_vary("design.spring.softrate=1 kN/m:2 kN/m:2")
    assert parse_spring_vary("design.spring.transition_force.max=100 N:200 N:3").values[-1] == 200.0


def test_solve_simulate_section_in_both_reports(tmp_path):
    # solve --simulate's path: the simulation's section, figure and json through the one report writer;
    # the step's steady travel quoted beside the deflection by hand (soft and stiff in series up to F_t).
    from codesign.report.files import read_manifest
    from codesign.report.spring_section import write_spring_report
    from codesign.springs_sim import report_parts, simulate_profile
    from codesign.springs_solve import solve_profile

    problem = parse_problem(_task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N"))
    sol = solve_profile(problem, starts=1, rounds=0, compare=False)
    sim = simulate_profile(problem, sol.analysis.values)
    out = write_spring_report(sol, tmp_path / "r", False, report_parts(sim))
    md, html = (out / "report.md").read_text(), (out / "report.html").read_text()
    F = sim.step.force[-1]
    by_hand = FT / SERIES + (F - FT) / STIFF
    for text in (md, html):
        assert "Nonlinear check with the profile" in text
        assert f"deflection {1e3 * by_hand:.4g} mm)" in text
    assert (out / "figures" / "simulation.svg").read_text()[:200] in html
    assert json.loads((out / "simulation.json").read_text())["step"]["force"] == sim.step.force.tolist()
    assert {"simulation.json", "figures/simulation.svg", "report.html"} <= set(read_manifest(out)["files"])


def test_catalog_stages_by_hand(tmp_path):
    # Two stages from catalog parts: the soft stage's rate and its solid force (rate × usable travel),
    # the stiff stage's rate, and the stiff stage's travel at the stall force, each by hand from the
    # part data; the stack chosen equals the task with those values written in.
    import yaml

    from codesign.catalog import SpringPart
    from codesign.springs_catalog import choose_stages
    from codesign.springs_solve import solve_profile

    soft = SpringPart("soft", 20e3, 0.010)
    mid = SpringPart("mid", 200e3, 0.001)  # too little travel to be the stiff stage at 1.5 kN
    stiff = SpringPart("stiff", 2e6, 0.005)
    yaml_task = yaml.safe_load(TASK.read_text())
    problem = parse_problem(yaml_task, base=TASK.parent)
    best, outcomes = choose_stages(problem, parts=(soft, mid, stiff), max_in_parallel=1)
    by_pair = {(o.soft.part.part, o.stiff.part.part): o for o in outcomes}
    assert set(by_pair) == {("soft", "mid"), ("soft", "stiff"), ("mid", "stiff")}
    # Skipped for a certain reason, without a solve: at the required 1500 N the stiff stage travels
    # 1500 N / 200 N/mm = 7.5 mm by hand, beyond the part's 1 mm (the stall force is at least 1500 N).
    assert by_pair[("soft", "mid")].solution is None
    assert "at least 7.5 mm at the required force, beyond its parts' usable 1 mm" in by_pair[("soft", "mid")].reason
    assert best is not None and (best.soft.part.part, best.stiff.part.part) == ("soft", "stiff")
    spring = best.solution.analysis.profile
    assert math.isclose(spring.transition_force, 20e3 * 0.010, rel_tol=1e-12)
    assert math.isclose(spring.rate_at_zero, 1 / (1 / 20e3 + 1 / 2e6), rel_tol=1e-12)
    yaml_task["design"]["spring"] = {"type": "dual_rate", "soft_rate": "20 kN/m", "stiff_rate": "2 MN/m",
                                     "transition_force": "200 N"}
    ref = solve_profile(parse_problem(yaml_task, base=TASK.parent), starts=1, rounds=1, compare=False)
    assert ref.status == "optimal"
    assert all(math.isclose(a, b, abs_tol=1e-6) for a, b in zip(best.solution.leximin, ref.leximin))


def test_solve_with_a_spring_catalog_builds_the_stack(tmp_path):
    # `solve` of a dual-rate task with a spring catalog: the parts' stack in design.json, its rates and
    # the soft stage's solid force by hand from the catalog's rows.
    (tmp_path / "cat.yaml").write_text("name: two parts\nsprings:\n"
                                       "  - {part: soft, rate: 20 N/mm, max_travel: 10 mm}\n"
                                       "  - {part: stiff, rate: 1000 N/mm, max_travel: 5 mm}\n")
    text = TASK.read_text() + "catalog: {springs: cat.yaml, max_in_parallel: 2}\n"
    (tmp_path / "task.yaml").write_text(text)
    run = _cli("solve", str(tmp_path / "task.yaml"), "-o", str(tmp_path / "out"), "--no-report")
    assert run.returncode == 0, run.stdout + run.stderr
    out = json.loads((tmp_path / "out" / "design.json").read_text())
    soft, stiff = out["parts"]["soft_stage"], out["parts"]["stiff_stage"]
    assert soft["part"] == "soft"  # a stiff part's stage is above 25 kN/m at small force: the impedance fails
    assert math.isclose(out["spring"]["soft_rate"], soft["count"] * 20e3, rel_tol=1e-12)
    assert math.isclose(out["spring"]["stiff_rate"], stiff["count"] * (20e3 if stiff["part"] == "soft" else 1e6),
                        rel_tol=1e-12)
    assert math.isclose(out["spring"]["transition_force"], soft["count"] * 20e3 * 0.010, rel_tol=1e-12)
    stall = out["design"]["supply_pressure"] * out["design"]["piston_area"]
    assert stall / out["spring"]["stiff_rate"] <= stiff["usable_travel"] * (1 + 1e-9)
    assert "parts: soft stage" in run.stdout


def test_analyze_without_baseline_names_every_missing_key():
    # The shipped task gives seven ranges (three of the profile, four of the design) and no baseline:
    # each is one line, as a linear task's analyze reports (Problem.baseline_values).
    from codesign.spec import load_problem
    from codesign.springs_solve import baseline_values

    problem = load_problem(TASK)
    with pytest.raises(SpecError) as exc:
        baseline_values(problem)
    fields = [f for f, _ in exc.value.errors]
    assert fields == ["baseline.soft_rate", "baseline.stiff_rate", "baseline.transition_force",
                      "baseline.piston_area", "baseline.valve_rated_flow", "baseline.kappa", "baseline.I"]
    assert all("analyze needs a value" in m for _, m in exc.value.errors)


def test_stiff_stage_softer_than_the_soft_stage_is_refused():
    with pytest.raises(SpecError) as exc:
        parse_problem(_task(soft_rate={"min": "5 kN/m", "max": "500 kN/m"}, stiff_rate="2 kN/m",
                            transition_force="200 N"))
    assert [f for f, _ in exc.value.errors] == ["design.spring.stiff_rate"]
    assert "at least as stiff as the soft stage" in exc.value.errors[0][1]
    # Overlapping ranges are a task; the solve then carries the row ln k_stiff − ln k_soft ≥ 0.
    from codesign.springs_solve import _Search

    problem = parse_problem(_task(soft_rate={"min": "5 kN/m", "max": "500 kN/m"},
                                  stiff_rate={"min": "50 kN/m", "max": "5 MN/m"}, transition_force="200 N"))
    search = _Search(problem)
    names = [p.name for p in search.free]
    u = [0.5] * len(names) + [0.0]
    u[names.index("soft_rate")], u[names.index("stiff_rate")] = 1.0, 0.0  # 500 kN/m over 50 kN/m
    row = search.rows(np.array(u), {}, tuple(search.weights))[-1]
    assert math.isclose(row, math.log(50e3 / 500e3), rel_tol=1e-9)


def _profile_solution(solver=None):
    from codesign.springs_solve import ProfileSolution

    problem = parse_problem(_task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N"))
    a = analyze_profile(problem, _values())
    levels = {n: math.log(m.margin) for n, m in a.margins.items() if n in dict(problem.weights)}
    return ProfileSolution(problem, "optimal", a, levels, {}, solver=solver)


def test_profile_summary_in_the_task_files_units_and_spring_free_requirement():
    from codesign.springs_solve import summary_lines

    lines = "\n".join(summary_lines(_profile_solution()))
    # The task file says 3 cm^2, 10 L/min, 7 MPa; κ = 2 and I = 0.3 are dimensionless, referred to k(0).
    assert "piston_area: 3 cm^2" in lines and "valve_rated_flow: 10 L/min" in lines
    assert "supply_pressure: 7 MPa" in lines and "kappa: 2 (at k(0))" in lines and "I: 0.3 (at k(0))" in lines
    assert "(SI)" not in lines
    # The stall force P_s A = 7 MPa × 3 cm² = 2100 N against 1500 N: the spring does not enter it, so no
    # operating force is "its worst".
    line = next(x for x in lines.splitlines() if x.strip().startswith("force:"))
    assert f"margin {2100 / 1500:.4g}" in line and "at every force" in line and " at 0 N" not in line


def test_report_stages_text_lists_every_stage_and_the_final_levels():
    from codesign.report.spring_section import stages_text

    stages = [{"fixed": ["force", "impedance"], "level": 1.0, "kept": True},
              {"fixed": ["large_force_bandwidth"], "level": 1.5, "kept": False}]
    sol = _profile_solution({"stages": stages})
    text = stages_text(sol)
    assert "took 2 stage(s)" in text
    assert "stage 1 fixed force, impedance at 1" in text and "stage 2 fixed large_force_bandwidth at 1.5" in text
    assert "previous design stands" in text  # the second was not kept
    # Every weighted requirement's final level is listed (three here: force, impedance, large_force_bandwidth).
    final = text.split("the leximin above): ")[1]
    assert final.count(" ") + 1 == 2 * 3 and all(n in final for n in ("force", "impedance", "large_force_bandwidth"))


def test_dual_front_figure_axes_in_display_units():
    from codesign.springs_front import ProfileFront, _front_figure

    # 20 Hz and 4.8 kN/m in SI; the figure shows them in Hz and kN/m, ticks as plain numbers.
    front = ProfileFront("t", ("large_force_bandwidth", "impedance"), ("max", "min"), (None, None),
                         ((2 * math.pi * 20.0, 4806.0), (2 * math.pi * 2000.0, 4999.0)), 2)
    ax = _front_figure(front).axes[0]
    assert "(Hz)" in ax.get_xlabel() and "(kN/m)" in ax.get_ylabel() and "SI" not in ax.get_xlabel()
    x, y = ax.lines[0].get_data()
    assert np.allclose(x, [20.0, 2000.0]) and np.allclose(y, [4.806, 4.999])
    assert ax.xaxis.get_major_formatter()(1000.0, 0) == "1000"


def test_design_review_warns_of_a_slow_small_force_loop_and_gains_on_bounds():
    from codesign.springs_review import warnings_of
    from codesign.springs_solve import ProfileSolution

    data = _task(soft_rate="30 kN/m", stiff_rate="300 kN/m", transition_force="200 N")
    data["design"].update(kappa={"min": 0.1, "max": 100}, I={"min": 0.01, "max": 10})
    problem = parse_problem(data)

    def warnings(**v):
        a = analyze_profile(problem, _values(**v))
        return warnings_of(ProfileSolution(problem, "optimal", a, {}, {}))

    # ω_o = k Q_o/(P_s A²) at k(0) = 27.3 kN/m: 7.2 rad/s, 17.4× below 20 Hz; κ on its lower bound.
    w0 = ind.omega_o(SERIES, 3e-4, 7e6, 10e-3 / 60)
    got = warnings(kappa=0.1, I=0.3)
    assert len(got) == 2
    assert "small-force loop is slow" in got[0] and f"{2 * math.pi * 20 / w0:.3g}× below" in got[0]
    assert f"{w0:.3g} rad/s" in got[0]
    assert "κ = 0.1" in got[1] and "lower bound" in got[1] and "design.kappa" in got[1]
    # A stiff soft stage (k(0) = 1.5 MN/m: ω_o ≈ 397 rad/s, above 20 Hz / 10) and gains inside their
    # ranges: nothing to say.  I on its upper bound is named.
    assert warnings(soft_rate=3e6, stiff_rate=3e6, kappa=2.0, I=0.3) == []
    got = warnings(soft_rate=3e6, stiff_rate=3e6, kappa=2.0, I=10.0)
    assert len(got) == 1 and "I = 10" in got[0] and "upper bound" in got[0]


def test_simulate_times_of_a_second_and_more_in_seconds():
    from codesign.springs_sim import time_text

    assert time_text(23.6) == "23.6 s" and time_text(0.0123) == "12.3 ms"
