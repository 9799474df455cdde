"""Duty cycles: closed forms, the valve's four quadrants, the NLP's rows, bad files, a solve.

Each expected value comes from outside codesign.duty: closed forms of a sine and
of a bouncing mass, the four-quadrant law written out by hand, the closed loop of
tests/independent.py (eq 13 in complex numpy), and finite differences, a
trapezoid and an explicit DFT written here.
"""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import casadi as ca
import independent as ind
import numpy as np
import shared
import pytest
import yaml

from codesign import SpecError, analyze, load_problem, parse_problem
from codesign import duty

HOP = "problems/hopping_leg.yaml"
P_S, Q_O, TAU = 20e6, 9.7e-3 / 60, 1 / (2 * math.pi * 107)


def params(k_s=315e3, A=1.29e-4, kappa=2.0, I=0.3):
    omega_o = ind.omega_o(k_s, A, P_S, Q_O)
    return {"k_s": k_s, "A": A, "P_s": P_S, "Q_o": Q_O, "kappa": kappa, "I": I, "V": 1 / (TAU * omega_o),
            "omega_o": omega_o}


def sine_cycle(n=128, period=0.4, F=lambda t, w: np.full_like(t, 800.0), x_hat=0.02):
    w = 2 * math.pi / period
    t = np.linspace(0.0, period, n + 1)
    return duty.make_cycle(t, F(t, w), x_hat * np.sin(w * t)), w


# -- closed forms ---------------------------------------------------------------


def test_constant_force_and_sine_position():
    x_hat, F0 = 0.02, 800.0
    cycle, w = sine_cycle(x_hat=x_hat)
    p = params()
    m = duty.duty_metrics(cycle, p)
    A = p["A"]
    assert math.isclose(m["duty_peak_flow"], A * w * x_hat, rel_tol=1e-9)
    # ∫|cos| over a period is 4/ω: energy 4 P_s A x̂ (the sampled sum of |cos| is within 1e-3).
    assert math.isclose(m["duty_energy_per_cycle"], 4 * P_S * A * x_hat, rel_tol=1e-3)
    assert math.isclose(m["duty_mean_power"], m["duty_energy_per_cycle"] / 0.4, rel_tol=1e-12)
    assert math.isclose(m["duty_spring_travel"], F0 / p["k_s"], rel_tol=1e-12)
    # The worst sample resists at the peak flow: Q_o √(1 − F/(P_s A)) / (A ω x̂).
    assert math.isclose(m["duty_flow_margin"], Q_O * math.sqrt(1 - F0 / (P_S * A)) / (A * w * x_hat), rel_tol=1e-9)
    # The loop sees k_s x̂ sin ωt (the DC force is tracked exactly): |1 − T(jω)| k_s x̂ / F0.
    S = 1j * w / p["omega_o"]
    expected = abs(1 - ind.T(S, p["kappa"], p["I"], p["V"])) * p["k_s"] * x_hat / F0
    assert math.isclose(m["duty_tracking_error"], expected, rel_tol=1e-3)


def test_matched_spring_holds_the_piston_still():
    mass, k_l, x_hat, F0 = 20.0, 20e3, 0.03, 400.0
    period = 2 * math.pi / math.sqrt(k_l / mass)
    t = np.linspace(0.0, period, 129)
    x = x_hat * np.sin(2 * math.pi * t / period)
    cycle = duty.make_cycle(t, F0 - k_l * x, x)  # a mass bouncing on the load side
    w = 2 * math.pi / period
    A = 1.29e-4
    still = duty.duty_metrics(cycle, params(k_s=k_l, A=A))
    assert still["duty_peak_flow"] < 1e-9 * A * w * x_hat
    assert still["duty_energy_per_cycle"] < 1e-9 * 4 * P_S * A * x_hat
    assert still["duty_tracking_error"] < 1e-9
    # Twice as stiff: x_p = x_l (1 − k_l/k_s) moves half as far.
    half = duty.duty_metrics(cycle, params(k_s=2 * k_l, A=A))
    assert math.isclose(half["duty_peak_flow"], 0.5 * A * w * x_hat, rel_tol=1e-9)
    assert math.isclose(half["duty_energy_per_cycle"], 0.5 * 4 * P_S * A * x_hat, rel_tol=1e-3)


def test_four_quadrant_envelope_by_hand():
    # F = F̂ sin, x = x̂ sin: Q ∝ cos, so the cycle visits every quadrant of (Q, P_L).
    F_hat, n = 900.0, 128
    cycle, _ = sine_cycle(n=n, F=lambda t, w: F_hat * np.sin(w * t))
    p = params()
    r = duty.analyze_cycle(cycle, p)
    stall = P_S * p["A"]
    f = F_hat * math.sin(math.pi / 4) / stall
    for k, (q_sign, p_sign) in zip((n // 8, 3 * n // 8, 5 * n // 8, 7 * n // 8),
                                   ((+1, +1), (-1, +1), (-1, -1), (+1, -1))):
        assert np.sign(r.flow[k]) == q_sign and np.sign(r.load_pressure[k]) == p_sign
        # Resisting (same signs): P_s − |P_L| is left; overrunning: P_s + |P_L|.
        left = 1 - f if q_sign == p_sign else 1 + f
        assert math.isclose(r.available[k], Q_O * math.sqrt(left), rel_tol=1e-9)


# -- a single-rod cylinder: the area of the direction of motion ----------------------------

ROD = 6e-3
A_CAP = 1.29e-4
A_ANNULUS = A_CAP - math.pi * ROD**2 / 4  # by hand: the rod's section off the cap


def test_direction_areas_of_a_single_rod():
    assert duty.direction_areas({"piston_area": A_CAP}) == (A_CAP, A_CAP)
    ext = duty.direction_areas({"piston_area": A_CAP, "rod_diameter": ROD}, "extend")
    ret = duty.direction_areas({"piston_area": A_ANNULUS, "rod_diameter": ROD}, "scenario 2 retract")
    for got in (ext, ret):
        assert math.isclose(got[0], A_CAP, rel_tol=1e-12) and math.isclose(got[1], A_ANNULUS, rel_tol=1e-12)


def test_single_rod_sine_with_constant_force():
    x_hat, F0 = 0.02, 800.0
    cycle, w = sine_cycle(x_hat=x_hat, F=lambda t, w: np.full_like(t, F0))
    p = params(A=A_CAP) | {"A_ret": A_ANNULUS}
    r = duty.analyze_cycle(cycle, p)
    m = r.metrics
    # Extending the cap side takes A_ext ω x̂ at the peak, retracting the annulus A_ret ω x̂.
    assert math.isclose(float(r.flow.max()), A_CAP * w * x_hat, rel_tol=1e-9)
    assert math.isclose(float(-r.flow.min()), A_ANNULUS * w * x_hat, rel_tol=1e-9)
    assert math.isclose(m["duty_peak_flow"], A_CAP * w * x_hat, rel_tol=1e-9)
    # 2 x̂ of stroke each way: 2 P_s (A_ext + A_ret) x̂ per cycle.
    assert math.isclose(m["duty_energy_per_cycle"], 2 * P_S * (A_CAP + A_ANNULUS) * x_hat, rel_tol=1e-3)
    # The load pressure is the force over the area driven; extending it resists, retracting it overruns.
    ext, ret = r.flow > 0, r.flow < 0
    assert np.allclose(r.load_pressure[ext], F0 / A_CAP, rtol=1e-12)
    assert np.allclose(r.load_pressure[ret], F0 / A_ANNULUS, rtol=1e-12)
    resist = Q_O * math.sqrt(1 - F0 / (P_S * A_CAP)) / (A_CAP * w * x_hat)
    overrun = Q_O * math.sqrt(1 + F0 / (P_S * A_ANNULUS)) / (A_ANNULUS * w * x_hat)
    assert math.isclose(m["duty_flow_margin"], min(resist, overrun), rel_tol=1e-9)


def _rod_task(tmp_path):
    """The hopping leg on a single-rod cylinder (a 6 mm rod)."""
    task = yaml.safe_load(Path(HOP).read_text())
    task["design"]["rod_diameter"] = "6 mm"
    task["baseline"]["rod_diameter"] = "6 mm"
    task["requirements"]["duty_cycle"]["file"] = str(Path(HOP).parent.resolve() / "cycles" / "hop.csv")
    (tmp_path / "rod.yaml").write_text(yaml.safe_dump(task))
    return load_problem(tmp_path / "rod.yaml")


def test_single_rod_task_analyzes_both_directions(tmp_path):
    a = analyze(_rod_task(tmp_path))
    d = a.design
    raw = np.loadtxt(Path(HOP).parent / "cycles" / "hop.csv", delimiter=",", comments="#", skiprows=5)[:-1]
    t, F, x = raw[:, 0] / 1e3, raw[:, 1], raw[:, 2] / 1e3
    h = t[1] - t[0]
    v = (np.roll(x, -1) - np.roll(x, 1)) / (2 * h) + (np.roll(F, -1) - np.roll(F, 1)) / (2 * h) / d.spring_rate
    A_r = d.piston_area - math.pi * 0.006**2 / 4
    area = np.where(v >= 0, d.piston_area, A_r)
    Q, P_L = area * v, F / area
    left = np.where(Q * P_L >= 0, P_S - np.abs(P_L), P_S + np.abs(P_L))
    m = a.metrics
    assert math.isclose(m["duty_energy_per_cycle"], P_S * np.sum(np.abs(Q)) * h, rel_tol=0.02)
    assert math.isclose(m["duty_flow_margin"], np.min(Q_O * np.sqrt(left / P_S) / np.abs(Q)), rel_tol=0.02)
    assert math.isclose(m["duty_peak_flow"], np.max(np.abs(Q)), rel_tol=0.02)
    # The same cycle on a double rod of the cap's area burns more: the annulus moves less oil.
    double = duty.duty_metrics(load_problem(HOP).duty_cycle, params(k_s=d.spring_rate, A=d.piston_area))
    assert m["duty_energy_per_cycle"] < double["duty_energy_per_cycle"]


def test_single_rod_nlp_rows_meet_the_analysis(tmp_path):
    """The completed plant's NLP (both directions' instances) at the baseline: each duty row set, asked
    for the analysis's log-margin, has its tightest row at zero."""
    import codesign.nlp as cn
    from codesign.nlp_full import build_full

    problem = _rod_task(tmp_path)
    a = analyze(problem)
    values = {k: ca.DM(v) for k, v in a.design.to_dict().items() if v is not None}

    class Builder:  # what build_full reads of the NLP
        pass

    nlp = Builder()
    nlp.problem, nlp.requirements = problem, list(problem.requirements)
    n = len(nlp.requirements)
    t, w_c = ca.SX.sym("t"), ca.SX.sym("w_c")
    s, aa, bb = (ca.SX.sym(k, n) for k in "sab")
    extra = {k: ca.SX.sym(f"e_{k}", cn._EXTRA) for k in ("peak", "bw", "imp", "stab", "gm", "pass")}
    built = build_full(nlp, values, t, w_c, s, aa, bb, extra)
    f = ca.Function("g", [s, aa, bb, *extra.values(), *built["extra_x"], t, w_c], [ca.vertcat(*built["g"])])
    rows = {r.name: (r.start, r.stop) for r in built["rows"]}
    for name, tol in (("duty_flow", 1e-7), ("duty_tracking", 1e-9), ("duty_power", 2e-3)):
        j = [r.name for r in nlp.requirements].index(name)
        b = np.zeros(n)
        b[j] = math.log(a.requirements[name].margin)
        g = np.array(f(np.zeros(n), np.zeros(n), b, *[np.ones(cn._EXTRA)] * len(extra),
                       *[0.0] * len(built["extra_x"]), 0.0, 0.0)).ravel()
        lo, hi = rows[name]
        # The power's smoothing overstates the energy: its row is a little below zero, never above.
        assert -tol < g[lo:hi].min() < (0.0 if name == "duty_power" else tol), name


# -- the NLP's rows against the numpy module -----------------------------------------


def _symbols(p):
    names = ("k_s", "A", "P_s", "Q_o", "kappa", "I") + (("A_ret",) if "A_ret" in p else ())
    xs = {k: ca.SX.sym(k) for k in names}
    omega_o = xs["k_s"] * xs["Q_o"] / (xs["P_s"] * xs["A"] ** 2)
    sym = dict(xs, omega_o=omega_o, V=1 / (TAU * omega_o))
    return xs, sym


def _rows_at(cycle, metric, required, p, level, smoothing):
    xs, sym = _symbols(p)
    lvl = ca.SX.sym("level")
    rows = duty.nlp_rows(cycle, metric, required, sym, lvl, smoothing=smoothing)
    f = ca.Function("rows", [*xs.values(), lvl], [ca.vertcat(*rows)])
    return np.array(f(*(p[k] for k in xs), level)).ravel()


def _wavy(n=150, seed=3):
    rng = np.random.default_rng(seed)
    period = 0.37
    t = np.linspace(0.0, period, n + 1)
    w = 2 * math.pi / period
    F = 600 + sum(rng.uniform(50, 300) * np.sin(k * w * t + rng.uniform(0, 6)) for k in range(1, 5))
    x = sum(rng.uniform(2e-3, 1e-2) / k * np.sin(k * w * t + rng.uniform(0, 6)) for k in range(1, 5))
    return t, F, x


@pytest.mark.parametrize("which", ["wavy", "hop", "single rod"])
def test_nlp_rows_encode_the_numpy_margins(which):
    if which == "hop":
        cycle = load_problem(HOP).duty_cycle
    else:
        cycle = duty.make_cycle(*_wavy())
    p = params(k_s=80e3, A=1.0e-4, kappa=5.0, I=0.5)
    if which == "single rod":
        p["A_ret"] = 0.6e-4
    m = duty.duty_metrics(cycle, p)
    bounds = {"duty_flow_margin": (0.7, "min"), "duty_mean_power": (900.0, "max"),
              "duty_tracking_error": (0.2, "max"), "duty_spring_travel": (0.02, "max")}
    for metric, (required, sense) in bounds.items():
        margin = m[metric] / required if sense == "min" else required / m[metric]
        level = math.log(margin)
        rows = _rows_at(cycle, metric, required, p, level, smoothing=0.0)
        # At the numpy log-margin the tightest row is exactly active ...
        assert abs(rows.min()) < 1e-9, metric
        # ... and asking for 1e-6 more fails it.
        assert _rows_at(cycle, metric, required, p, level + 1e-6, smoothing=0.0).min() < 0, metric
    # The smoothing IPOPT needs overstates the energy a little (the safe side), and leaves the rest.
    power = _rows_at(cycle, "duty_mean_power", 900.0, p, math.log(900.0 / m["duty_mean_power"]), duty.SMOOTHING)
    assert -0.02 < power.min() < 0.0


# -- an independent computation on a trajectory never tuned to ------------------------


def test_analyze_matches_an_independent_computation(tmp_path):
    t, F, x = _wavy(n=200, seed=11)
    rows = "\n".join(f"{Fk / 1e3:.12g}, {tk * 1e3:.12g}, {xk * 1e3:.12g}" for tk, Fk, xk in zip(t, F, x))
    (tmp_path / "cycle.csv").write_text("# a made-up cycle\nforce [kN], time [ms], position [mm]\n" + rows)
    task = yaml.safe_load(Path(HOP).read_text())
    task["requirements"]["duty_cycle"]["file"] = "cycle.csv"
    (tmp_path / "task.yaml").write_text(yaml.safe_dump(task))
    a = analyze(load_problem(tmp_path / "task.yaml"))
    d = a.design
    k_s, A = d.spring_rate, d.piston_area
    # Central differences and a trapezoid on the periodic samples (the last row closes the period).
    tt, FF, xx = t[:-1], F[:-1], x[:-1]
    h = tt[1] - tt[0]
    xd = (np.roll(xx, -1) - np.roll(xx, 1)) / (2 * h)
    Fd = (np.roll(FF, -1) - np.roll(FF, 1)) / (2 * h)
    Q = A * (xd + Fd / k_s)
    E = P_S * np.trapezoid(np.abs(np.append(Q, Q[0])), dx=h)
    P_L = FF / A
    left = np.where(Q * P_L >= 0, P_S - np.abs(P_L), P_S + np.abs(P_L))
    margin = np.min(d.valve_rated_flow * np.sqrt(left / P_S) / np.abs(Q))
    # Tracking: an explicit DFT of k_s x_p through 1 − T (eq 13 of tests/independent.py).
    n = tt.size
    k = np.arange(n)
    harm = np.fft.fftfreq(n, d=1.0 / n)
    y = FF + k_s * xx
    c = np.exp(-2j * np.pi * np.outer(harm, k) / n) @ y / n
    omega_o = ind.omega_o(k_s, A, P_S, d.valve_rated_flow)
    S = 1j * harm * (2 * np.pi / (n * h)) / omega_o
    V = 1 / (d.valve_time_constant * omega_o)
    with np.errstate(invalid="ignore", divide="ignore"):
        sens = np.where(harm == 0, 0.0, 1 - ind.T(S, d.kappa, d.I, V))
    err = np.real(np.exp(2j * np.pi * np.outer(k, harm) / n) @ (sens * c))
    m = a.metrics
    assert math.isclose(m["duty_energy_per_cycle"], E, rel_tol=0.02)
    assert math.isclose(m["duty_mean_power"], E / (t[-1] - t[0]), rel_tol=0.02)
    assert math.isclose(m["duty_peak_flow"], np.max(np.abs(Q)), rel_tol=0.02)
    assert math.isclose(m["duty_flow_margin"], margin, rel_tol=0.02)
    assert math.isclose(m["duty_tracking_error"], np.max(np.abs(err)) / np.max(np.abs(FF)), rel_tol=0.02)
    assert math.isclose(m["duty_spring_travel"], np.max(np.abs(FF)) / k_s, rel_tol=1e-6)



def test_the_independent_duty_oracle_keeps_nothing_that_changes_a_design_s_metrics(monkeypatch):
    """tests/independent.py keeps each cycle's DFT matrix and the derivatives of its force and position
    between designs (an SLSQP over it asks for thousands): every design's metrics, asked in turn on three
    cycles (the first read again after the others), equal the metrics with nothing kept, to the bit."""
    cycles = [tuple(a[:-1] for a in c) for c in (_wavy(n=150, seed=3), _wavy(n=151, seed=4), _hop_file())]
    rng = np.random.default_rng(17)
    designs = [{"spring_rate": math.exp(rng.uniform(math.log(5e3), math.log(2e6))),
                "piston_area": math.exp(rng.uniform(math.log(0.5e-4), math.log(5e-4))), "supply_pressure": P_S,
                "valve_rated_flow": Q_O, "valve_time_constant": TAU, "kappa": math.exp(rng.uniform(-2, 4)),
                "I": math.exp(rng.uniform(-4, 2))} for _ in range(6)]
    monkeypatch.setattr(ind, "_CYCLES", {})
    kept = [[ind.duty_metrics(*c, d) for d in designs] for c in cycles + cycles[:1]]
    assert len(ind._CYCLES) == 3

    def nothing_kept(c, d):
        ind._CYCLES.clear()
        return ind.duty_metrics(*c, d)

    alone = [[nothing_kept(c, d) for d in designs] for c in cycles + cycles[:1]]
    assert kept == alone


# -- the task file and bad cycle files ----------------------------------------------------


def _csv(tmp_path, body, header="time [s], force [N], position [m]", name="c.csv"):
    (tmp_path / name).write_text(header + "\n" + body)
    return tmp_path / name


def _good_rows(n=40, period=0.5):
    t = np.linspace(0, period, n)
    return [[tk, 500 + 100 * math.sin(2 * math.pi * tk / period), 0.01 * math.cos(2 * math.pi * tk / period)]
            for tk in t]


def _body(rows):
    return "\n".join(", ".join(str(v) for v in r) for r in rows) + "\n"


def _errors(path):
    with pytest.raises(duty.CycleError) as info:
        duty.read_cycle(path, shown="cycles/c.csv")
    return str(info.value)


def test_bad_cycle_files_name_row_and_column(tmp_path):
    rows = _good_rows()
    bad = [list(r) for r in rows]
    bad[14][1] = "abc"  # line 16 of the file (the header is line 1)
    assert "cycles/c.csv: row 16, column force: expected a number, got 'abc'" in _errors(_csv(tmp_path, _body(bad)))
    back = [list(r) for r in rows]
    back[20][0] = back[18][0]
    assert "row 22, column time: time must increase" in _errors(_csv(tmp_path, _body(back)))
    msg = _errors(_csv(tmp_path, _body(rows), header="time [s], force [mm], position [m]"))
    assert "row 1, column force: expected a unit of force (N), got 'mm'" in msg
    assert "31 samples, expected at least 32" in _errors(_csv(tmp_path, _body(rows[:31])))
    open_end = [list(r) for r in rows]
    open_end[-1][1] += 50.0
    assert "column force: the period does not close" in _errors(_csv(tmp_path, _body(open_end)))
    # Said to be one stretch of motion, it is accepted and keeps every sample.
    cycle = duty.read_cycle(_csv(tmp_path, "# periodic: false\n" + _body(open_end), header="# x\ntime, force, position"))
    assert not cycle.periodic and cycle.time.size == len(rows)


def test_header_units_are_converted(tmp_path):
    rows = _good_rows()
    scaled = [[t * 1e3, F / 1e3, x * 1e3] for t, F, x in rows]
    a = duty.read_cycle(_csv(tmp_path, _body(rows), name="si.csv"))
    b = duty.read_cycle(_csv(tmp_path, _body(scaled), header="time [ms], force [kN], position [mm]", name="u.csv"))
    assert np.allclose(a.force, b.force, rtol=1e-12) and np.allclose(a.position, b.position, rtol=1e-12)
    assert math.isclose(a.duration, b.duration, rel_tol=1e-12) and a.time.size == len(rows) - 1


def test_task_file_duty_cycle_and_cli_errors(tmp_path):
    p = load_problem(HOP)
    names = {r.name: r for r in p.requirements}
    assert names["duty_flow"].required == 1.0 and names["duty_tracking"].required == pytest.approx(0.15)
    assert names["duty_power"].required == 1200.0 and p.duty_cycle.periodic
    rows = _good_rows()
    rows[5][2] = "x"
    _csv(tmp_path, _body(rows), name="bad.csv")
    task = yaml.safe_load(Path(HOP).read_text())
    task["requirements"]["duty_cycle"]["file"] = "bad.csv"
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(task))
    proc = subprocess.run([sys.executable, "-m", "codesign", "validate", str(tmp_path / "t.yaml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "requirements.duty_cycle.file: bad.csv: row 7, column position: expected a number, got 'x'" in proc.stderr
    del task["requirements"]["duty_cycle"]
    with pytest.raises(SpecError, match="duty_mean_power needs requirements.duty_cycle"):
        parse_problem(task)


def test_analyze_json_has_the_duty_metrics():
    proc = subprocess.run([sys.executable, "-m", "codesign", "analyze", HOP, "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(duty.DUTY_METRIC_KEYS) <= set(out["metrics"])
    assert {"duty_flow", "duty_power", "duty_tracking"} <= set(out["requirements"])


# -- a solve of the hopping leg ---------------------------------------------------


@pytest.fixture(scope="module")
def hop_solution():
    """The hopping leg's solve, shared with tests/test_solve.py and tests/test_report.py (tests/shared.py);
    every test reading it is in that solve's xdist group."""
    return shared.solved(HOP)


@shared.on_hop()
def test_solve_hopping_leg_meets_the_cycle(hop_solution):
    problem, sol = hop_solution.problem, hop_solution
    assert sol.status == "optimal"
    again = analyze(problem, sol.analysis.design.to_dict())
    for name in ("duty_flow", "duty_power", "duty_tracking"):
        assert again.requirements[name].met, name
    assert again.feasible
    # The spring it picks burns less oil over the hop than the paper's stiff 315 kN/m would.
    stiff = analyze(problem, {**sol.analysis.design.to_dict(), "spring_rate": 315e3})
    assert again.metrics["duty_mean_power"] < stiff.metrics["duty_mean_power"]


def test_mean_power_impedance_front_is_feasible_and_nondominated():
    from codesign.pareto import pareto_front

    problem = load_problem(HOP)
    front = pareto_front(problem, ("duty_mean_power", "impedance"), points=4)
    assert len(front.points) >= 2
    values = []
    for point in front.points:
        again = analyze(problem, point.design)  # re-analysed from the design alone
        assert again.feasible
        values.append((again.metrics["duty_mean_power"], again.metrics["impedance_peak"]))
    for i, (p1, z1) in enumerate(values):  # both minimised: no point at least as good in both
        for j, (p2, z2) in enumerate(values):
            assert i == j or not (p2 <= p1 and z2 <= z1 and (p2 < p1 or z2 < z1))


# -- the nonlinear actuator through the cycle ------------------------------------------


def test_nonlinear_run_through_a_sine_burns_the_closed_form_energy():
    from codesign.duty_sim import simulate_cycle
    from codesign.metrics import Design

    x_hat, F0 = 0.005, 300.0
    cycle, w = sine_cycle(n=64, period=0.5, F=lambda t, w: np.full_like(t, F0), x_hat=x_hat)
    d = Design(315e3, 1.29e-4, P_S, Q_O, TAU, 2.0, 0.3)
    run = simulate_cycle(d, cycle)
    # The piston follows the load (the force barely moves): ∫|Q| dt = 4 A x̂, peak A ω x̂.
    assert math.isclose(run.energy_per_cycle, 4 * P_S * d.piston_area * x_hat, rel_tol=0.03)
    assert math.isclose(run.peak_flow, d.piston_area * w * x_hat, rel_tol=0.03)
    # More periods change nothing: the measured one is steady.
    longer = simulate_cycle(d, cycle, periods=run.periods + 3)
    assert math.isclose(longer.energy_per_cycle, run.energy_per_cycle, rel_tol=1e-3)
    # A single rod (the completed model's two areas): the cap's oil out, the annulus's back.
    rod = simulate_cycle(Design(315e3, A_CAP, P_S, Q_O, TAU, 2.0, 0.3, rod_diameter=ROD), cycle)
    assert math.isclose(rod.energy_per_cycle, 2 * P_S * (A_CAP + A_ANNULUS) * x_hat, rel_tol=0.03)
    assert math.isclose(float(rod.flow.max()), A_CAP * w * x_hat, rel_tol=0.03)
    assert math.isclose(float(-rod.flow.min()), A_ANNULUS * w * x_hat, rel_tol=0.03)
    # The piston's and the load's positions in the file's frame: the spring's deflection apart.
    assert np.allclose(rod.piston_position - rod.load_position, rod.force / 315e3, rtol=0, atol=1e-9)


def test_simulate_duty_cycle_cli_against_linear(tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "notes.txt").write_text("the user's own file")
    proc = subprocess.run([sys.executable, "-m", "codesign", "simulate", HOP, "--duty-cycle", "--json",
                           "-o", str(out_dir)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)["duty_cycle"]  # stdout stays one JSON object
    lin, non = out["linear"], out["nonlinear"]
    # The baseline has flow to spare (margin 1.2): the square-root valve stays close to eqs 13–14.
    assert math.isclose(non["duty_energy_per_cycle"], lin["duty_energy_per_cycle"], rel_tol=0.08)
    assert math.isclose(non["duty_tracking_error"], lin["duty_tracking_error"], rel_tol=0.08)
    # The files: through the report writer, in its manifest, and nothing else written.
    from codesign.report.files import MANIFEST, read_manifest

    files = {"duty_cycle.json", "duty_cycle.csv", "duty_cycle.png"}
    assert set(read_manifest(out_dir)["files"]) == files
    assert {p.name for p in out_dir.iterdir()} == files | {MANIFEST, "notes.txt"}
    assert (out_dir / "notes.txt").read_text() == "the user's own file"
    assert json.loads((out_dir / "duty_cycle.json").read_text())["duty_cycle"] == out
    assert (out_dir / "duty_cycle.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The time series: the commanded force passes through the cycle file's samples (read here with numpy),
    # and the file's flow integrates to the energy the JSON reports.
    series = np.loadtxt(out_dir / "duty_cycle.csv", delimiter=",", skiprows=1)
    t, F_cmd, Q = series[:, 0], series[:, 1], series[:, 3]
    raw = np.loadtxt(Path(HOP).parent / "cycles" / "hop.csv", delimiter=",", comments="#", skiprows=5)
    assert np.allclose(np.interp(raw[:-1, 0] / 1e3, t, F_cmd), raw[:-1, 1], rtol=0, atol=1e-6 * raw[:, 1].max())
    assert math.isclose(P_S * np.trapezoid(np.abs(Q), t), non["duty_energy_per_cycle"], rel_tol=1e-6)
    assert {"time [s]", "flow [m^3/s]", "load_position [m]", "piston_position [m]"} <= set(
        (out_dir / "duty_cycle.csv").read_text().splitlines()[0].split(","))
    bad = subprocess.run([sys.executable, "-m", "codesign", "simulate", "problems/mit_leglab_prototype.yaml",
                          "--duty-cycle"], capture_output=True, text=True)
    assert bad.returncode == 2 and "requirements.duty_cycle: missing" in bad.stderr


# -- the report's duty section -----------------------------------------------------------

_SENTENCE = re.compile(r"A spring of ([\d.]+) kN/m cuts the cycle's energy by ([\d.]+) % against the "
                       r"bandwidth–impedance middle, at ([\d.]+) % of its impedance margin")


@pytest.fixture(scope="module")
def hop_report(hop_solution, tmp_path_factory):
    from codesign.report import write_report
    from codesign.review import prepare

    review = prepare(hop_solution)  # no front: the duty section needs none
    return review, write_report(review, tmp_path_factory.mktemp("hop_report"))


def _hop_file():
    """The cycle file read here with numpy: time (s), force (N), position (m), the closing row kept."""
    raw = np.loadtxt(Path(HOP).parent / "cycles" / "hop.csv", delimiter=",", comments="#", skiprows=5)
    return raw[:, 0] / 1e3, raw[:, 1], raw[:, 2] / 1e3


def _energy_by_differences(k_s, A, P_s=P_S):
    """P_s ∫|A ẋ_p| dt with central differences and the periodic sum (tests' own route)."""
    t, F, x = (c[:-1] for c in _hop_file())
    h = t[1] - t[0]
    v = (np.roll(x, -1) - np.roll(x, 1)) / (2 * h) + (np.roll(F, -1) - np.roll(F, 1)) / (2 * h) / k_s
    return P_s * A * np.sum(np.abs(v)) * h


@shared.on_hop()
def test_report_sentence_recomputed_from_analyses(hop_report):
    import html

    review, out = hop_report
    problem = review.solution.problem
    rec = analyze(problem, review.solution.analysis.design.to_dict())
    mid_design = review.duty.middle["design"]
    mid = analyze(problem, mid_design)
    # The middle is the bandwidth–impedance balance: those two margins equal (the leximin's first level),
    # every requirement but the cycle's met.
    assert math.isclose(mid.requirements["large_force_bandwidth"].margin, mid.requirements["impedance"].margin,
                        rel_tol=1e-3)
    assert all(m.met for n, m in mid.requirements.items() if not n.startswith("duty_"))
    X = rec.design.spring_rate / 1e3
    Y = 100 * (1 - rec.metrics["duty_energy_per_cycle"] / mid.metrics["duty_energy_per_cycle"])
    Z = 100 * rec.requirements["impedance"].margin / mid.requirements["impedance"].margin
    assert Y > 10  # the hop's spring saves a good share of the oil
    for text in ((out / "report.md").read_text(), html.unescape((out / "report.html").read_text())):
        found = _SENTENCE.search(text)
        assert found, "the sentence is missing"
        for got, want in zip(map(float, found.groups()), (X, Y, Z)):
            assert math.isclose(got, want, rel_tol=5e-3), (got, want)


@shared.on_hop()
def test_report_duty_figures_data_and_files(hop_report):
    from codesign.report.files import read_manifest

    review, out = hop_report
    d, a = review.duty, review.solution.analysis
    k_s, A = a.design.spring_rate, a.design.piston_area
    t, F, x = _hop_file()
    # The cycle figure: the file's columns, and the piston at x_l + F/k_s.
    assert np.allclose(d.time, t, rtol=0, atol=1e-9) and np.allclose(d.force, F, rtol=0, atol=1e-6)
    assert np.allclose(d.position, x, rtol=0, atol=1e-9)
    assert np.allclose(d.piston_position, x + F / k_s, rtol=0, atol=1e-9)
    # The envelope, written out: Q_o √(1 ∓ P_L/P_s) on the two sides of zero flow.
    P = d.envelope_pressure
    assert math.isclose(P.min(), -P_S) and math.isclose(P.max(), P_S)
    assert np.allclose(d.envelope_extend, Q_O * np.sqrt(1 - P / P_S), rtol=1e-12)
    assert np.allclose(d.envelope_retract, -Q_O * np.sqrt(1 + P / P_S), rtol=1e-12)
    # The path: P_L = F/A, and Q within 2 % of central differences at its peak; it stays inside the envelope.
    assert np.allclose(d.load_pressure, F / A, rtol=1e-12)
    tt, FF, xx = t[:-1], F[:-1], x[:-1]
    h = tt[1] - tt[0]
    Q = A * ((np.roll(xx, -1) - np.roll(xx, 1)) / (2 * h) + (np.roll(FF, -1) - np.roll(FF, 1)) / (2 * h) / k_s)
    assert math.isclose(np.max(np.abs(d.flow)), np.max(np.abs(Q)), rel_tol=0.02)
    inside = np.where(d.flow >= 0, d.flow <= Q_O * np.sqrt(1 - d.load_pressure / P_S),
                      -d.flow <= Q_O * np.sqrt(1 + d.load_pressure / P_S))
    assert inside.all()
    # Energy against spring rate: three points of the curve by central differences, the design on it.
    for i in (0, d.spring_rates.size // 2, d.spring_rates.size - 1):
        assert math.isclose(d.energies[i], _energy_by_differences(d.spring_rates[i], A), rel_tol=0.02)
    assert math.isclose(np.interp(math.log(k_s), np.log(d.spring_rates), d.energies),
                        _energy_by_differences(k_s, A), rel_tol=0.02)
    assert d.window == (review.window.lower, review.window.upper)
    # Figures as the other sections: in the manifest, linked from the Markdown, inline in the HTML.
    files = read_manifest(out)["files"]
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    for name in ("duty_cycle", "duty_envelope", "duty_energy"):
        assert f"figures/{name}.svg" in files and f"](figures/{name}.svg)" in md
        svg = (out / "figures" / f"{name}.svg").read_text()
        assert svg[svg.index("<svg"):] in page
    assert "## 5. Duty cycle" in md


def test_a_requirement_written_in_percent_is_shown_in_percent():
    # The hopping leg's task writes "tracking_error: 15 %": the bound is shown as written, not as 0.15.
    from codesign.report.text import required_text

    path = Path(__file__).resolve().parent.parent / HOP
    problem, text = load_problem(path), path.read_text()
    written = re.search(r"tracking_error:\s*([\d.]+)\s*%", text).group(1)
    (req,) = [r for r in problem.requirements if r.name == "duty_tracking"]
    assert required_text(req) == f"≤ {float(written):g} %"


@shared.on_hop()
def test_duty_figures_saved_whole(hop_report):
    """Each duty figure's SVG and PNG hold every text it was given, inside their area (tests/test_figure_files.py)."""
    from test_figure_files import assert_saved_whole

    from codesign.report import duty_section

    review, _ = hop_report
    for name in duty_section.FIGURES:
        assert_saved_whole(name, lambda name=name: duty_section.figures(review.duty)[name])

