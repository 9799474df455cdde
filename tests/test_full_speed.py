"""The completed plant's shortcuts for speed (issue 17) against the routes they replace."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from codesign import load_problem
from codesign import nlp as cn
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
