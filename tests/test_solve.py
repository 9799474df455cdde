"""Co-design: the GP's closed form, the leximin against an independent optimizer,
the recommendation re-checked independently, start independence, infeasibility, sensitivities."""

import json
import math
import subprocess
import sys
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import yaml

import independent as ind
from codesign import load_problem, parse_problem, size, solve

# The paper's model only: tasks of the completed plant (*_full.yaml) are checked against their own
# oracle in tests/test_full_plant.py.
PROBLEMS = sorted(str(p) for p in Path("problems").glob("*.yaml") if not p.stem.endswith("_full"))
PROTOTYPE = "problems/mit_leglab_prototype.yaml"


def _load(path):
    if path == "bandwidth-weighted":
        # The prototype with a tight, weighted force bandwidth: exercises the bandwidth grid.
        data = yaml.safe_load(Path(PROTOTYPE).read_text())
        data["requirements"]["force_bandwidth"] = "150 Hz"
        data["objective"]["weights"]["force_bandwidth"] = 1
        return parse_problem(data, source=path)
    return load_problem(path)


@lru_cache(maxsize=None)
def solved(path):
    return solve(_load(path))


def _variant(**changes):
    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    for path, value in changes.items():
        node = data
        keys = path.split("__")
        for key in keys[:-1]:
            node = node[key]
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    return parse_problem(data, source="variant.yaml")


# -- the GP ------------------------------------------------------------------


def _monomial_task():
    """Only static requirements weighted; the dynamic ones loose (defaults only)."""
    return _variant(
        requirements={"force": "2000 N", "large_force_bandwidth": "20 Hz", "force_resolution": "2 N"},
        objective={"weights": {"large_force_bandwidth": 1, "force_resolution": 1}},
    )


def test_gp_and_nlp_meet_the_closed_form_optimum():
    problem = _monomial_task()
    P_s, Q_o, delta = 20e6, 9.7e-3 / 60, 1.6e-6
    F, w_req, F_res = 2000.0, 2 * math.pi * 20, 2.0
    # ω_o/ω_req and F_res/(k_s δ) trade through k_s; their product grows as A shrinks,
    # so A sits on the force bound and k_s balances the two margins.
    A = F / P_s
    k_s = math.sqrt(F_res * w_req * P_s * A**2 / (delta * Q_o))
    level = 0.5 * math.log(F_res * Q_o / (delta * w_req * P_s * A**2))
    sizing = size(problem)
    assert sizing.feasible
    assert abs(math.log(sizing.start["piston_area"] / A)) < 1e-6
    assert abs(math.log(sizing.start["spring_rate"] / k_s)) < 1e-6
    assert abs(sizing.levels["large_force_bandwidth"] - level) < 1e-6
    nlp = solve(problem)
    d = nlp.analysis.design
    assert abs(math.log(d.piston_area / A)) < 1e-6
    assert abs(math.log(d.spring_rate / k_s)) < 1e-6
    for name in ("large_force_bandwidth", "force_resolution"):
        assert abs(nlp.levels[name] - sizing.levels[name]) < 1e-6


def test_gp_windows_are_the_paper_spring_bounds():
    """Steps 2–3: k_s from the ω_o floor (at the smallest area) to the resolution cap."""
    problem = _monomial_task()
    sizing = size(problem)
    lo, hi = sizing.windows["spring_rate"]
    A_min = 2000.0 / 20e6
    assert math.isclose(lo, 2 * math.pi * 20 * 20e6 * A_min**2 / (9.7e-3 / 60), rel_tol=1e-6)
    assert math.isclose(hi, 2.0 / 1.6e-6, rel_tol=1e-6)


# -- the recommendation ---------------------------------------------------------


@pytest.mark.parametrize("path", PROBLEMS + ["bandwidth-weighted"])
def test_recommendation_meets_every_requirement_independently(path):
    solution = solved(path)
    assert solution.status == "optimal"
    design = solution.analysis.design.to_dict()
    for name, lm in ind.log_margins(solution.problem, design).items():
        assert lm >= 0.0, f"{name}: ln margin {lm}"
    # and the solver's own levels are the independent margins / weights
    lm = ind.log_margins(solution.problem, design)
    for name, w in solution.problem.weights:
        assert abs(lm[name] / w - solution.levels[name]) < 1e-6


@pytest.mark.parametrize("path", PROBLEMS + ["bandwidth-weighted"])
def test_leximin_matches_an_independent_optimizer(path):
    solution = solved(path)
    levels, _ = ind.independent_leximin(solution.problem)
    assert np.max(np.abs(np.array(solution.leximin) - levels)) < 0.005


def test_spring_lands_in_the_geometric_middle_of_its_window():
    """DESIGN.md: with the paper's numbers the spring sits midway (in log) between the
    ω_o floor and the impedance ceiling, both computed independently at the optimum."""
    solution = solved(PROTOTYPE)
    d = solution.analysis.design.to_dict()
    P_s, A, Q_o = d["supply_pressure"], d["piston_area"], d["valve_rated_flow"]
    k_floor = 2 * math.pi * 20 * P_s * A**2 / Q_o
    # Impedance ceiling on k_s with the gains re-scaled to keep κ, I, V: the peak scales
    # with k_s at fixed dimensionless groups and fixed band ratio, which needs ω_o fixed;
    # so measure it as the margin: k_ceiling = k_s × impedance margin.
    lm = ind.log_margins(solution.problem, d)
    k_ceiling = d["spring_rate"] * math.exp(lm["impedance"])
    assert abs(math.log(d["spring_rate"]) - 0.5 * (math.log(k_floor) + math.log(k_ceiling))) < 1e-5


def test_spring_bounds_are_where_each_margin_reaches_one():
    """ω_o ∝ k_s and resolution ∝ k_s: each bound is k_s moved by its own margin."""
    from codesign.sizing import spring_bounds

    solution = solved(PROTOTYPE)
    d = solution.analysis.design.to_dict()
    lm = ind.log_margins(solution.problem, d)
    bounds = spring_bounds(solution.problem, d)
    assert bounds["large_force_bandwidth"][0] == "lower"
    assert math.isclose(bounds["large_force_bandwidth"][1], d["spring_rate"] * math.exp(-lm["large_force_bandwidth"]),
                        rel_tol=1e-9)
    assert bounds["force_resolution"][0] == "upper"
    assert math.isclose(bounds["force_resolution"][1], d["spring_rate"] * math.exp(lm["force_resolution"]),
                        rel_tol=1e-9)


def test_same_input_same_output():
    a = solve(load_problem(PROTOTYPE))
    b = solve(load_problem(PROTOTYPE))
    assert a.to_json() == b.to_json()


def _task_variants(n=4, seed=5):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append(_variant(
            requirements__large_force_bandwidth=f"{20 * math.exp(rng.uniform(-0.5, 0.3)):.4g} Hz",
            requirements__impedance={"max": f"{10 * math.exp(rng.uniform(-0.4, 0.6)):.4g} kN/m",
                                     "up_to": f"{3 * math.exp(rng.uniform(-0.3, 0.3)):.4g} Hz"},
            design__valve_bandwidth=f"{107 * math.exp(rng.uniform(-0.4, 0.6)):.4g} Hz",
        ))
    return out


@pytest.mark.parametrize("problem", _task_variants(), ids=lambda p: "variant")
def test_no_start_dependence(problem):
    a = solve(problem, seed=1)
    b = solve(problem, seed=2)
    assert a.status == b.status == "optimal"
    assert np.allclose(a.leximin, b.leximin, atol=1e-6, rtol=0)


# -- infeasible tasks -----------------------------------------------------------

P_S, Q_O = 20e6, 9.7e-3 / 60


def test_force_beyond_the_largest_piston_is_infeasible_by_the_gp():
    problem = _variant(requirements__force="12 kN", requirements__power=None,
                       objective={"weights": {"large_force_bandwidth": 1, "impedance": 1}})
    solution = solve(problem)
    assert solution.status == "infeasible" and solution.infeasibility.static
    assert "force" in solution.infeasibility.conflicting
    # Alone, the force falls to what the largest feasible piston gives: the area is capped
    # by ω_o ≥ 20 Hz with the spring at its resolution cap, A² ≤ k_max Q_o/(P_s ω_req).
    k_max = 2.0 / 1.6e-6
    A_max = math.sqrt(k_max * Q_O / (P_S * 2 * math.pi * 20))
    alone = {r.requirement: r for r in solution.infeasibility.alone}
    assert math.isclose(alone["force"].relaxed, P_S * A_max, rel_tol=1e-4)


def test_issue_example_names_both_conflicting_requirements(tmp_path):
    path = tmp_path / "tight.yaml"
    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    data["requirements"]["large_force_bandwidth"] = "60 Hz"
    data["requirements"]["impedance"] = {"max": "500 N/m", "up_to": "3 Hz"}
    path.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "-o", str(tmp_path / "out"),
                           "--json"], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "infeasible"
    alone = {r["requirement"]: r for r in out["infeasibility"]["alone"]}
    assert {"large_force_bandwidth", "impedance"} <= set(alone)
    assert alone["impedance"]["relaxed"] > 500 and alone["large_force_bandwidth"]["relaxed"] < 2 * math.pi * 60
    # Each relaxation alone really is feasible: re-solve with it.
    for name, row in alone.items():
        relaxed = yaml.safe_load(path.read_text())
        if name == "impedance":
            relaxed["requirements"]["impedance"]["max"] = f"{row['relaxed'] * 1.001!r} N/m"  # units required
        elif name == "large_force_bandwidth":
            relaxed["requirements"]["large_force_bandwidth"] = f"{row['relaxed'] / (2 * math.pi) * 0.999!r} Hz"
        else:
            continue
        assert solve(parse_problem(relaxed)).status == "optimal"
    assert (tmp_path / "out" / "design.json").exists()
    # The closest design is reported, and it fails a requirement in conflict.
    assert not all(r["met"] for r in out["requirements"].values())


@pytest.mark.parametrize("changes", [
    {"requirements__speed": "3 m/s"},  # Q_o/A ≤ 9.7 L/min / 0.5 cm² = 3.23 m/s, but force needs A ≥ 1 cm²
    {"requirements__force_resolution": "0.05 N"},  # k_s ≤ 31 kN/m but the ω_o floor needs ≥ 150 kN/m
    {"requirements__spring_travel": "0.1 mm"},  # k_s ≥ P_s A / 0.1 mm = 20 MN/m > 2 MN/m
    {"requirements__phase_margin": "89.9 deg", "requirements__force_bandwidth": "100 Hz"},
])
def test_infeasible_variants_are_answers(changes):
    solution = solve(_variant(**changes))
    assert solution.status == "infeasible"
    assert solution.infeasibility.conflicting


# -- sensitivities ----------------------------------------------------------------


def _relaxed(problem, name):
    req = problem.requirement(name)
    # 1 % looser, written without the package's own helper.
    factor = 0.99 if req.sense == "min" else 1.01
    new = replace(req, required=req.required * factor)
    return replace(problem, requirements=tuple(new if r.name == name else r for r in problem.requirements))


@pytest.mark.parametrize("name", ["power", "large_force_bandwidth", "impedance", "phase_margin"])
def test_sensitivities_match_finite_differences(name):
    base = solved(PROTOTYPE)
    sens = base.sensitivities[name]
    after = solve(_relaxed(base.problem, name))
    held = sens.holds[0]
    fd = after.levels[held] - base.levels[held]
    assert math.isclose(fd, sens.level_gain, rel_tol=0.03, abs_tol=2e-5)
