"""Catalog parts: the pruned search against an exhaustive one, the chosen rate and travel, the files."""

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

import independent as ind
import shared
from codesign import SpecError, load_problem, parse_problem, solve
from codesign.catalog import Candidate, _variant, choose_parts, load_springs, load_valves

TASK = yaml.safe_load(Path("problems/mit_leglab_parts.yaml").read_text())

SPRINGS = {"standard": "ISO 10243", "springs": [
    {"part": "S-soft", "rate": "60 N/mm", "max_travel": "22 mm"},
    {"part": "S-mid", "rate": "180 N/mm", "max_travel": "14 mm"},
    {"part": "S-stiff", "rate": "400 N/mm", "max_travel": "5 mm"},
]}
VALVES = {"valves": [
    {"part": "V-a", "rated_flow": "5.7 L/min", "rated_pressure_drop": "7 MPa", "bandwidth": "107 Hz"},
    {"part": "V-b", "rated_flow": "9.5 L/min", "rated_pressure_drop": "7 MPa", "bandwidth": "90 Hz",
     "rated_current": "40 mA"},
]}


def _task(tmp_path, springs=SPRINGS, valves=VALVES, n=2):
    (tmp_path / "springs.yaml").write_text(yaml.safe_dump(springs))
    (tmp_path / "valves.yaml").write_text(yaml.safe_dump(valves))
    data = dict(TASK)
    data["catalog"] = {"springs": "springs.yaml", "valves": "valves.yaml", "max_in_parallel": n}
    path = tmp_path / "task.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_chosen_combination_is_built_from_the_parts(tmp_path):
    path = _task(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "-o", str(out), "--no-report"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    design = json.loads((out / "design.json").read_text())
    spring, valve = design["spring"], design["valve"]
    parts = {p["part"]: p for p in SPRINGS["springs"]}
    rate_each = float(parts[spring["part"]]["rate"].split()[0]) * 1e3
    assert design["design"]["spring_rate"] == spring["count"] * rate_each
    d = design["design"]
    travel = d["supply_pressure"] * d["piston_area"] / d["spring_rate"]
    assert travel <= float(parts[spring["part"]]["max_travel"].split()[0]) * 1e-3
    flow = {"V-a": 5.7, "V-b": 9.5}[valve["part"]] * 1e-3 / 60 * math.sqrt(20e6 / 7e6)
    assert math.isclose(d["valve_rated_flow"], flow, rel_tol=1e-12)
    assert min(ind.log_margins(load_problem(path), d).values()) >= -1e-12
    assert any(r["status"] == "skipped" for r in design["catalog"]["combinations"])


def test_no_feasible_combination_is_infeasible_and_names_the_closest(tmp_path):
    soft = {"springs": [{"part": "S-tiny", "rate": "1 N/mm", "max_travel": "50 mm"}]}
    path = _task(tmp_path, springs=soft, n=1)
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "-o", str(tmp_path / "o"),
                           "--no-report"], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert "S-tiny" in proc.stdout and "below the static window" in proc.stdout


def test_a_task_infeasible_without_its_catalog_gets_that_task_s_diagnosis(tmp_path):
    """Every combination skipped because even free part values cannot meet the task: the answer is the
    task's own conflict and changes (the same task without its catalog, solved alone), not 'catalog'."""
    path = _task(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["requirements"]["large_force_bandwidth"] = "300 Hz"
    path.write_text(yaml.safe_dump(data))
    plain = dict(data)
    plain.pop("catalog")
    alone = solve(parse_problem(plain))
    assert alone.status == "infeasible"
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "-o", str(tmp_path / "o"),
                           "--no-report", "--json"], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)["infeasibility"]
    assert out["conflicting"] == list(alone.infeasibility.conflicting) and "catalog" not in out["conflicting"]
    assert out["relaxations"] == alone.infeasibility.to_json()["relaxations"]
    assert out["note"].startswith("no catalog combination meets every requirement, nor does any design with free")


def test_one_spring_is_not_said_to_be_in_parallel(tmp_path):
    path = _task(tmp_path, n=1)
    proc = subprocess.run([sys.executable, "-m", "codesign", "solve", str(path), "-o", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    design = json.loads((tmp_path / "o" / "design.json").read_text())
    part = design["spring"]["part"]
    assert design["spring"]["count"] == 1
    assert f"  spring: {part}, " in proc.stdout and "in parallel" not in proc.stdout
    report = (tmp_path / "o" / "report.md").read_text()
    assert f"| springs | {part} (ISO 10243) |" in report and "in parallel" not in report


def test_bad_catalog_files_are_refused(tmp_path):
    bad = {"springs": [{"part": "S", "rate": "3 MPa", "max_travel": "5 mm"}, {"part": "T", "rate": "1 N/mm"}]}
    path = _task(tmp_path, springs=bad)
    proc = subprocess.run([sys.executable, "-m", "codesign", "validate", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    cat = tmp_path / "springs.yaml"
    assert proc.stderr.splitlines() == [f"{cat}: springs[0].rate: expected a stiffness (N/m), got '3 MPa'",
                                        f"{cat}: springs[1].max_travel: missing (required)"]


def test_both_bad_catalog_files_are_refused_in_one_run(tmp_path):
    springs = {"springs": [{"part": "S", "rate": "3 MPa", "max_travel": "5 mm"}]}
    valves = {"valves": [{"part": "V", "rated_flow": "3 kg", "rated_pressure_drop": "7 MPa", "bandwidth": "90 Hz"}]}
    path = _task(tmp_path, springs=springs, valves=valves)
    out = tmp_path / "out"
    for cmd in (["validate", str(path)], ["solve", str(path), "-o", str(out)]):
        proc = subprocess.run([sys.executable, "-m", "codesign", *cmd], capture_output=True, text=True)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        assert proc.stderr.splitlines() == [
            f"{tmp_path / 'springs.yaml'}: springs[0].rate: expected a stiffness (N/m), got '3 MPa'",
            f"{tmp_path / 'valves.yaml'}: valves[0].rated_flow: expected a flow (m^3/s), got '3 kg'"]
    assert not out.exists()


def test_a_catalog_value_written_empty_is_refused_not_dropped(tmp_path):
    # `mass: ~` on a part would read as a part without a mass (its moving mass dropped without a word).
    path = tmp_path / "springs.yaml"
    path.write_text("standard:\nsprings:\n  - {part: S, rate: 35 N/mm, max_travel: 19 mm, mass: ~}\n"
                    "  - {part: T, rate: null, max_travel: 10 mm}\n")
    with pytest.raises(SpecError) as info:
        load_springs(path)
    optional = "no value (empty, ~ or null): give one, or delete the key to leave it out"
    assert info.value.lines() == [f"{path}: standard: {optional}", f"{path}: springs[0].mass: {optional}",
                                  f"{path}: springs[1].rate: no value (empty, ~ or null): give one"]


def test_missing_catalog_file_names_the_field(tmp_path):
    data = dict(TASK)
    data["catalog"] = {"springs": "nope.yaml"}
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, "-m", "codesign", "validate", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"{path}: catalog.springs: no such file 'nope.yaml' (paths are relative to the task file)"


def test_shipped_catalogs_parse():
    assert len(load_springs("problems/catalogs/die_springs_iso10243.yaml")) == 8
    assert {v.part for v in load_valves("problems/catalogs/servo_valves.yaml")} >= {"SV-medium-9.5"}


def test_a_candidate_whose_solve_fails_is_an_outcome_and_the_search_finishes(tmp_path, monkeypatch):
    """Issue 12: one combination raising SolveError used to end the whole search."""
    import codesign.catalog as catalog
    from codesign.optimize import SolveError

    problem = load_problem(_task(tmp_path))
    reference = choose_parts(problem)
    chosen = reference.best.candidate
    real_solve = catalog.solve

    def failing(p, **kw):
        # the variant for the reference's chosen combination fails; every other solves
        if p.parameter("spring_rate").fixed and math.isclose(p.parameter("spring_rate").value, chosen.rate) and \
                p.parameter("valve_time_constant").value == 1.0 / chosen.valve.bandwidth:
            raise SolveError("IPOPT gave no answer (injected)")
        return real_solve(p, **kw)

    monkeypatch.setattr(catalog, "solve", failing)
    choice = choose_parts(problem)
    failed = [o for o in choice.outcomes if o.status == "failed"]
    assert failed and all("injected" in o.reason for o in failed)
    assert choice.best is not None and choice.best.candidate != chosen
    rows = choice.catalog_json()["combinations"]
    assert any(r["status"] == "failed" and "injected" in r["reason"] for r in rows)
    solution = choice.solution()
    assert solution.status == "optimal"
    assert min(ind.log_margins(solution.problem, solution.analysis.design.to_dict()).values()) >= -1e-12


def test_parts_task_without_objective_solves():
    """Issue 12: the parts task minus its objective exited 1 (Maximum_Iterations_Exceeded)."""
    data = yaml.safe_load(Path("problems/mit_leglab_parts.yaml").read_text())
    data.pop("objective")
    from codesign import parse_problem

    problem = parse_problem(data, base=Path("problems"))
    solution = choose_parts(problem).solution()
    assert solution.status == "optimal"
    assert min(ind.log_margins(solution.problem, solution.analysis.design.to_dict()).values()) >= -1e-12


def test_choice_equals_an_exhaustive_search_and_the_screen_is_the_first_level(tmp_path):
    """Every combination's full leximin (no pruning, no screen), the best by ``catalog.better``.

    The screen (one local NLP stage) skips combinations; each skipped one's full first level is
    checked to be no higher than its screen level (what skipping by the screen relies on), and
    the chosen combination to be the exhaustive search's best.
    """
    from codesign.catalog import better
    from codesign.catalog_screen import screen_level
    from codesign.sizing import size

    springs = {"springs": [
        {"part": "S-mid", "rate": "110 N/mm", "max_travel": "19 mm"},
        {"part": "S-stiff", "rate": "400 N/mm", "max_travel": "5 mm"},
    ]}
    problem = load_problem(_task(tmp_path, springs=springs, n=4))
    choice = choose_parts(problem)
    screened = [o for o in choice.outcomes if o.reason and "local NLP stage" in o.reason]
    assert screened  # the screen is exercised
    parts_s, parts_v = load_springs(tmp_path / "springs.yaml"), load_valves(tmp_path / "valves.yaml")
    best = None
    for s in parts_s:
        for n in (1, 2, 3, 4):
            for v in parts_v:
                c = Candidate(s, n, v)
                sol = solve(_variant(problem, c), diagnose=False)
                if sol.status == "optimal" and (best is None or better(sol, best[1])):
                    best = (c, sol)
                label = c.label()
                if any(o.candidate.label() == label for o in screened) and sol.status == "optimal":
                    variant = _variant(problem, c)
                    level = screen_level(variant, size(variant, windows=False))
                    assert level is not None and sol.leximin[0] <= level + 1e-6
                    # the level the report and design.json show for it, against its full solve
                    shown = next(o.screen for o in screened if o.candidate.label() == label)
                    assert shown is not None and sol.leximin[0] <= shown + 1e-6
                    row = next(r for r in choice.catalog_json()["combinations"] if r["combination"] == label)
                    assert row["status"] == "skipped" and row["screened_first_level"] == shown
    assert best is not None and choice.best is not None
    assert not better(best[1], choice.best.solution) and not better(choice.best.solution, best[1])
    assert all(abs(x - y) < 1e-6 for x, y in zip(choice.best.solution.leximin, best[1].leximin))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the sizing child is forked (Linux)")
def test_the_gps_go_to_the_sizing_child_before_the_nlp_and_the_choice_is_the_one_process_one(monkeypatch):
    """The catalog's GPs (the continuous task's, one per valve, every kept combination's) are all asked
    of the sizing child before the continuous task's first IPOPT run, so they are solved beside it; the
    choice, every combination's fate and the chosen design are those of the one-process route, to the bit."""
    from codesign.nlp import CoDesignNLP

    problem = load_problem("problems/mit_leglab_parts.yaml")
    here = choose_parts(problem)  # no child: every GP computed in this process, in turn
    events = []
    real_run = CoDesignNLP.run
    monkeypatch.setattr(CoDesignNLP, "run", lambda self, *a, **k: events.append("run") or real_run(self, *a, **k))
    monkeypatch.setenv("CODESIGN_FORK", "0")  # the multi-starts in turn: only the GPs leave this process
    # forked as from a command's own single-threaded process (an xdist worker runs threads of its own)
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    with shared.sizing_served() as server:
        real_send = server.send
        monkeypatch.setattr(server, "send", lambda *a: events.append(a[0]) or real_send(*a))
        there = choose_parts(problem)
    first_run = events.index("run")
    assert events[:first_run] == ["size", "size_each", "size_each"], events[:first_run + 1]
    assert there.catalog_json() == here.catalog_json()
    assert there.best.candidate.label() == here.best.candidate.label()
    assert there.best.solution.analysis.design.to_dict() == here.best.solution.analysis.design.to_dict()
    assert there.best.solution.sizing == here.best.solution.sizing
