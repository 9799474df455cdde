"""The command line as a user runs it: JSON shape, table, exit codes; README and CI agree."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import independent as ind

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


def run(*args):
    return subprocess.run([sys.executable, "-m", "codesign", *args], capture_output=True, text=True)


def test_analyze_json_reproduces_the_paper():
    proc = run("analyze", PROTOTYPE, "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == {"problem", "design", "metrics", "requirements"}
    assert set(out["design"]) >= {"spring_rate", "piston_area", "supply_pressure", "valve_rated_flow",
                                  "valve_time_constant", "kappa", "I"}
    d, m = out["design"], out["metrics"]
    w_o = ind.omega_o(d["spring_rate"], d["piston_area"], d["supply_pressure"], d["valve_rated_flow"])
    assert math.isclose(m["omega_o"], w_o, rel_tol=1e-12)
    assert math.isclose(m["omega_o"], 152, rel_tol=0.01)
    assert (m["kappa"], m["I"]) == (2.0, 0.3)
    assert math.isclose(m["V"], 4.4, rel_tol=0.01)
    assert math.isclose(m["phase_margin_deg"], ind.phase_margin_deg(2.0, 0.3, m["V"]), abs_tol=0.2)
    for name, row in out["requirements"].items():
        assert set(row) == {"required", "achieved", "margin", "met"}
        assert row["met"] == (row["margin"] >= 1)
    # Hz in the file, rad/s in the JSON.
    assert math.isclose(out["requirements"]["large_force_bandwidth"]["required"], 2 * math.pi * 20)


def test_analyze_table_lists_every_requirement():
    proc = run("analyze", PROTOTYPE)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(run("analyze", PROTOTYPE, "--json").stdout)
    lines = proc.stdout.splitlines()
    for name, row in out["requirements"].items():
        line = next(l for l in lines if l.startswith(name + " "))
        assert line.rstrip().endswith("yes" if row["met"] else "NO")
        assert f"{row['margin']:.3f}" in line


def test_validate_prints_ok():
    proc = run("validate", PROTOTYPE)
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "ok\n", "")


def test_bad_arguments_exit_2_in_one_line():
    proc = run("analyse", PROTOTYPE)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1


def test_readme_commands_and_ci_agree():
    readme = Path("README.md").read_text()
    commands = re.search(r"```bash\n(.*?)\n```", readme, re.S).group(1).splitlines()
    assert len(commands) == 2
    ci = Path(".ci/run").read_text()
    assert commands[1] in ci.splitlines()
    assert "pytest" in commands[1] and "codesign" in commands[0]
