"""The front's cheaper routes against the plain ones they replace: the ends' screened multi-start
against every start solved in full on a freshly built NLP, the IPOPT variants built on the cold
solver's derivative functions against the same options built afresh by ``nlpsol``, and the dense
check that skips its polish where the row is clearly met against the check that always polishes."""

import math

import casadi as ca
import numpy as np
import pytest

from codesign import load_problem, pareto
from codesign import nlp as nlp_module

PROTOTYPE = "problems/mit_leglab_prototype.yaml"
KNEE = "problems/quadruped_knee.yaml"  # a start IPOPT finds infeasible, and a flat first stage


def _every_start_in_full(self, x0s, a, b, dual, guess=None):
    """The multi-start before the screen: every start solved in full, the first best kept."""
    nlp, best = self.nlp, None
    for x0 in x0s:
        ok, _, x, lam_g, _, params = nlp.run(x0, a, b, t_bounds=(nlp_module.INACTIVE, 40.0), warm=dual)
        if ok and (best is None or x[nlp.n_free] > best[0][nlp.n_free]):
            best = (x, params, (lam_g, nlp.last_lam_x.copy()))
    return best


def _ends(problem, monkeypatch):
    monkeypatch.setattr(nlp_module, "_BUILT", {})  # a fresh build: no grid refined by an earlier front
    fs = pareto.front_solver(problem, tuple(problem.pareto_objectives))
    return fs, [pareto._end(fs, k, [1 - k], fs.starts) for k in range(2)]


@pytest.mark.parametrize("path", [PROTOTYPE, KNEE])
def test_screened_ends_are_the_ends_of_every_start_solved_in_full(path, monkeypatch):
    problem = load_problem(path)
    calls = []
    run = nlp_module.CoDesignNLP.run

    def counted(self, *args, **kwargs):
        calls.append(bool(kwargs.get("screen")))
        return run(self, *args, **kwargs)

    monkeypatch.setattr(nlp_module.CoDesignNLP, "run", counted)
    fs_screened, screened = _ends(problem, monkeypatch)
    screens, full_screened = sum(calls), len(calls) - sum(calls)
    calls.clear()
    monkeypatch.setattr(pareto._FrontSolver, "_best_start", _every_start_in_full)
    fs_full, full = _ends(problem, monkeypatch)
    assert fs_full.nlp.solver is not fs_screened.nlp.solver  # two builds
    assert sum(calls) == 0 and screens > 0 and full_screened < len(calls)  # the screen did replace full solves
    for k, (got, want) in enumerate(zip(screened, full)):
        assert got is not None and want is not None
        mine, theirs = got[1].design.to_dict(), want[1].design.to_dict()
        assert mine.keys() == theirs.keys()
        for key in theirs:
            assert math.isclose(mine[key], theirs[key], rel_tol=1e-8, abs_tol=0.0), (k, key)
        for obj in fs_full.objectives:
            assert math.isclose(pareto.objective_value(got[1], obj), pareto.objective_value(want[1], obj),
                                rel_tol=1e-9)


@pytest.mark.parametrize("variant, options", [("warm_solver", nlp_module._IPOPT_WARM),
                                              ("screen_solver", nlp_module._IPOPT_SCREEN)])
def test_variant_on_shared_derivatives_iterates_as_one_built_afresh(variant, options):
    """The same IPOPT iterates, bit for bit, from the variant and from ``nlpsol`` deriving everything anew."""
    problem = load_problem(PROTOTYPE)
    fs = pareto.front_solver(problem, tuple(problem.pareto_objectives))
    nlp = fs.nlp
    a, b = nlp.base_ab()
    a[fs.rows[0]], b[fs.rows[0]] = 1.0, 0.0
    ok, _, x, lam_g, _, params = nlp.run(fs.starts[0], a, b, t_bounds=(nlp_module.INACTIVE, 40.0))
    assert ok
    lbx, ubx = nlp._bounds((nlp_module.INACTIVE, 40.0), np.zeros(nlp.n_req))
    afresh = ca.nlpsol("afresh", "ipopt", nlp._nlp, options)
    for x0 in fs.starts[1:4]:  # cold starts: many iterations to agree on
        args = {"x0": np.clip(x0, lbx, ubx), "p": params, "lbx": lbx, "ubx": ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
        if variant == "warm_solver":
            args.update(x0=x, lam_g0=lam_g, lam_x0=nlp.last_lam_x)
        mine_solver = getattr(nlp, variant)()
        mine = np.array(mine_solver(**args)["x"]).ravel()
        theirs = np.array(afresh(**args)["x"]).ravel()
        assert mine_solver.stats()["return_status"] == afresh.stats()["return_status"]
        assert mine_solver.stats()["iter_count"] == afresh.stats()["iter_count"]
        np.testing.assert_array_equal(mine, theirs)


@pytest.mark.parametrize("path", [PROTOTYPE, KNEE, "problems/rehab_exoskeleton.yaml", "problems/hopping_leg.yaml"])
def test_dense_check_skips_its_polish_only_where_the_polished_minimum_is_met(path):
    """Where the grid finds a row clearly met and skips the polish, the polished minimum (the
    route before) is met too, so the refinement decides alike; elsewhere the values are the same."""
    problem = load_problem(path)
    fs = pareto.front_solver(problem, tuple(problem.pareto_objectives))
    nlp = fs.nlp
    a, b = nlp.base_ab()
    for row in fs.rows:
        b[row] = 0.0  # the objectives' rows at their reference: some met, some not
    params = nlp._params(a, b, np.zeros(nlp.n_req), 1.0)
    rng = np.random.default_rng(5)
    skipped = 0
    for _ in range(40):
        values = {}
        for p in problem.parameters:
            values[p.name] = p.value if p.fixed else math.exp(rng.uniform(math.log(p.lower), math.log(p.upper)))
        x = nlp.x0(values)
        design = nlp.design(x)
        for name in nlp._grids:
            r_fast, v_fast = nlp._dense_worst(name, design, x, params)
            r_full, v_full = nlp._dense_worst(name, design, x, params, polish=True)
            if (r_fast, v_fast) != (r_full, v_full):
                skipped += 1
                assert v_full > 0.0 and v_fast >= v_full
    assert skipped > 0


def test_secant_warm_starts_give_the_front_of_plain_warm_starts(monkeypatch):
    """The chain's points warm-started from the secant of the last two against the same chain
    warm-started from the last point alone (the route before), on freshly built NLPs."""
    problem = load_problem(PROTOTYPE)
    monkeypatch.setattr(nlp_module, "_BUILT", {})
    secant = pareto.pareto_front(problem, points=40)
    plain_maximise = pareto._FrontSolver.maximise

    def without_guess(self, k, holds, x0s, warm=False, guess=None):
        return plain_maximise(self, k, holds, x0s, warm)

    monkeypatch.setattr(pareto._FrontSolver, "maximise", without_guess)
    monkeypatch.setattr(nlp_module, "_BUILT", {})
    plain = pareto.pareto_front(problem, points=40)
    assert len(secant.points) == len(plain.points) == 40
    for mine, theirs in zip(secant.points, plain.points):
        for key, value in theirs.design.items():
            assert math.isclose(mine.design[key], value, rel_tol=1e-8), key
        for v, w in zip(mine.values, theirs.values):
            assert math.isclose(v, w, rel_tol=1e-9)
