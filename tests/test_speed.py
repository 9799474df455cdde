"""Issue 17's speed-ups leave the answers alone.

* the Latin hypercube drawn without scipy.stats is scipy's, bit for bit;
* one built NLP serves every problem of a structure: a changed requirement bound
  or fixed value reaches the shared solver (its answer is a freshly built
  solver's, and the independent analysis sees the new bound met);
* ``pareto`` without the GP gives the front it gives from the GP's start;
* cvxpy imported without scipy.stats and pint without dask (a fresh
  interpreter): the GP's windows are those of the ordinary import, and
  scipy.stats and dask import normally afterwards.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from codesign import load_problem
from codesign import nlp as nlp_module
from codesign.metrics import Design, evaluate
from codesign.nlp import CoDesignNLP
from codesign.optimize import _lhs, solve
from codesign.pareto import front_solver, pareto_front
from codesign.sizing import size

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "problems" / "mit_leglab_prototype.yaml"


@pytest.mark.parametrize("n, dim, seed", [(8, 7, 20000), (16, 3, 20001), (5, 1, 7)])
def test_latin_hypercube_is_scipys(n, dim, seed):
    from scipy.stats import qmc

    assert np.array_equal(_lhs(n, dim, seed), qmc.LatinHypercube(d=dim, seed=seed).random(n))


def _with_requirement(problem, name, value):
    reqs = tuple(replace(r, required=value) if r.name == name else r for r in problem.requirements)
    return replace(problem, requirements=reqs)


def _with_fixed(problem, name, value):
    params = tuple(replace(p, lower=value, upper=value) if p.name == name else p for p in problem.parameters)
    return replace(problem, parameters=params)


def _solve(problem):
    return solve(problem, sizing=size(problem, windows=False))


def test_one_solver_per_structure_with_each_problems_values():
    base = load_problem(TASK)
    imp = base.requirement("impedance").required
    tau = base.parameter("valve_time_constant").value
    variants = [_with_requirement(base, "impedance", 0.6 * imp), _with_fixed(base, "valve_time_constant", 0.6 * tau)]
    first = CoDesignNLP(base)
    for problem in variants:
        assert CoDesignNLP(problem).solver is first.solver  # the same built nlpsol
    shared = [_solve(p) for p in variants]
    nlp_module._BUILT.clear()
    fresh = []
    for p in variants:
        nlp_module._BUILT.clear()  # each built anew for its own problem
        fresh.append(_solve(p))
    for p, a, b in zip(variants, shared, fresh):
        assert a.status == b.status == "optimal"
        for name in a.levels:
            assert math.isclose(a.levels[name], b.levels[name], rel_tol=1e-6, abs_tol=1e-8), name
        # The independent analysis of the shared solver's design, against this problem's own values.
        again = evaluate(p, Design.from_mapping(a.analysis.design.to_dict()))
        assert again.feasible
    assert math.isclose(shared[1].analysis.design.valve_time_constant, 0.6 * tau, rel_tol=1e-12)
    # The tighter impedance ceiling binds: the margin the analysis finds is the new bound's.
    m = shared[0].analysis.requirements["impedance"]
    assert math.isclose(m.achieved / (0.6 * imp), 1.0 / m.margin, rel_tol=1e-9)
    assert m.achieved <= 0.6 * imp * (1 + 1e-9)


def test_front_without_the_gp_is_the_front_from_its_start():
    problem = load_problem(TASK)
    objectives = tuple(problem.pareto_objectives)
    plain = pareto_front(problem, points=6)
    via_gp = pareto_front(problem, points=6, solver=front_solver(problem, objectives, sizing=size(problem)))
    assert len(plain.points) == len(via_gp.points) >= 4
    for a, b in zip(plain.points, via_gp.points):
        for x, y in zip(a.values, b.values):
            assert math.isclose(x, y, rel_tol=1e-6)


_FRESH = """
import json, sys
from codesign import load_problem
from codesign.sizing import size
from codesign.units import parse_quantity
out = {"force": parse_quantity("2 kN", "force"), "dask_after_pint": "dask" in sys.modules, "pint": "pint" in sys.modules}
s = size(load_problem(sys.argv[1]))
out["stats_after_cvxpy"] = "scipy.stats" in sys.modules
out["windows"] = {k: list(v) for k, v in s.windows.items()}
import scipy.stats, dask
out["stats_file"] = scipy.stats.__file__
out["beta"] = float(scipy.stats.beta(2.0, 1.0).cdf(0.5))
out["entropy"] = float(sys.modules["cvxpy.atoms.quantum_rel_entr"].entropy([0.5, 0.5]))
out["dask"] = dask.__name__
print(json.dumps(out))
"""


def test_cvxpy_without_scipy_stats_and_pint_without_dask(tmp_path):
    # A fresh cache folder: codesign's memo of pint's answers is empty, so pint is imported (units_memo).
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "XDG_CACHE_HOME": str(tmp_path)}
    got = json.loads(subprocess.run([sys.executable, "-c", _FRESH, str(TASK)], capture_output=True, text=True,
                                    check=True, env=env, cwd=ROOT).stdout)
    assert got["force"] == 2000.0
    assert got["pint"] and not got["dask_after_pint"] and not got["stats_after_cvxpy"]
    import scipy.stats  # noqa: F401 - here cvxpy's ordinary import path (scipy.stats already loaded)

    ordinary = size(load_problem(TASK)).windows
    for k, (lo, hi) in ordinary.items():
        assert math.isclose(got["windows"][k][0], lo, rel_tol=1e-9)
        assert math.isclose(got["windows"][k][1], hi, rel_tol=1e-9)
    assert got["stats_file"].endswith(str(Path("scipy", "stats", "__init__.py")))
    assert math.isclose(got["beta"], 0.25, rel_tol=1e-12)  # Beta(2, 1): F(x) = x²
    assert math.isclose(got["entropy"], math.log(2.0), rel_tol=1e-12)
    assert got["dask"] == "dask"
