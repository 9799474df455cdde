"""The completed plant (issue 13) against an oracle built from the physical equations (tests/oracle_full.py).

Every combination of the new terms — oil column, piston mass, valve second-order
stage, zero-order hold, computation delay, single rod — on random designs; the
limits that give back the paper's model; mutations the checks must catch; the
single rod's ratings by hand.
"""

import itertools
import math

import independent as ind
import numpy as np
import oracle_full as orc
import pytest

from codesign import loopshape, plant
from codesign.metrics import Design, evaluate
from codesign.spec import SpecError, parse_problem

IMP_BAND_HZ, PASS_BAND_HZ = 3.0, 100.0

TASK = {
    "requirements": {"impedance": {"max": "10 kN/m", "up_to": f"{IMP_BAND_HZ} Hz"},
                     "passive": {"up_to": f"{PASS_BAND_HZ} Hz"}, "gain_margin": "6 dB"},
    "design": {"supply_pressure": "20 MPa", "valve_rated_flow": "9.7 L/min", "valve_bandwidth": "107 Hz",
               "spring_rate": {"min": "20 kN/m", "max": "2 MN/m"}, "piston_area": {"min": "0.5 cm^2", "max": "5 cm^2"},
               "kappa": {"min": 0.1, "max": 100}, "I": {"min": 0.01, "max": 10}},
}
PROBLEM = parse_problem(TASK)

# terms: oil (β, V), mass (needs oil), valve stage, hold, delay, rod
COMBOS = [c for c in itertools.product([0, 1], repeat=6) if not (c[1] and not c[0])]


def _random_design(combo, rng):
    oil, mass, valve, hold, delay, rod = combo
    A = rng.uniform(0.8e-4, 3e-4)
    d = {"k_s": rng.uniform(5e4, 1e6), "A": A, "P_s": 20e6, "Q_o": rng.uniform(5, 20) / 60e3,
         "tau_v": 1 / (2 * math.pi * rng.uniform(60, 200)), "kappa": rng.uniform(0.5, 4), "I": rng.uniform(0.05, 0.8)}
    if oil:
        d["beta"], d["V_oil"] = rng.uniform(0.5e9, 1.5e9), rng.uniform(2e-6, 20e-6)
    if mass:
        d["m_p"], d["z_h"] = rng.uniform(0.05, 1.0), rng.uniform(0.05, 0.3)
    if valve:
        d["w_v"], d["z_v"] = 2 * math.pi * rng.uniform(400, 1500), rng.uniform(0.1, 0.7)
    if hold:
        d["T"] = 1 / rng.uniform(1e3, 1e4)
    if delay:
        d["T_d"] = rng.uniform(0.1, 1.0) * d.get("T", 2e-4)
    if rod:
        d["rod"] = math.sqrt(4 / math.pi * A * rng.uniform(0.1, 0.5))
    return d


def _codesign(d):
    values = {"spring_rate": d["k_s"], "piston_area": d["A"], "supply_pressure": d["P_s"],
              "valve_rated_flow": d["Q_o"], "valve_time_constant": d["tau_v"], "kappa": d["kappa"], "I": d["I"]}
    keys = {"beta": "bulk_modulus", "V_oil": "oil_volume", "m_p": "piston_mass", "z_h": "hydraulic_damping",
            "w_v": "valve_natural_frequency", "z_v": "valve_damping", "T_d": "control_delay", "rod": "rod_diameter"}
    values.update({v: d[k] for k, v in keys.items() if k in d})
    if "T" in d:
        values["control_rate"] = 2 * math.pi / d["T"]
    return Design.from_mapping(values)


def _designs():
    rng = np.random.default_rng(13)
    return [(combo, _random_design(combo, rng)) for combo in COMBOS]


DESIGNS = _designs()


def test_every_combination_of_terms_is_drawn():
    assert len(DESIGNS) >= 40
    assert len({c for c, _ in DESIGNS}) == len(COMBOS)


@pytest.mark.parametrize("k", range(len(DESIGNS)))
def test_completed_plant_matches_the_physical_oracle(k):
    combo, d = DESIGNS[k]
    analysis = evaluate(PROBLEM, _codesign(d))
    m = analysis.metrics
    directions = ["extend", "retract"] if d.get("rod") else ["extend"]
    ref = [orc.figures(d, dr, 2 * math.pi * IMP_BAND_HZ, 2 * math.pi * PASS_BAND_HZ) for dr in directions]
    stable = [orc.stable(d, dr) for dr in directions]
    assert m["stable"] is all(stable), (combo, stable)
    if not all(stable):
        return  # margins of an unstable loop are not compared
    assert math.isclose(m["closed_loop_bandwidth"], min(r["bandwidth"] for r in ref), rel_tol=5e-3)
    assert math.isclose(m["impedance_peak"], max(r["impedance"] for r in ref), rel_tol=5e-3)
    assert abs(m["resonance_peak_db"] - max(r["peak_db"] for r in ref)) < 0.05
    assert abs(m["phase_margin_deg"] - min(r["pm"] for r in ref)) < 0.3
    gm = min(r["gm"] for r in ref)
    assert (math.isinf(gm) and math.isinf(m["gain_margin_db"])) or abs(m["gain_margin_db"] - gm) < 0.1
    assert abs(m["passivity_index"] - min(r["passivity"] for r in ref)) < 1e-3


@pytest.mark.parametrize("k", range(0, len(DESIGNS), 3))
def test_nyquist_on_the_exact_loop_agrees_with_the_poles(k):
    _, d = DESIGNS[k]
    design = _codesign(d)
    for inst_stable, unstable_nyq in _stability_routes(design):
        assert inst_stable == (unstable_nyq == 0)


def _stability_routes(design):
    from codesign import scenarios

    out = []
    for inst in scenarios.instances(None, design.to_dict()):
        v = inst.values
        st = plant.static_expressions(v["spring_rate"], v["piston_area"], v["supply_pressure"],
                                      v["valve_rated_flow"], v["valve_time_constant"], 0.0, 1.0)
        w_o, V = float(st["omega_o"]), float(st["V"])
        groups = plant.extended_groups(v, w_o, v["spring_rate"], v.get("oil_stiffness"))
        p = loopshape.poles(v["kappa"], v["I"], V, groups)
        out.append((bool(np.all(p.real < 0)), loopshape.nyquist_unstable(v["kappa"], v["I"], V, groups)))
    return out


def test_unstable_designs_are_found_unstable_by_every_route():
    """A high loop gain with a slow hold and a delay is unstable: poles, Nyquist and python-control agree."""
    d = {"k_s": 3e5, "A": 1.29e-4, "P_s": 20e6, "Q_o": 9.7 / 60e3, "tau_v": 1 / (2 * math.pi * 107),
         "kappa": 30.0, "I": 0.3, "T": 1e-3, "T_d": 5e-4}
    design = _codesign(d)
    assert orc.stable(d, "extend") is False
    assert evaluate(PROBLEM, design).metrics["stable"] is False
    assert all(not s and n > 0 for s, n in _stability_routes(design))


# -- the limits: the paper's model ------------------------------------------------------------

PROTOTYPE = {"k_s": 315e3, "A": 1.29e-4, "P_s": 20e6, "Q_o": 9.7 / 60e3, "tau_v": 1 / (2 * math.pi * 107),
             "kappa": 2.0, "I": 0.3}


@pytest.mark.parametrize("limit", [
    {"beta": 1e16, "V_oil": 1e-6},                                   # β → ∞
    {"beta": 1e16, "V_oil": 1e-6, "m_p": 1e-12, "z_h": 0.1},         # m_p → 0 (and stiff oil)
    {"w_v": 2 * math.pi * 1e7, "z_v": 0.5},                          # ω_v → ∞
    {"T": 1e-9},                                                     # T → 0
    {"T": 1e-9, "T_d": 1e-10},
])
def test_limits_recover_the_first_wave(limit):
    d = dict(PROTOTYPE, **limit)
    full = evaluate(PROBLEM, _codesign(d)).metrics
    ideal_problem = parse_problem({"requirements": {"impedance": TASK["requirements"]["impedance"]},
                                   "design": TASK["design"]})
    ideal = evaluate(ideal_problem, _codesign(PROTOTYPE)).metrics
    V = ideal["V"]
    # the first wave's numbers, and the paper's closed forms
    assert math.isclose(full["closed_loop_bandwidth"], ideal["closed_loop_bandwidth"], rel_tol=1e-5)
    assert math.isclose(full["impedance_peak"], ideal["impedance_peak"], rel_tol=1e-5)
    assert abs(full["resonance_peak_db"] - ideal["resonance_peak_db"]) < 1e-4
    assert abs(full["phase_margin_deg"] - ind.phase_margin_deg(2.0, 0.3, V)) < 1e-3
    assert full["stable"] is True


def test_oil_column_in_series_with_the_spring():
    """Incompressible piston, soft oil, no mass: the spring force sees k_s k_h/(k_s + k_h) at high
    frequency (the impedance tends to the series stiffness)."""
    d = dict(PROTOTYPE, beta=1e9, V_oil=10e-6)
    kh = orc.k_h(d)
    assert math.isclose(kh, 2 * 1e9 * d["A"] ** 2 / 10e-6, rel_tol=1e-12)  # DESIGN.md's 2βA²/V
    m = evaluate(PROBLEM, _codesign(d)).metrics
    assert math.isclose(m["hydraulic_stiffness"], kh, rel_tol=1e-12)
    Zhigh = abs(orc.Z(d, "extend", np.array([1e6]))[0])
    assert math.isclose(Zhigh, d["k_s"] * kh / (d["k_s"] + kh), rel_tol=1e-3)


# -- single rod: the ratings by hand ------------------------------------------------------------

def test_single_rod_ratings_by_hand():
    """Table I: A1 = 1.29 cm², A2 = 0.97 cm² (rod 6.38 mm): retracting, the force is P_s A2, the
    speed Q_o/A2 and ω_o = k_s Q_o/(P_s A2²)."""
    A1, A2 = 1.29e-4, 0.97e-4
    rod = math.sqrt(4 * (A1 - A2) / math.pi)
    d = dict(PROTOTYPE, rod=rod)
    m = evaluate(PROBLEM, _codesign(d)).metrics
    assert math.isclose(m["max_force"], 20e6 * A1, rel_tol=1e-12)
    assert math.isclose(m["max_force_retract"], 20e6 * A2, rel_tol=1e-12)  # 1940 N
    assert math.isclose(m["no_load_speed_retract"], d["Q_o"] / A2, rel_tol=1e-12)
    assert math.isclose(m["omega_o_retract"], 315e3 * d["Q_o"] / (20e6 * A2**2), rel_tol=1e-12)
    task = dict(TASK, requirements={"force": "2000 N", "speed": "0.5 m/s"})
    analysis = evaluate(parse_problem(task), _codesign(d))
    assert analysis.directions["force"] == "retract" and not analysis.requirements["force"].met
    assert analysis.directions["speed"] == "extend"
    assert math.isclose(analysis.requirements["force"].achieved, 20e6 * A2, rel_tol=1e-12)


def test_a_rod_as_thick_as_the_bore_is_refused():
    task = {**TASK, "design": dict(TASK["design"], rod_diameter="8 mm")}  # π 8²/4 mm² = 0.503 cm² ≥ 0.5 cm²
    with pytest.raises(SpecError) as info:
        parse_problem(task)
    assert any(path == "design.rod_diameter" for path, _ in info.value.errors)


def test_a_delay_of_many_sample_periods_is_refused():
    task = {**TASK, "design": dict(TASK["design"], control_rate="2 kHz", control_delay="10 ms")}
    with pytest.raises(SpecError) as info:
        parse_problem(task)
    assert [p for p, _ in info.value.errors] == ["design.control_delay"]


# -- mutations: the oracle comparison must catch a wrong model ------------------------------------

@pytest.mark.parametrize("mutation", ["hold_without_half_sample", "oil_ratio_dropped"])
def test_mutations_are_caught(monkeypatch, mutation):
    _, d = next((c, d) for c, d in DESIGNS if c[0] and c[3] and not c[1])  # oil and hold, no mass
    ref = orc.figures(d, "extend", 2 * math.pi * IMP_BAND_HZ, 2 * math.pi * PASS_BAND_HZ)
    original = plant.extra_factors

    def mutated(groups, W):
        g = dict(groups)
        if mutation == "hold_without_half_sample":
            g["th"] = g["th"] * 0.5
        else:
            g["r"] = 1.0
        return original(g, W)

    monkeypatch.setattr(plant, "extra_factors", mutated)
    d_no_rod = {k: v for k, v in d.items() if k != "rod"}
    m = evaluate(PROBLEM, _codesign(d_no_rod)).metrics
    ref = orc.figures(d_no_rod, "extend", 2 * math.pi * IMP_BAND_HZ, 2 * math.pi * PASS_BAND_HZ)
    wrong = (abs(m["phase_margin_deg"] - ref["pm"]) >= 0.3
             or not math.isclose(m["closed_loop_bandwidth"], ref["bandwidth"], rel_tol=5e-3)
             or not math.isclose(m["impedance_peak"], ref["impedance"], rel_tol=5e-3))
    assert wrong


# -- solve: the recommendation meets every requirement on the oracle, in both directions ------------

def _oracle_dict(design):
    v = design.to_dict()
    d = {"k_s": v["spring_rate"], "A": v["piston_area"], "P_s": v["supply_pressure"], "Q_o": v["valve_rated_flow"],
         "tau_v": v["valve_time_constant"], "kappa": v["kappa"], "I": v["I"]}
    keys = {"bulk_modulus": "beta", "oil_volume": "V_oil", "piston_mass": "m_p", "hydraulic_damping": "z_h",
            "valve_natural_frequency": "w_v", "valve_damping": "z_v", "control_delay": "T_d", "rod_diameter": "rod"}
    d.update({k2: v[k] for k, k2 in keys.items() if k in v})
    if "control_rate" in v:
        d["T"] = 2 * math.pi / v["control_rate"]
    return d


def _check_on_oracle(problem, design):
    d = _oracle_dict(design)
    req = {r.name: r for r in problem.requirements}
    directions = ["extend", "retract"] if d.get("rod") else ["extend"]
    for dr in directions:
        A = orc.area(d, dr)
        assert orc.stable(d, dr), dr
        fig = orc.figures(d, dr, req["impedance"].band, req["passive"].band if "passive" in req else 1.0)
        if "force" in req:
            assert d["P_s"] * A >= req["force"].required * (1 - 1e-6), dr
        if "speed" in req:
            assert d["Q_o"] / A >= req["speed"].required * (1 - 1e-6), dr
        if "power" in req:  # eq 7 on this direction's area
            r = req["power"]
            assert d["Q_o"] / A * math.sqrt(max(0.0, 1 - r.point_force / (d["P_s"] * A))) >= r.required * (1 - 1e-6)
        if "large_force_bandwidth" in req:
            assert d["k_s"] * d["Q_o"] / (d["P_s"] * A**2) >= req["large_force_bandwidth"].required * (1 - 1e-6)
        assert fig["bandwidth"] >= req["force_bandwidth"].required * (1 - 1e-5), dr
        assert fig["impedance"] <= req["impedance"].required * (1 + 1e-5), dr
        assert fig["pm"] >= req["phase_margin"].required - 1e-3, dr
        assert fig["peak_db"] <= req["resonance_peak"].required + 1e-4, dr
        if "gain_margin" in req:
            assert fig["gm"] >= req["gain_margin"].required - 1e-3, dr
        if "passive" in req:
            assert fig["passivity"] >= -1e-9, dr


def test_solve_full_prototype_meets_every_requirement_on_the_oracle(tmp_path):
    from codesign import load_problem
    from codesign.optimize import solve

    problem = load_problem("problems/mit_leglab_full.yaml")
    solution = solve(problem)
    assert solution.status == "optimal"
    _check_on_oracle(problem, solution.analysis.design)
    # the single rod's retraction is what limits the force, as the review names it
    assert solution.analysis.directions["force"] == "retract"
    # the report's section on the completed plant: the model table, k_h against k_s, the open loop
    from codesign.report import write_report
    from codesign.review import prepare

    write_report(prepare(solution), tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "The completed plant" in md and "figures/open_loop.svg" in md
    k_h = solution.analysis.metrics["hydraulic_stiffness"]
    assert f"k_h/k_s = {k_h / solution.analysis.design.spring_rate:.3g}" in md
    assert "retract" in md and "ideal model" in md


def test_solve_an_unseen_task_with_every_term():
    """The quadruped knee (problems/quadruped_knee.yaml) made real: single rod, oil, piston mass, a
    miniature valve's second stage, a 1 kHz digital PI; gain margin and passivity required."""
    import yaml

    from codesign.optimize import solve

    with open("problems/quadruped_knee.yaml") as fh:
        task = yaml.safe_load(fh)
    task["requirements"].update({"gain_margin": "6 dB", "passive": {"up_to": "50 Hz"}})
    task["design"].update({"rod_diameter": "6 mm", "bulk_modulus": "1.2 GPa", "oil_volume": "3 cm^3",
                           "piston_mass": "0.08 kg", "valve_natural_frequency": "600 Hz", "valve_damping": 0.3,
                           "control_rate": "1 kHz", "control_delay": "200 us"})
    problem = parse_problem(task)
    solution = solve(problem)
    assert solution.status == "optimal"
    _check_on_oracle(problem, solution.analysis.design)


# -- the nonlinear model: small signal against the completed linear model (and the oracle) ---------

@pytest.mark.parametrize("terms", [
    {"bulk_modulus": 1e9, "oil_volume": 4e-6, "piston_mass": 0.1, "hydraulic_damping": 0.1,
     "valve_natural_frequency": 2 * math.pi * 800, "valve_damping": 0.15,
     "control_rate": 2 * math.pi * 2000, "control_delay": 1e-4},                      # every term
    {"bulk_modulus": 0.7e9, "oil_volume": 10e-6, "valve_natural_frequency": 2 * math.pi * 500,
     "valve_damping": 0.4},                                                           # continuous PI, no mass
], ids=["every-term", "continuous"])
def test_nonlinear_small_signal_matches_the_completed_linear_model(terms):
    from codesign.simulate import Actuator, small_signal

    d = dict(PROTOTYPE, beta=terms["bulk_modulus"], V_oil=terms["oil_volume"])
    design = Design(315e3, 1.29e-4, 20e6, 9.7 / 60e3, 1 / (2 * math.pi * 107), 2.0, 0.3, **terms)
    mapping = {"piston_mass": "m_p", "hydraulic_damping": "z_h", "valve_natural_frequency": "w_v",
               "valve_damping": "z_v", "control_delay": "T_d"}
    d.update({v: terms[k] for k, v in mapping.items() if k in terms})
    if "control_rate" in terms:
        d["T"] = 2 * math.pi / terms["control_rate"]
    act = Actuator.of(design)
    omegas = np.array([1.0, 2.5]) * act.omega_o
    ss = small_signal(act, omegas)
    ref = orc.T(d, "extend", omegas)  # the oracle's completed linear model
    assert np.all(np.abs(ss.linear_gain / np.abs(ref) - 1) < 1e-9)  # the package's linear model is the oracle's
    assert np.all(np.abs(ss.gain / np.abs(ref) - 1) < 0.03)
    dphase = (ss.phase_deg - np.degrees(np.angle(ref)) + 180) % 360 - 180
    assert np.all(np.abs(dphase) < 5.0)


# -- the task file: the new keys and requirements ---------------------------------------------------

def test_gain_margin_of_the_paper_loop_is_infinite_and_null_in_json():
    """The paper's loop never reaches −180° (its phase stays above it: V > I), so it has no gain margin."""
    design = _codesign(PROTOTYPE)
    analysis = evaluate(PROBLEM, design)
    assert math.isinf(analysis.metrics["gain_margin_db"])
    assert analysis.requirements["gain_margin"].met
    assert analysis.to_json()["metrics"]["gain_margin_db"] is None


@pytest.mark.parametrize("design,path", [
    ({"piston_mass": "0.1 kg"}, "design.piston_mass"),                          # mass without oil
    ({"bulk_modulus": "1 GPa"}, "design.oil_volume"),                           # β without its volume
    ({"valve_damping": 0.3}, "design.valve_damping"),                           # damping of no stage
    ({"oil_volume": "4 kg"}, "design.oil_volume"),                              # wrong dimension
    ({"valve_natural_frequency": "-800 Hz"}, "design.valve_natural_frequency"),  # not positive
])
def test_inconsistent_plant_keys_are_refused_by_name(design, path):
    task = {**TASK, "design": dict(TASK["design"], **design)}
    with pytest.raises(SpecError) as info:
        parse_problem(task)
    assert path in [p for p, _ in info.value.errors]


def test_baseline_takes_the_new_keys_and_refuses_absent_ones():
    task = {**TASK, "design": dict(TASK["design"], rod_diameter="6 mm"),
            "baseline": {"spring_rate": "315 kN/m", "piston_area": "1.29 cm^2", "kappa": 2, "I": 0.3,
                         "rod_diameter": "5 mm"}}
    problem = parse_problem(task)
    assert math.isclose(problem.baseline_values()["rod_diameter"], 5e-3, rel_tol=1e-12)
    task["baseline"]["piston_mass"] = "0.1 kg"
    with pytest.raises(SpecError) as info:
        parse_problem(task)
    assert [p for p, _ in info.value.errors] == ["baseline.piston_mass"]


def test_analyze_table_names_the_worse_direction_of_a_single_rod(capsys):
    # By hand: retracting, the rod takes π d²/4 off the piston area, so the stall force P_s (A − π d²/4)
    # is the smaller; extending, the larger area gives the smaller speed Q_o / A.
    from codesign.cli import main

    assert main(["analyze", "problems/mit_leglab_full.yaml"]) in (0, 1)
    lines = capsys.readouterr().out.splitlines()
    header = next(line for line in lines if line.startswith("requirement "))
    assert header.split()[-2:] == ["worse", "direction"]
    rows = {line.split()[0]: line.split()[-1] for line in lines if line.split()[:1] in (["force"], ["speed"])}
    assert rows == {"force": "retract", "speed": "extend"}
