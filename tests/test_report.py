"""The design-review report: renders for every shipped problem, self-contained, real figures,
numbers that agree with design.json; results appear whole or not at all."""

import json
import math
import re
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import pytest

import independent as ind
from codesign import load_problem, prepare, solve, write_report
from codesign.pareto import pareto_front
from codesign.report.files import write_atomically

# The paper's model only: the completed plant's report (*_full.yaml) is checked in tests/test_full_plant.py.
PROBLEMS = sorted(str(p) for p in Path("problems").glob("*.yaml") if not p.stem.endswith("_full"))


@lru_cache(maxsize=None)
def report(path, tmp_root):
    problem = load_problem(path)
    solution = solve(problem)
    front = pareto_front(problem, points=8)
    out = Path(tmp_root) / Path(path).stem
    write_report(prepare(solution, front), out)
    return solution, out


@pytest.fixture(scope="module")
def tmp_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp("reports"))


@pytest.mark.parametrize("path", PROBLEMS)
def test_report_renders_self_contained(path, tmp_root):
    solution, out = report(path, tmp_root)
    html = (out / "report.html").read_text()
    # nothing is loaded from outside: no scripts, stylesheets, images or fonts by address
    assert not re.search(r"<(script|link|iframe|img)\b", html, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", html, re.I)
    assert not re.search(r"url\(\s*['\"]?(https?:|//)", html, re.I)
    assert "@import" not in html
    # every figure is inline SVG that parses
    svgs = re.findall(r"<svg\b.*?</svg>", html, re.S)
    assert len(svgs) == 5
    for svg in svgs:
        ET.fromstring(svg)
    # sections in review order
    heads = re.findall(r"<h2>(.*?)</h2>", html)
    assert [h.split(". ", 1)[1] for h in heads] == [
        "The task", "The recommendation", "Figures", "What the front says", "Design-review checks",
        "Model assumptions and software"]
    assert [h.split(". ", 1)[0] for h in heads] == [str(k) for k in range(1, 7)]


def test_report_gains_a_nonlinear_check(tmp_path):
    from codesign.simulate import Simulation, small_signal, large_force, step, backdrive, Actuator
    import numpy as np

    problem = load_problem("problems/mit_leglab_prototype.yaml")
    solution = solve(problem)
    d = solution.analysis.design
    act = Actuator.of(d)
    w = act.omega_o
    # a quick set of experiments: the section needs data, not the default grids
    sim = Simulation(d, small_signal(act, np.array([0.1, 0.5]) * w), large_force(act, np.array([0.05, 2, 4]) * w,
                     levels=6), step(act), backdrive(act, np.array([0.1, 0.5]) * w))
    out = write_report(prepare(solution, simulation=sim), tmp_path / "r")
    md = (out / "report.md").read_text()
    heads = re.findall(r"^## (.*)$", md, re.M)
    assert heads[4] == "5. Nonlinear check" and heads[-1] == "7. Model assumptions and software"
    ET.fromstring((out / "figures" / "simulation.svg").read_text())
    data = json.loads((out / "simulation.json").read_text())
    assert data["large_force"]["amplitude"] == sim.large_force.amplitude.tolist()


@pytest.mark.parametrize("path", PROBLEMS)
def test_report_files_are_real_figures(path, tmp_root):
    _, out = report(path, tmp_root)
    md = (out / "report.md").read_text()
    for ref in re.findall(r"\]\((figures/[^)]+)\)", md):
        ET.fromstring((out / ref).read_text())
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    with Image.open(out / "pareto.png") as im:
        assert im.size[0] > 300 and im.size[1] > 200


@pytest.mark.parametrize("path", PROBLEMS)
def test_report_numbers_agree_with_design_json(path, tmp_root):
    solution, out = report(path, tmp_root)
    design = json.loads((out / "design.json").read_text())
    md = (out / "report.md").read_text()
    k_s = design["design"]["spring_rate"]
    assert f"| spring rate | {k_s / 1e3:.4g} kN/m |" in md
    bore = 2 * math.sqrt(design["design"]["piston_area"] / math.pi) * 1e3
    assert f"| bore diameter | {bore:.2f} mm |" in md
    # the spring's travel at stall force, computed independently from the design
    d = design["design"]
    travel = d["supply_pressure"] * d["piston_area"] / k_s
    assert f"| spring travel at stall force | {travel * 1e3:.4g} mm |" in md
    for name, row in design["requirements"].items():
        line = next(l for l in md.splitlines() if l.startswith(f"| {name} |") and "met" in l)
        assert f"{row['margin']:.3f}" in line
    # the recommendation meets every requirement on the independent check, as the report says
    assert min(ind.log_margins(solution.problem, d).values()) >= 0
    assert "NOT MET" not in md.split("## 3.")[0].split("| requirement | required | recommended")[1].split("baseline")[0]


def test_review_checks_follow_their_rules(tmp_root):
    solution, _ = report("problems/mit_leglab_prototype.yaml", tmp_root)
    review = prepare(solution)
    checks = {c.name: c for c in review.checks}
    d = solution.analysis.design
    valve = 1 / d.valve_time_constant
    assert checks["valve bandwidth"].passed == (valve >= 3 * solution.analysis.metrics["closed_loop_bandwidth"])
    share = 2000.0 / (d.supply_pressure * d.piston_area)
    assert checks["load pressure at the power point"].passed == (abs(share - 2 / 3) <= 0.1)


def test_results_appear_whole_or_not_at_all(tmp_path):
    out = tmp_path / "res"

    def failing(tmp):
        (tmp / "design.json").write_text("{}")
        raise RuntimeError("half-way")

    with pytest.raises(RuntimeError):
        write_atomically(out, failing)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    # an earlier complete set stays when a later run fails
    write_atomically(out, lambda tmp: (tmp / "a.txt").write_text("1"))
    with pytest.raises(RuntimeError):
        write_atomically(out, failing)
    assert [p.name for p in out.iterdir()] == ["a.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
