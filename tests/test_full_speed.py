"""The completed plant's shortcuts for speed (issue 17) against the routes they replace."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from codesign import load_problem, nlp_structure
from codesign import nlp as cn
from codesign.metrics import evaluate
from codesign.optimize import solve
from codesign.pareto import front_solver


@pytest.fixture(scope="module")
def front():
    problem = load_problem("problems/mit_leglab_full.yaml")
    return front_solver(problem, problem.pareto_objectives)


def _same(a, b):
    return all(np.array_equal(np.array(a[k]), np.array(b[k])) for k in a)


def test_warm_solver_sharing_the_cold_one_s_derivatives_answers_as_one_built_alone(front):
    """A front's warm ε step on CoDesignNLP.warm_solver (the cold solver's Hessian, Jacobian and gradient
    Functions) against a warm solver that generates its own: the same iterations, bit for bit."""
    nlp = front.nlp
    got = front.maximise(0, {}, front.starts[:1])
    assert got is not None
    a, b = nlp.base_ab()
    a[front.rows[0]], b[front.rows[0]] = 1.0, 0.0
    b[front.rows[1]] = front.margin(1, got[1]) + 0.05
    ok, status, x, lam_g, *_ = nlp.run(got[0], a, b, t_bounds=(cn.INACTIVE, 40.0))
    assert ok, status
    b[front.rows[1]] += 0.02  # the next ε
    lbx, ubx = nlp._bounds((cn.INACTIVE, 40.0), np.zeros(nlp.n_req))
    args = {"x0": x, "p": nlp._params(a, b, np.zeros(nlp.n_req), 1.0), "lbx": lbx, "ubx": ubx, "lbg": nlp.lbg,
            "ubg": nlp.ubg, "lam_g0": lam_g, "lam_x0": nlp.last_lam_x.copy()}
    alone = ca.nlpsol("alone", "ipopt", nlp._nlp, cn._IPOPT_WARM)
    shared = nlp.warm_solver()
    want, have = alone(**args), shared(**args)
    assert alone.stats()["return_status"] in cn.SOLVED
    assert shared.stats()["return_status"] == alone.stats()["return_status"]
    assert shared.stats()["iter_count"] == alone.stats()["iter_count"]
    assert _same(want, have)


def _variant(problem):
    """The task with other values only: a softer oil (a fixed plant value) and a looser impedance ceiling."""
    params = tuple(replace(p, lower=0.8 * p.value, upper=0.8 * p.value) if p.name == "bulk_modulus" else p
                   for p in problem.parameters)
    reqs = tuple(replace(r, required=1.2 * r.required) if r.name == "impedance" else r for r in problem.requirements)
    return replace(problem, parameters=params, requirements=reqs)


def test_one_completed_plant_nlp_per_structure_answers_as_a_fresh_build():
    """A completed-plant task with other values takes the built NLP of the first (its values are parameters);
    its solve on that NLP against its solve on one built for it alone: the same design and levels, bit for bit."""
    base = load_problem("problems/mit_leglab_full.yaml")
    variant = _variant(base)
    first = cn.CoDesignNLP(base)
    assert cn.CoDesignNLP(variant).solver is first.solver
    shared = solve(variant)
    nlp_structure.BUILT.clear()
    fresh = solve(variant)
    assert shared.status == fresh.status == "optimal"
    assert shared.analysis.design.to_dict() == fresh.analysis.design.to_dict()
    assert shared.levels == fresh.levels
    # The variant's own values reached the rows: its softer oil and looser ceiling, met by the analysis.
    design = shared.analysis.design
    assert design.bulk_modulus == 0.8 * base.parameter("bulk_modulus").value
    assert evaluate(variant, design).feasible
    imp = shared.analysis.requirements["impedance"]
    assert imp.achieved <= 1.2 * base.requirement("impedance").required * (1 + 1e-9)
