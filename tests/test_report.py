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
import shared
from codesign import load_problem, prepare, solve, write_report
from codesign.pareto import pareto_front
from codesign.report.files import write_atomically

# The paper's model only: the completed plant's report (*_full.yaml) is checked in tests/test_full_plant.py.
PROBLEMS = sorted(str(p) for p in Path("problems").glob("*.yaml") if not p.stem.endswith("_full"))


def solved(path):
    """One solve of each task for all the tests here, and for the other files that read it
    (tests/shared.py; the same input gives the same output: tests/test_solve.py checks it)."""
    return shared.solved(path)


def _on_report(path):
    """Tests of one task's cached report run in one worker (pytest-xdist): it is made once (the
    hopping leg's in the group of its shared solve, tests/shared.py)."""
    return shared.on_hop() if path == shared.HOP else pytest.mark.xdist_group(f"report:{path}")


def _report_paths():
    return [pytest.param(path, marks=_on_report(path)) for path in PROBLEMS]


@lru_cache(maxsize=None)
def report(path, tmp_root):
    problem = load_problem(path)
    solution = solved(path)
    front = pareto_front(problem, points=8)
    out = Path(tmp_root) / Path(path).stem
    write_report(prepare(solution, front), out)
    return solution, out


@pytest.fixture(scope="module")
def tmp_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp("reports"))


@pytest.mark.parametrize("path", _report_paths())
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
    duty = solution.problem.duty_cycle is not None  # issue 15: a duty cycle adds its section, three figures
    assert len(svgs) == 5 + 3 * duty
    for svg in svgs:
        ET.fromstring(svg)
    # sections in review order
    heads = re.findall(r"<h2>(.*?)</h2>", html)
    assert [h.split(". ", 1)[1] for h in heads] == [
        "The task", "The recommendation", "Figures", "What the front says", *(["Duty cycle"] * duty),
        "Design-review checks", "Model assumptions and software"]
    assert [h.split(". ", 1)[0] for h in heads] == [str(k) for k in range(1, 7 + duty)]


@_on_report("problems/mit_leglab_prototype.yaml")
def test_report_gains_a_nonlinear_check(tmp_path):
    from codesign.simulate import Simulation, small_signal, large_force, step, backdrive, Actuator
    import numpy as np

    solution = solved("problems/mit_leglab_prototype.yaml")
    d = solution.analysis.design
    act = Actuator.of(d)
    w = act.omega_o
    # a quick set of experiments: the section needs data, not the default grids
    sim = Simulation(d, small_signal(act, np.array([0.1, 0.5]) * w), large_force(act, np.array([0.05, 2, 4]) * w,
                     resolution=0.05), step(act), backdrive(act, np.array([0.1, 0.5]) * w))
    out = write_report(prepare(solution, simulation=sim), tmp_path / "r")
    md = (out / "report.md").read_text()
    heads = re.findall(r"^## (.*)$", md, re.M)
    assert heads[4] == "5. Nonlinear check" and heads[-1] == "7. Model assumptions and software"
    ET.fromstring((out / "figures" / "simulation.svg").read_text())
    data = json.loads((out / "simulation.json").read_text())
    assert data["large_force"]["amplitude"] == sim.large_force.amplitude.tolist()


@pytest.mark.parametrize("path", _report_paths())
def test_report_files_are_real_figures(path, tmp_root):
    _, out = report(path, tmp_root)
    md = (out / "report.md").read_text()
    for ref in re.findall(r"\]\((figures/[^)]+)\)", md):
        ET.fromstring((out / ref).read_text())
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    with Image.open(out / "pareto.png") as im:
        assert im.size[0] > 300 and im.size[1] > 200


@pytest.mark.parametrize("path", _report_paths())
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


@_on_report("problems/mit_leglab_prototype.yaml")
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
    assert [p.name for p in out.iterdir() if p.name != ".codesign-manifest.json"] == ["a.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


# ---------------------------------------------------------------------------
# Issue 12 (report side): one spring window, forbidden regions that agree with the margins,
# Bode axes in Hz, the printed report, provenance, what ends the front.
# ---------------------------------------------------------------------------

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


@lru_cache(maxsize=None)
def prototype(tmp_root):
    """The prototype solved, its fronts, its review and its report written (as `codesign solve` does)."""
    from codesign.review import fronts

    solution = solved(PROTOTYPE)
    front, context = fronts(solution)
    review = prepare(solution, front, context)
    out = Path(tmp_root) / "prototype-full"
    write_report(review, out)
    return solution, review, out


def _power_area_min(F_p, v_p, P_s, Q_o):
    """The smallest piston area on eq 7's curve through the power point: F_p/(P_s A) + v_p² A²/Q_o² = 1."""
    from scipy.optimize import brentq

    f = lambda A: F_p / (P_s * A) + (v_p * A / Q_o) ** 2 - 1
    A_stall = F_p / P_s
    A_vertex = (F_p * Q_o**2 / (2 * P_s * v_p**2)) ** (1 / 3)  # where f is smallest
    return brentq(f, A_stall, A_vertex, xtol=1e-16, rtol=1e-14)


@_on_report("problems/mit_leglab_prototype.yaml")
def test_one_spring_window_from_closed_forms(tmp_root):
    """The window of springs for which some design meets every requirement: the lower end from
    ω_o = k_s Q_o/(P_s A²) at the smallest area the force and power point allow (A up to its bound),
    the upper end from the resolution k_s δ ≤ F_res; the CLI's line, design.json and the report say
    the same, and the baseline (meeting every requirement) lies inside it (the old report's window
    349.8 kN/m … 1250 kN/m excluded it)."""
    from codesign.report.text import solution_summary

    solution, review, out = prototype(tmp_root)
    w = review.window
    P_s, Q_o = 20e6, 9.7e-3 / 60
    A_min = max(2000 / P_s, _power_area_min(2000, 0.5, P_s, Q_o), 0.5e-4)
    lower = 2 * math.pi * 20 * P_s * A_min**2 / Q_o
    upper = 2 / 1.6e-6
    assert math.isclose(w.lower, lower, rel_tol=1e-5)
    assert math.isclose(w.upper, upper, rel_tol=1e-5)
    # each end is a design meeting every requirement on the independent metrics
    for side in ("lower", "upper"):
        assert min(ind.log_margins(solution.problem, dict(w.ends[side])).values()) >= -1e-7
    assert set(w.binding["lower"]) == {"power", "large_force_bandwidth"}
    assert w.binding["upper"] == ("force_resolution",)
    # everywhere the same window
    design = json.loads((out / "design.json").read_text())
    assert math.isclose(design["window"]["spring_rate"]["min"], w.lower, rel_tol=1e-12)
    assert math.isclose(design["window"]["spring_rate"]["max"], w.upper, rel_tol=1e-12)
    md = (out / "report.md").read_text()
    assert f"Spring window {w.lower / 1e3:.4g} kN/m … {w.upper / 1e3:.4g} kN/m" in md
    assert f"window (every requirement, other parameters free): {w.lower / 1e3:.4g} kN/m … " \
           f"{w.upper / 1e3:.4g} kN/m" in solution_summary(solution)
    # the baseline meets every requirement (independently), so it is inside the window
    base = review.baseline.design.to_dict()
    assert min(ind.log_margins(solution.problem, base).values()) >= 0
    assert w.lower <= base["spring_rate"] <= w.upper


def _display_points(ax, line):
    import numpy as np

    xy = np.column_stack([line.get_xdata(), line.get_ydata()]).astype(float)
    return ax.transData.transform(xy[np.all(np.isfinite(xy), axis=1)])


def _inside(bbox, pts, pad=1.0):
    """Points strictly inside a display-space box (by more than ``pad`` pixels)."""
    return [(x, y) for x, y in pts if bbox.x0 + pad < x < bbox.x1 - pad and bbox.y0 + pad < y < bbox.y1 - pad]


@_on_report("problems/mit_leglab_prototype.yaml")
def test_forbidden_regions_agree_with_the_margins(tmp_root):
    """In every figure, a design drawn inside a region shaded 'forbidden by R' fails R; a design
    meeting R (by the independent metrics) is never drawn there. The window's forbidden sides hold no
    design that meets every requirement. Each figure's regions have distinct colours."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    from codesign.report.figures import FIGURES

    solution, review, _ = prototype(tmp_root)
    problem = solution.problem
    designs = {"recommended": solution.analysis.design.to_dict(), "baseline": review.baseline.design.to_dict()}
    met = {label: {n for n, lm in ind.log_margins(problem, d).items() if lm >= -1e-9} for label, d in designs.items()}
    assert "large_force_bandwidth" in met["baseline"]  # the old window drew it inside a forbidden band
    every = {r.name for r in problem.requirements}
    checked = 0
    for name in ("pareto", "spring_window", "bode_force", "bode_impedance"):
        fig = FIGURES[name][0](review)
        fig.canvas.draw()
        colours = []
        for ax in fig.axes:
            regions = [p for p in ax.patches if p.get_alpha() is not None and p.get_alpha() < 0.5
                       and p.get_label().startswith("forbidden")] if name != "spring_window" else \
                [p for p in ax.patches if p.get_alpha() is not None and p.get_alpha() < 0.5]
            colours += [to_hex(p.get_facecolor(), keep_alpha=False) for p in regions]
            for patch in regions:
                box = patch.get_window_extent()
                req = patch.get_label().removeprefix("forbidden by ").split(" ")[0] if name != "spring_window" \
                    else None
                for line in ax.get_lines():
                    label = line.get_label().split(" ")[0]
                    if label in designs:
                        needed = every if req is None else {req}
                        if needed <= met[label]:
                            assert not _inside(box, _display_points(ax, line)), (name, label, req)
                            checked += 1
                    elif label == "Pareto":  # every point of the front meets every requirement
                        assert not _inside(box, _display_points(ax, line)), (name, req)
        assert len(colours) == len(set(colours)), (name, colours)
        plt.close(fig)
    assert checked >= 8


@_on_report("problems/mit_leglab_prototype.yaml")
def test_bode_figures_are_in_hz_with_the_requirement_frequencies_marked(tmp_root):
    import matplotlib.pyplot as plt

    from codesign.report.figures import bode_figure

    solution, review, _ = prototype(tmp_root)
    d = solution.analysis.design
    w_o = ind.omega_o(d.spring_rate, d.piston_area, d.supply_pressure, d.valve_rated_flow)
    for which, marked in (("T", {30.0, 20.0}), ("Z", {3.0, 20.0})):
        fig = bode_figure(review, which)
        mag = fig.axes[0]
        assert "Hz" in fig.axes[1].get_xlabel()
        rec = next(l for l in mag.get_lines() if l.get_label().startswith("recommended"))
        Omega = review.responses["recommended"].Omega
        assert max(abs(rec.get_xdata() / (Omega * w_o / (2 * math.pi)) - 1)) < 1e-9
        verticals = {round(float(l.get_xdata()[0]), 6) for l in mag.get_lines()
                     if len(set(l.get_xdata())) == 1 and l.get_label().startswith("_")}
        assert marked <= verticals
        plt.close(fig)


@_on_report("problems/mit_leglab_prototype.yaml")
def test_printed_report_has_page_numbers_and_no_orphaned_heading(tmp_root):
    """CSS page counters and a footer; every heading in one unbreakable box with its next block. With
    headless Chromium at hand, the PDF itself: 'page k of N' on every page and no page ending on a
    heading."""
    import shutil
    import subprocess

    _, _, out = prototype(tmp_root)
    html = (out / "report.html").read_text()
    assert re.search(r"@page\s*\{[^}]*@bottom-center\s*\{[^}]*counter\(page\)[^}]*counter\(pages\)", html)
    heads = re.findall(r'<div class="keep"><h2>[^<]*</h2>(<(p|table|ul|figure)\b)', html)
    assert len(heads) == len(re.findall(r"<h2>", html)) == 6
    assert re.search(r"\.keep\{[^}]*break-inside:avoid", html)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if not (chromium and shutil.which("pdftotext")):
        pytest.skip("no headless Chromium / pdftotext to print with")
    pdf = out.parent / "prototype.pdf"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-pdf-header-footer",
                    f"--print-to-pdf={pdf}", (out / "report.html").as_uri()], capture_output=True, timeout=120)
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True, text=True).stdout
    pages = [p for p in text.split("\f") if p.strip()]
    assert len(pages) >= 3
    titles = re.findall(r"<h2>(.*?)</h2>", html)
    for k, page in enumerate(pages, 1):
        assert f"page {k} of {len(pages)}" in page
        body = [l.strip() for l in page.splitlines() if l.strip() and "page " not in l]
        assert body[-1] not in titles, (k, body[-1])


def test_report_and_design_json_carry_version_and_task_hash(tmp_path, monkeypatch):
    import hashlib
    from datetime import datetime, timezone

    from codesign import __version__
    from codesign.pareto import pareto_front as _pf

    problem = load_problem("problems/rehab_exoskeleton.yaml")
    solution = solve(problem)
    sha = hashlib.sha256(Path("problems/rehab_exoskeleton.yaml").read_bytes()).hexdigest()
    monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    undated = solution.to_json()["provenance"]
    assert undated == {"codesign": __version__, "task": "problems/rehab_exoskeleton.yaml", "task_sha256": sha,
                       "date": None}
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    write_report(prepare(solution, _pf(problem, points=4)), tmp_path / "r")
    design = json.loads((tmp_path / "r" / "design.json").read_text())
    assert design["provenance"]["task_sha256"] == sha
    assert design["provenance"]["date"] == datetime(2023, 11, 14, 22, 13, 20, tzinfo=timezone.utc).strftime(
        "%Y-%m-%d %H:%M:%S UTC")
    for doc in ("report.md", "report.html"):
        text = (tmp_path / "r" / doc).read_text()
        assert sha in text and f"codesign {__version__}" in text and "2023-11-14 22:13:20 UTC" in text


@_on_report("problems/mit_leglab_prototype.yaml")
def test_report_states_the_double_rod_cylinder_and_what_ends_the_front(tmp_root):
    solution, review, out = prototype(tmp_root)
    md = (out / "report.md").read_text()
    model = md.split("Model assumptions")[1]
    assert "double-rod" in model and "equal piston areas" in model
    front = review.front
    low, high = front.points[0], front.points[-1]
    # independently: at the low end ω_o is at its floor, at the high end k_s δ at the resolution
    assert math.isclose(low.values[0], 2 * math.pi * 20, rel_tol=1e-5)
    assert math.isclose(high.design["spring_rate"] * 1.6e-6, 2.0, rel_tol=1e-5)
    sentence = next(l for l in md.splitlines() if l.startswith("The front ends"))
    assert (f"at ω_o = {low.values[0] / (2 * math.pi):.4g} Hz where large_force_bandwidth's margin reaches 1"
            in sentence)
    assert f"at ω_o = {high.values[0] / (2 * math.pi):.4g} Hz where force_resolution's margin reaches 1" in sentence


def test_spring_window_narrowed_by_a_dynamic_requirement():
    """Without the resolution cap and with a 3 kN/m impedance ceiling, the dynamic requirements end
    the window below the static one (the GP's, an outer bound): both ends against an independent
    SLSQP over every free parameter with every requirement met (k_s = force_resolution/δ, δ fixed)."""
    import yaml

    from codesign import parse_problem
    from codesign.optimize import spring_window

    data = yaml.safe_load(Path(PROTOTYPE).read_text())
    del data["requirements"]["force_resolution"]
    data["requirements"]["impedance"] = {"max": "3 kN/m", "up_to": "3 Hz"}
    problem = parse_problem(data, source="<narrowed>")
    solution = solve(problem)
    w = spring_window(problem, solution.analysis, solution.sizing)
    delta = 1.6e-6
    upper = ind.independent_max(problem, "force_resolution", "max") / delta
    lower = ind.independent_max(problem, "force_resolution", "min") / delta
    assert math.isclose(w.upper, upper, rel_tol=1e-4)
    assert math.isclose(w.lower, lower, rel_tol=1e-4)
    assert "impedance" in w.binding["upper"]
    assert not w.exact and w.static[1] > 2 * w.upper  # the static window alone would say far more
    assert w.lower <= solution.analysis.design.spring_rate <= w.upper


def test_pareto_csv_of_a_catalog_choice_keeps_the_fronts_own_requirements():
    """A chosen spring part adds a travel row to the solution's task that the front never had:
    the csv's margin columns are the front's requirements, each margin recomputed independently."""
    import dataclasses

    from codesign.report import pareto_rows
    from codesign.spec import Requirement

    problem = load_problem("problems/mit_leglab_prototype.yaml")
    front = pareto_front(problem, points=4)
    part = Requirement("spring_travel", "spring_travel", "max", 0.02, "length", "20 mm")
    with_part = dataclasses.replace(problem, requirements=problem.requirements + (part,))
    header, rows = pareto_rows(front, with_part)
    names = [h[len("margin_"):] for h in header if h.startswith("margin_")]
    assert names == [r.name for r in problem.requirements]
    for point, row in zip(front.points, rows):
        expected = ind.log_margins(problem, point.design)
        for name in names:
            got = row[header.index(f"margin_{name}")]
            assert math.isclose(math.log(got), expected[name], rel_tol=1e-6, abs_tol=1e-9)
