"""Sweeps of the second wave's tasks: their plant terms and duty-cycle limits can be varied, and
``sweep.csv`` (and ``pareto.csv``) carry the completed plant's and the cycle's figures beside the
first wave's, so that a single rod's weaker direction is not hidden behind the extending one's."""

import csv
import math
from pathlib import Path

import independent as ind
import numpy as np
import pytest

from codesign import load_problem
from codesign.cli import main
from codesign.sweep import parse_vary

FULL = Path("problems/mit_leglab_full.yaml").resolve()
HOP = Path("problems/hopping_leg.yaml").resolve()
PROTOTYPE = Path("problems/mit_leglab_prototype.yaml").resolve()


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _sweep(tmp_path, task, vary):
    out = tmp_path / "res"
    assert main(["sweep", str(task), "--vary", vary, "--workers", "1", "-o", str(out)]) == 0
    return _rows(out / "sweep.csv")


def test_plant_terms_and_cycle_limits_are_paths_with_their_units():
    cases = {"design.bulk_modulus=0.5 GPa:2 GPa:3": [5e8, 1e9, 2e9],
             "design.oil_volume=4 cm^3:16 cm^3:2": [4e-6, 16e-6],
             "design.control_rate.min=1 kHz:4 kHz:2": [2 * math.pi * 1e3, 2 * math.pi * 4e3],  # rad/s
             "requirements.passive.up_to=50 Hz:200 Hz:2": [2 * math.pi * 50, 2 * math.pi * 200],
             "requirements.gain_margin=3 dB:12 dB:2": [3.0, 12.0],
             "requirements.duty_cycle.max_mean_power=1 kW:1.44 kW:3": [1000.0, 1200.0, 1440.0],
             "requirements.duty_cycle.tracking_error=10 %:40 %:2": [0.1, 0.4]}
    for spec, expected in cases.items():
        axis = parse_vary(spec)
        assert len(axis.values) == len(expected), spec
        for got, want in zip(axis.values, expected):
            assert math.isclose(got, want, rel_tol=1e-12), spec
    with pytest.raises(ValueError, match="expected a pressure with its unit.*Pa"):
        parse_vary("design.bulk_modulus=1:2:2")
    with pytest.raises(ValueError, match=r"'requirements.passive' is a section, not a value \(expected one of "
                                         r"requirements.passive.up_to\)"):
        parse_vary("requirements.passive=1:2:2")  # a section ({up_to}), not a value
    with pytest.raises(ValueError, match="requirements.duty_cycle.flow_margin, requirements.duty_cycle.max_mean_power"):
        parse_vary("requirements.duty_cycle=1 W:2 W:2")


def test_a_completed_plant_sweep_varies_its_oil_and_gives_both_directions(tmp_path):
    (row,) = _sweep(tmp_path, FULL, "design.bulk_modulus=0.8 GPa:0.8 GPa:1")
    assert row["status"] == "optimal"
    v = {k: float(x) for k, x in row.items() if k not in ("status", "leximin", "diagnosis", "stable") and x}
    assert math.isclose(v["bulk_modulus"], 0.8e9, rel_tol=1e-12)  # the varied value, in the task
    k_s, A, P_s, Q_o, d = (v[k] for k in ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow",
                                          "rod_diameter"))
    annulus = A - math.pi * d**2 / 4  # DESIGN.md Part 2: the rod side
    assert math.isclose(v["max_force"], P_s * A, rel_tol=1e-9)
    assert math.isclose(v["max_force_retract"], P_s * annulus, rel_tol=1e-9)
    assert math.isclose(v["no_load_speed_retract"], Q_o / annulus, rel_tol=1e-9)
    assert math.isclose(v["omega_o_retract"], ind.omega_o(k_s, annulus, P_s, Q_o), rel_tol=1e-9)
    # both chambers at mid-stroke, each with its own area, the task's oil volume per chamber
    k_h = 0.8e9 * (A**2 + annulus**2) / v["oil_volume"]
    assert math.isclose(v["hydraulic_stiffness"], k_h, rel_tol=1e-9)
    assert math.isclose(v["oil_resonance"], math.sqrt((k_s + k_h) / v["piston_mass"]), rel_tol=1e-9)
    assert v["gain_margin_db"] > 6 * (1 - 1e-6)  # the task's requirement, met at an optimum
    assert v["passivity_index"] >= -1e-9


def test_a_duty_cycle_sweep_varies_its_limit_and_gives_the_cycle_s_figures(tmp_path):
    (row,) = _sweep(tmp_path, HOP, "requirements.duty_cycle.max_mean_power=1.1 kW:1.1 kW:1")
    assert row["status"] == "optimal"
    design = {k: float(row[k]) for k in ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow",
                                         "valve_time_constant", "kappa", "I")}
    cycle = load_problem(HOP).duty_cycle
    want = ind.duty_metrics(np.asarray(cycle.time), np.asarray(cycle.force), np.asarray(cycle.position), design)
    for key, value in want.items():
        assert math.isclose(float(row[key]), value, rel_tol=1e-6), key
    assert float(row["duty_mean_power"]) <= 1100.0 * (1 + 1e-6)  # the varied limit holds


def test_a_first_wave_sweep_keeps_the_first_wave_s_columns(tmp_path):
    (row,) = _sweep(tmp_path, PROTOTYPE, "requirements.impedance.max=8 kN/m:8 kN/m:1")
    # DESIGN.md: the varied path, status, every design and metric key, leximin, diagnosis; nothing more
    assert list(row) == ["requirements.impedance.max", "status", "spring_rate", "piston_area", "supply_pressure",
                         "valve_rated_flow", "valve_time_constant", "kappa", "I", "sensor_resolution", "omega_o",
                         "V", "stable", "closed_loop_bandwidth", "resonance_peak_db", "phase_margin_deg",
                         "impedance_peak", "max_force", "no_load_speed", "speed_at_power_point", "max_power",
                         "hydraulic_power", "force_resolution", "spring_travel", "leximin", "diagnosis"]


def test_a_completed_plant_front_gives_both_directions_in_pareto_csv(tmp_path):
    out = tmp_path / "front"
    assert main(["pareto", str(FULL), "--points", "3", "-o", str(out)]) == 0
    rows = _rows(out / "pareto.csv")
    force = load_problem(FULL).requirement("force").required
    assert len(rows) >= 2
    for row in rows:
        A, P_s, Q_o, d = (float(row[k]) for k in ("piston_area", "supply_pressure", "valve_rated_flow", "rod_diameter"))
        annulus = A - math.pi * d**2 / 4
        assert math.isclose(float(row["max_force_retract"]), P_s * annulus, rel_tol=1e-9)
        assert math.isclose(float(row["no_load_speed_retract"]), Q_o / annulus, rel_tol=1e-9)
        # the force requirement's margin is the weaker direction's (DESIGN.md Part 2)
        assert math.isclose(float(row["margin_force"]), P_s * annulus / force, rel_tol=1e-9)


def test_the_columns_follow_the_task_not_the_points_that_solved():
    """DESIGN.md Part 2's keys, listed here: the completed plant's terms and metrics are columns of its
    sweep whatever its points gave (every one may fail), and a first-wave task swept over a passive band
    gets the loop's metrics, passivity_index among them."""
    from codesign.sweep import sweep_columns

    plant_terms = ["rod_diameter", "bulk_modulus", "oil_volume", "piston_mass", "hydraulic_damping",
                   "valve_natural_frequency", "valve_damping", "control_rate", "control_delay"]
    loop = ["gain_margin_db", "hydraulic_stiffness", "oil_resonance", "passivity_index", "max_force_retract",
            "no_load_speed_retract", "omega_o_retract"]
    first = ["spring_rate", "piston_area", "supply_pressure", "valve_rated_flow", "valve_time_constant", "kappa",
             "I", "sensor_resolution"]
    metrics = ["omega_o", "V", "stable", "closed_loop_bandwidth", "resonance_peak_db", "phase_margin_deg",
               "impedance_peak", "max_force", "no_load_speed", "speed_at_power_point", "max_power",
               "hydraulic_power", "force_resolution", "spring_travel"]
    full = sweep_columns(["design.bulk_modulus"], load_problem(FULL))
    assert full == ["design.bulk_modulus", "status", *first, *plant_terms, *metrics, *loop, "leximin", "diagnosis"]
    band = sweep_columns(["requirements.passive.up_to"], load_problem(PROTOTYPE))
    assert band == ["requirements.passive.up_to", "status", *first, *metrics, *loop, "leximin", "diagnosis"]
    oil = sweep_columns(["design.bulk_modulus"], load_problem(PROTOTYPE))  # the sweep adds the oil column
    assert oil == ["design.bulk_modulus", "status", *first, "bulk_modulus", *metrics, *loop, "leximin", "diagnosis"]


def test_a_sweep_of_too_many_points_or_a_path_twice_is_refused_in_one_line(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "big"
    for vary, words in ((["design.bulk_modulus=0.5 GPa:2 GPa:1000", "design.oil_volume=2 cm^3:8 cm^3:1000"],
                         "1000000 points in all (1000 × 1000), at most 10000"),
                        (["design.bulk_modulus=0.5 GPa:2 GPa:3", "design.bulk_modulus=1 GPa:2 GPa:2"],
                         "--vary names design.bulk_modulus twice")):
        cmd = [sys.executable, "-m", "codesign", "sweep", str(FULL), "--workers", "1", "-o", str(out)]
        for v in vary:
            cmd += ["--vary", v]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert words in proc.stderr
        assert not out.exists()
