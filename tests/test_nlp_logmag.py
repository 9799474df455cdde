"""The paper's NLP rows as sums of logs (issue 17) against the complex division they replaced.

:func:`codesign.plant_polar.ideal_log_mag2` writes ``ln|T|²``, ``ln|Z/k_s|²`` and ``ln|L|²``
as ``ln|numerator|² − ln|denominator|²``; the rows of
:meth:`codesign.nlp.CoDesignNLP._build_ideal` read it.  The reference is the route before:
``ln(re² + im²)`` of :func:`codesign.plant.response_part`'s complex division.  Compared are
the responses themselves with their first and second derivatives, and the whole NLP as
IPOPT sees it — ``nlp_g``, ``nlp_jac_g`` and ``nlp_hess_l`` of the built solver against those of
the same problem built with the old rows — at random points, to rounding.
"""

import casadi as ca
import numpy as np
import pytest

from codesign import nlp as nlp_module
from codesign import plant, plant_polar
from codesign.spec import load_problem

TASKS = ["problems/mit_leglab_prototype.yaml", "problems/hopping_leg.yaml", "problems/rehab_exoskeleton.yaml"]


def _old_log_mag2(kappa, I, V, W, which):
    re, im = plant.response_part(kappa, I, V, W, which)
    return ca.log(re**2 + im**2) if isinstance(W, ca.SX) else np.log(re**2 + im**2)


@pytest.mark.parametrize("which", ["T", "Z", "L"])
def test_log_magnitude_its_gradient_and_hessian_match_the_complex_division(which):
    z = ca.SX.sym("z", 4)  # ln κ, ln I, ln V, ln W: the NLP's variables enter as logs
    kappa, I, V, W = (ca.exp(z[k]) for k in range(4))
    new, old = plant_polar.ideal_log_mag2(kappa, I, V, W, which), _old_log_mag2(kappa, I, V, W, which)
    fn = ca.Function("f", [z], [new, ca.gradient(new, z), ca.hessian(new, z)[0],
                                old, ca.gradient(old, z), ca.hessian(old, z)[0]])
    rng = np.random.default_rng(17)
    for _ in range(200):
        point = rng.uniform([-3.0, -5.0, -1.0, -5.0], [5.0, 3.0, 4.0, 3.0])
        got = [np.array(v) for v in fn(point)]
        for a, b in zip(got[:3], got[3:]):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(b)))))
    # the numpy route (the dense checks and tests evaluate the same function on arrays)
    vals = rng.uniform(0.1, 10.0, (4, 50))
    np.testing.assert_allclose(plant_polar.ideal_log_mag2(*vals, which), _old_log_mag2(*vals, which), rtol=1e-12)


def _built(problem, monkeypatch):
    # A build of its own, not the cached structure (the suite's cache is left as it was).
    monkeypatch.setattr(nlp_module, "_BUILT", {})
    return nlp_module.CoDesignNLP(problem)


@pytest.mark.parametrize("path", TASKS)
def test_nlp_functions_match_the_old_rows_at_random_points(path, monkeypatch):
    problem = load_problem(path)
    new = _built(problem, monkeypatch)
    with monkeypatch.context() as m:
        m.setattr(plant_polar, "ideal_log_mag2", _old_log_mag2)
        old = _built(problem, m)
    assert old.lbg.tolist() == new.lbg.tolist() and old.nx == new.nx
    rng = np.random.default_rng(0)
    a, b = new.base_ab()
    for k in range(5):
        x = rng.uniform(0.0, 1.0, new.nx)
        x[new.n_free + 1] = rng.uniform(-2.0, 2.0)  # ln Ω_c
        p = new._params(a + rng.uniform(0.0, 1.0, a.shape), b, rng.uniform(0.0, 1.0, a.shape), 1.0)
        lam = rng.standard_normal(len(new.lbg))
        for name, args in (("nlp_g", [x, p]), ("nlp_jac_g", [x, p]), ("nlp_hess_l", [x, p, 1.0, lam])):
            f_new, f_old = new.solver.get_function(name), old.solver.get_function(name)
            assert f_new.sparsity_out(f_new.n_out() - 1) == f_old.sparsity_out(f_old.n_out() - 1), name
            got = np.array(f_new(*args)[-1] if f_new.n_out() > 1 else f_new(*args))
            want = np.array(f_old(*args)[-1] if f_old.n_out() > 1 else f_old(*args))
            scale = max(1.0, float(np.max(np.abs(want))))
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10 * scale, err_msg=f"{path} {name} {k}")
