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
import shared
from codesign import load_problem, parse_problem, size, solve
from codesign.report.text import solution_summary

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
    # a shipped task's solve is the one tests/shared.py keeps for the other files too
    return solve(_load(path)) if path == "bandwidth-weighted" else shared.solved(path)


def _on_solved(path):
    """Tests of the same cached solve run in one worker (pytest-xdist), so it is solved once (the
    hopping leg's group is tests/shared.py's, with the report's and the duty cycle's tests)."""
    return shared.on_hop() if path == shared.HOP else pytest.mark.xdist_group(f"solved:{path}")


def _solved_paths():
    return [pytest.param(path, marks=_on_solved(path)) for path in PROBLEMS + ["bandwidth-weighted"]]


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


@pytest.mark.parametrize("path", _solved_paths())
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


@pytest.mark.parametrize("path", _solved_paths())
def test_leximin_matches_an_independent_optimizer(path):
    solution = solved(path)
    levels, _ = ind.independent_leximin(solution.problem)
    assert np.max(np.abs(np.array(solution.leximin) - levels)) < 0.005


@_on_solved(PROTOTYPE)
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


@_on_solved(PROTOTYPE)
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
    # printed rounded outward (down, for a floor) to three significant digits
    assert P_S * A_max * (1 - 0.01) <= alone["force"].relaxed <= P_S * A_max


def test_a_power_point_beyond_the_supply_is_named_once_as_powers_speed_and_force():
    # 3000 N at 0.9 m/s is 2.7 kW; eq 7's curve gives at most v = 2/(3√3)·P_s·Q_o/F at F (over every
    # piston area, the optimum at F = 2/3·P_s·A): 0.415 m/s at 3000 N, whatever the other requirements.
    problem = _variant(requirements__power={"force": "3000 N", "speed": "0.9 m/s"})
    solution = solve(problem)
    inf = solution.infeasibility
    assert solution.status == "infeasible" and inf.static
    assert set(inf.conflicting) == {"power", "power.force"}
    alone = {r.field: r for r in inf.alone}
    v_max = 2.0 / (3.0 * math.sqrt(3.0)) * P_S * Q_O / 3000.0
    assert v_max * (1 - 0.01) <= alone["requirements.power.speed"].relaxed <= v_max
    f_max = 2.0 / (3.0 * math.sqrt(3.0)) * P_S * Q_O / 0.9
    assert f_max * (1 - 0.01) <= alone["requirements.power.force"].relaxed <= f_max
    line = next(s for s in inf.sentences() if s.startswith("the requirements in conflict"))
    assert line == "the requirements in conflict: power (its speed and its force)"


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


@_on_solved(PROTOTYPE)
@pytest.mark.parametrize("name", ["power", "large_force_bandwidth", "impedance", "phase_margin"])
def test_sensitivities_match_finite_differences(name):
    base = solved(PROTOTYPE)
    sens = base.sensitivities[name]
    after = solve(_relaxed(base.problem, name))
    held = sens.holds[0]
    fd = after.levels[held] - base.levels[held]
    assert math.isclose(fd, sens.level_gain, rel_tol=0.03, abs_tol=2e-5)


# -- issue 12: a solver that always answers ---------------------------------------


@pytest.mark.parametrize("peak", ["0.7 dB", "0.8 dB", "1.25 dB", "2.5 dB"])
def test_resonance_peaks_that_used_to_fail_the_dense_check_solve(peak):
    """These exited 1 ("the optimum fails the independent check"); the task is feasible
    (0.5 dB, tighter, solves), so the answer must be an optimum that the independent
    implementation (a dense grid refined by scipy) finds meeting every requirement."""
    solution = solve(_variant(requirements__resonance_peak=peak))
    assert solution.status == "optimal"
    lm = ind.log_margins(solution.problem, solution.analysis.design.to_dict())
    assert min(lm.values()) >= -1e-9, lm


def test_impedance_at_an_awkward_value_solves():
    solution = solve(_variant(requirements__impedance={"max": "25198.420997897 N/m", "up_to": "3 Hz"}))
    assert solution.status == "optimal"
    assert min(ind.log_margins(solution.problem, solution.analysis.design.to_dict()).values()) >= -1e-9


@_on_solved(PROTOTYPE)
def test_a_warm_stage_that_ipopt_calls_infeasible_is_retried(monkeypatch):
    """IPOPT saying Infeasible_Problem_Detected in a later leximin stage (the previous stage's
    point meets every hold, so it is wrong) must not end the solve: same leximin as without."""
    from codesign.nlp import CoDesignNLP

    reference = solved(PROTOTYPE)
    real_run = CoDesignNLP.run
    failed = []

    def flaky(self, x0, a, b, **kw):
        if kw.get("lam") is not None and not failed:  # the first warm stage
            failed.append(True)
            ok, status, x, lam_g, f, params = real_run(self, x0, a, b, **kw)
            return False, "Infeasible_Problem_Detected", x, lam_g, f, params
        return real_run(self, x0, a, b, **kw)

    monkeypatch.setattr(CoDesignNLP, "run", flaky)
    solution = solve(load_problem(PROTOTYPE))
    assert failed and solution.status == "optimal"
    # the retried stage holds the earlier levels 1e-7 looser, which a flat optimum turns
    # into a little more for the next level: the first level agrees closely, the rest to 1e-3
    assert abs(solution.leximin[0] - reference.leximin[0]) < 1e-6
    assert np.allclose(solution.leximin, reference.leximin, atol=1e-3)


def test_an_iteration_limit_is_continued(monkeypatch):
    """Maximum_Iterations_Exceeded from IPOPT is continued from where it stopped, not an error."""
    from codesign.nlp import CoDesignNLP

    problem = load_problem(PROTOTYPE)
    nlp = CoDesignNLP(problem)
    real = nlp.solver
    calls = []

    class Limited:
        def __call__(self, **args):
            calls.append(1)
            out = real(**args)
            self.status = "Maximum_Iterations_Exceeded" if len(calls) == 1 else real.stats()["return_status"]
            return out

        def stats(self):
            return {"return_status": self.status}

    nlp.solver = Limited()
    sizing = size(problem)
    from codesign.optimize import _starts

    a, b = nlp.base_ab()
    ok, status, x, *_ = nlp.run(_starts(nlp, sizing)[0], a, b)
    assert len(calls) == 2 and ok and status == "Solve_Succeeded"


# -- issue 12: diagnoses a user can act on -------------------------------------------


def _data(**changes):
    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    for path, value in changes.items():
        node = data
        keys = path.split("__")
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
    return data


def _apply(data, changes):
    from random_tasks import set_path

    for path, text in changes.items():
        data = set_path(data, path, text)
    return parse_problem(data)


def test_a_design_bound_in_conflict_is_named_and_its_relaxation_works():
    """Piston area 0.5…0.6 cm²: stall ≤ 1200 N < the 2000 N asked, so the bound itself conflicts.
    The verdict used to be "the requirements in conflict: " and nothing after it."""
    data = _data(design__piston_area={"min": "0.5 cm^2", "max": "0.6 cm^2"})
    solution = solve(parse_problem(data))
    assert solution.status == "infeasible"
    inf = solution.infeasibility
    assert inf.conflicting and "design.piston_area.max" in inf.conflicting
    single = inf.to_json()["relaxations"]["single"]
    text = single["design.piston_area.max"]
    assert text.endswith("cm^2")  # the unit the file used
    # force 2000 N needs A ≥ F/P_s = 1 cm²; the power point (2000 N at 0.5 m/s) needs more.
    assert float(text.split()[0]) > 1.0
    assert solve(_apply(data, {"design.piston_area.max": text})).status == "optimal"
    assert "the requirements in conflict: " != inf.sentences()[0]


def test_the_joint_relaxation_for_200_N_per_m_really_works():
    """The joint relaxation proposed used to leave the task infeasible when applied."""
    data = _data(requirements__impedance={"max": "200 N/m", "up_to": "3 Hz"})
    solution = solve(parse_problem(data))
    assert solution.status == "infeasible" and solution.infeasibility.level < 0.0
    relax = solution.infeasibility.to_json()["relaxations"]
    assert relax["joint"]
    again = solve(_apply(data, relax["joint"]))
    assert again.status == "optimal"
    assert min(ind.log_margins(again.problem, again.analysis.design.to_dict()).values()) >= -1e-9
    # The closest design misses power too, which is not in conflict (the independent model's margins):
    # the summary says so, and that any one change meets it, which each re-solve below confirms.
    closest = ind.log_margins(solution.problem, solution.analysis.design.to_dict())
    outside = [n for n, m in closest.items() if m < -1e-6 and n not in solution.infeasibility.conflicting]
    assert outside == ["power"]
    note = solution.infeasibility.also_short(solution.analysis)
    assert note.startswith("short at the closest design but not in conflict: power (") and "meets it too" in note
    assert note in solution_summary(solution).splitlines()
    assert solution.to_json()["infeasibility"]["sentences"][-1] == note  # design.json and --json say it too
    for path, text in relax["single"].items():
        single = solve(_apply(data, {path: text}))
        assert single.status == "optimal", path
        assert ind.log_margins(single.problem, single.analysis.design.to_dict())["power"] >= -1e-9, path


def test_infeasible_json_has_the_design_md_shape(tmp_path):
    from codesign.units import parse_quantity

    data = _data(requirements__impedance={"max": "200 N/m", "up_to": "3 Hz"})
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "-o", str(tmp_path / "out"),
                           "--json", "--no-report"], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "infeasible"
    assert set(out["relaxations"]) == {"single", "joint"}
    assert set(out["closest_design"]) >= {"spring_rate", "piston_area", "kappa", "I"}
    dims = {"requirements.impedance.max": "stiffness", "requirements.large_force_bandwidth": "frequency",
            "requirements.phase_margin": "angle", "requirements.resonance_peak": "decibel"}
    for kind in ("single", "joint"):
        for key, text in out["relaxations"][kind].items():
            assert isinstance(text, str) and key.startswith(("requirements.", "design."))
            if key in dims:
                parse_quantity(text, dims[key])  # pasteable: the file's own parser takes it
    # in the unit the user wrote: N/m stays N/m, Hz stays Hz
    single = out["relaxations"]["single"]
    if "requirements.impedance.max" in single:
        assert single["requirements.impedance.max"].endswith(" N/m")
    if "requirements.large_force_bandwidth" in single:
        assert single["requirements.large_force_bandwidth"].endswith(" Hz")


@pytest.mark.parametrize("value,unit,dimension,rises,needed", [
    (65.0, "deg", "angle", False, 64.996),        # the issue's "fall from 65 deg to 65 deg"
    (10e3, "kN/m", "stiffness", True, 10.0003e3),  # and "rise from 10 kN/m to 10 kN/m"
    (2 * math.pi * 20, "Hz", "frequency", False, 2 * math.pi * 2.6641),
    (3.0, None, "decibel", True, 4.4712),
])
def test_printed_relaxations_are_rounded_outward_and_never_no_ops(value, unit, dimension, rises, needed):
    from codesign.relaxations import Item, printed
    from codesign.units import parse_quantity

    item = Item("x", "requirements.x", dimension, unit, value, rises, dimension == "decibel")
    text, si, old = printed(item, needed)
    assert text != old
    assert math.isclose(parse_quantity(text, dimension), si, rel_tol=1e-12)
    # outward: at least as far as needed, and not absurdly further (within 0.5 % of the move)
    assert (si >= needed) if rises else (si <= needed)
    assert abs(si - needed) <= 2.0 * abs(needed - value) + 1e-12
    assert abs(si - value) > 0
