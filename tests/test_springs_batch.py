"""The spring search's batched evaluations against the one-at-a-time ones they replace.

``rows_many`` against ``rows`` at each point, and :func:`codesign.springs_jacobian.slsqp_jacobian`
against SciPy's own two-point ``approx_derivative`` called as SLSQP calls it without a ``jac``
(one point after another): equal to the last bit, so SLSQP's path is unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize._constraints import old_bound_to_new
from scipy.optimize._numdiff import approx_derivative
from scipy.optimize._slsqp_py import _epsilon

from codesign.spec import load_problem
from codesign.springs_jacobian import slsqp_jacobian
from codesign.springs_solve import _LEVEL_CAP, _Search

TASK = Path(__file__).resolve().parents[1] / "problems" / "springs" / "dual_rate_spring.yaml"


def test_batched_rows_and_jacobian_equal_slsqps_own():
    search = _Search(load_problem(TASK))
    names = search.names
    held, active = {names[0]: 0.5}, set(names[1:3])
    rng = np.random.default_rng(5)
    nf = len(search.free)
    bounds = [(0.0, 1.0)] * nf + [(-30.0, _LEVEL_CAP)]
    fun = lambda z: search.rows(z, held, active)
    jac = slsqp_jacobian(fun, lambda zs: search.rows_many(zs, held, active), bounds)
    # interior points, and one on the upper bounds (the steps turn inwards there)
    points = [np.append(rng.random(nf), rng.uniform(-1, 1)) for _ in range(3)] + [np.append(np.ones(nf), _LEVEL_CAP)]
    for z, got in zip(points, search.rows_many(points, held, active)):
        np.testing.assert_array_equal(got, search.rows(z, held, active))
    for z in points:
        own = approx_derivative(fun, z, method="2-point", abs_step=_epsilon, bounds=old_bound_to_new(bounds))
        np.testing.assert_array_equal(jac(z), own)
