"""The diagnosis's screen (``codesign.diagnosis.SCREEN_ALONE``) against the route it shortens.

Before a requirement is pushed alone (every other row held at ``ln m ≥ 0``), the screened
diagnosis asks the feasibility NLP without that row whether the other rows can all be met; where
they cannot, the pushed NLP is not run.  The reference is the same diagnosis with the screen off,
which runs the pushed NLP from the feasibility phase's point and four starts for every binding
requirement, as before: on the same NLP, from the same feasibility phase, both must print the same
sentences, the same relaxations, the same certificate and the same closest design.
"""

import math
from pathlib import Path

import pytest
import shared
import yaml

from codesign import diagnosis, nlp_structure, parse_problem
from codesign.nlp import CoDesignNLP
from codesign.optimize import _feasibility, _starts
from codesign.sizing import size

FULL = Path("problems/mit_leglab_full.yaml")
PROTOTYPE = Path("problems/mit_leglab_prototype.yaml")

CASES = {
    # the completed plant's sweep point at 5 kN/m with the 80 Hz valve: two binding requirements
    # (power, phase margin) cannot be pushed alone, two can
    "completed plant, 5 kN/m, 80 Hz valve": (FULL, {"requirements": {"impedance": {"max": "5 kN/m", "up_to": "3 Hz"}},
                                                    "design": {"valve_bandwidth": "80 Hz"}}),
    # the paper's model, tests/test_solve.py's 200 N/m task
    "paper model, 200 N/m": (PROTOTYPE, {"requirements": {"impedance": {"max": "200 N/m", "up_to": "3 Hz"}}}),
    # the paper's model, the example: a 60 Hz bandwidth with a 500 N/m ceiling
    "paper model, 60 Hz and 500 N/m": (PROTOTYPE, {"requirements": {"large_force_bandwidth": "60 Hz",
                                                                    "impedance": {"max": "500 N/m", "up_to": "3 Hz"}}}),
}


def _problem(path, changes):
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    for section, values in changes.items():
        data[section].update(values)
    return parse_problem(data, source="screen.yaml", base=path.parent)


def _diagnosed(problem, nlp, starts, found, extra):
    nlp.extra = {k: v.copy() for k, v in extra.items()}  # the grids as the feasibility phase left them
    inf, _ = diagnosis.diagnose(problem, nlp, starts, static=False, found=found)
    return inf


@pytest.mark.parametrize("case", list(CASES))
def test_the_screened_diagnosis_is_the_one_that_pushes_every_requirement(case, monkeypatch):
    problem = _problem(*CASES[case])
    nlp_structure.BUILT.clear()
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))
    # the feasibility phase as the solve runs it when its first leximin stage fails (from every start)
    found = _feasibility(nlp, starts)
    assert found is not None and found[0] < 0.0
    extra = {k: v.copy() for k, v in nlp.extra.items()}

    pushed = []
    real_feasibility = diagnosis._Context.feasibility

    def feasibility(self, deltas, push=None, starts=None):
        if push is not None:
            pushed.append(push)
        return real_feasibility(self, deltas, push=push, starts=starts)

    monkeypatch.setattr(diagnosis._Context, "feasibility", feasibility)
    screened = _diagnosed(problem, nlp, starts, found, extra)
    screened_pushed = set(pushed)
    monkeypatch.setattr(diagnosis, "SCREEN_ALONE", False)
    pushed.clear()
    reference = _diagnosed(problem, nlp, starts, found, extra)

    assert screened.sentences() == reference.sentences()
    a, b = screened.to_json(), reference.to_json()
    assert a["relaxations"] == b["relaxations"]
    assert a["certificate"] == b["certificate"]
    assert set(a["closest_design"]) == set(b["closest_design"])
    for key, value in b["closest_design"].items():
        assert math.isclose(a["closest_design"][key], value, rel_tol=1e-12), key
    for r, s in zip(screened.alone + screened.joint, reference.alone + reference.joint):
        assert (r.field, r.text, r.relaxed) == (s.field, s.text, s.relaxed)
    if case.startswith("completed plant"):
        # the screen did skip something here: the reference pushed requirements the screened route did not
        assert screened_pushed < set(pushed)


# The paper model alone: the completed plant's case (10 s) exercises the same routing (issue 17: suite time).
@pytest.mark.parametrize("case", ["paper model, 200 N/m"])
def test_the_diagnosis_on_shared_out_runs_is_the_one_in_turn(case, monkeypatch):
    """The diagnosis's runs from three or more starts (the joint slacks', a feasibility phase's) shared
    out over forked children (``CODESIGN_THREADS=3``, forking as from a command's single-threaded
    process) against the same diagnosis in turn (``CODESIGN_THREADS=1``): the same Infeasibility,
    closest design and solve count, to the bit."""

    from codesign import parallel

    problem = _problem(*CASES[case])
    nlp_structure.BUILT.clear()
    nlp = CoDesignNLP(problem)
    starts = _starts(nlp, size(problem))
    found = _feasibility(nlp, starts)
    extra = {k: v.copy() for k, v in nlp.extra.items()}
    solves = nlp.solves

    def diagnosed(threads):
        monkeypatch.setenv(parallel.ENV, str(threads))
        nlp.solves = solves
        nlp.extra = {k: v.copy() for k, v in extra.items()}
        inf, closest = diagnosis.diagnose(problem, nlp, starts, static=False, found=found)
        return repr(inf.to_json()), closest, nlp.solves

    in_turn = diagnosed(1)
    forks = shared.fork_spy(monkeypatch)
    assert diagnosed(3) == in_turn
    assert forks  # the joint slacks' three runs at least went to a child
