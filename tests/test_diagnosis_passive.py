"""An infeasible task is an answer: where passivity over its band is what cannot be met, the diagnosis
lowers the band (the only bound a passive requirement has) instead of dividing by its zero floor, and
every change it proposes, written into the task file and solved again, gives a feasible task."""

import json
import subprocess
import sys
from pathlib import Path

import yaml

from codesign import parse_problem, solve

FULL = Path("problems/mit_leglab_full.yaml").resolve()


def _task(tmp_path, name, edit):
    data = yaml.safe_load(FULL.read_text())
    edit(data)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _set(data, path, text):
    """Write ``text`` at a dotted task-file path (``requirements.power.speed``), as a user pastes it."""
    node = data
    *parents, leaf = path.split(".")
    for key in parents:
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    node[leaf] = text


def _solve_file(path, out):
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "--no-report", "--json", "-o", str(out)],
                          capture_output=True, text=True, timeout=600)
    return proc.returncode, json.loads(proc.stdout) if proc.stdout.strip() else None


def test_a_passive_band_too_wide_is_lowered_and_each_change_proposed_is_feasible(tmp_path):
    def wide(data):
        data["requirements"]["passive"] = {"up_to": "200 Hz"}

    task = _task(tmp_path, "wide", wide)
    code, got = _solve_file(task, tmp_path / "wide_out")
    assert code == 3, got  # infeasible, not an internal error
    single, joint = got["relaxations"]["single"], got["relaxations"]["joint"]
    assert "requirements.passive.up_to" in single and single["requirements.passive.up_to"].endswith(" Hz")
    lowered = float(single["requirements.passive.up_to"].split()[0])
    assert 0 < lowered < 200
    assert "requirements.passive" not in joint  # held: its floor has no slack to print
    for k, (path, text) in enumerate([*single.items(), ("joint", joint)]):
        def apply(data, path=path, text=text):
            wide(data)
            for p, t in (text.items() if path == "joint" else [(path, text)]):
                _set(data, p, t)
        relaxed = _task(tmp_path, f"relaxed{k}", apply)
        code, again = _solve_file(relaxed, tmp_path / f"out{k}")
        assert code == 0 and again["status"] == "optimal", (path, text)


def test_no_relaxation_found_is_said_not_left_blank():
    """A fixed valve stage with no damping at all: nothing the diagnosis moves makes it feasible; it says
    so, and names what the closest design misses (design.json's unmet requirements)."""
    data = yaml.safe_load(FULL.read_text())
    data["design"]["valve_damping"] = 1e-5
    sol = solve(parse_problem(data, base=FULL.parent))
    assert sol.status == "infeasible"
    lines = sol.infeasibility.summary(sol.analysis)
    assert lines[0].startswith("no relaxation was found")
    unmet = [n for n, r in sol.to_json()["requirements"].items() if not r["met"]]
    assert unmet and lines[-1] == f"short at the closest design: {', '.join(unmet)}"
