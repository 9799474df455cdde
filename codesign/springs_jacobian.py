"""SLSQP's own finite-difference Jacobian of the spring search's rows, its points analysed together.

Without a ``jac``, SciPy's SLSQP differentiates a constraint by
``scipy.optimize._numdiff.approx_derivative`` (two-point, ``abs_step`` its ``eps``, within the bounds),
evaluating the rows at one perturbed point after another; each evaluation is a nonlinear spring's plants
at its operating forces (:func:`codesign.springs_solve.analyze_profile`).  :func:`slsqp_jacobian` makes
the same call with the same steps and hands SciPy a map (``workers``) that evaluates every perturbed
point in one batch (:meth:`codesign.springs_solve._Search.rows_many`): each point's rows are those of
its own evaluation to the last bit, so the Jacobian, and SLSQP's path, are SciPy's
(``tests/test_robust_batch.py`` compares them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["slsqp_jacobian"]


def slsqp_jacobian(fun: Callable, many: Callable, bounds: Sequence[tuple[float, float]]) -> Callable:
    """The Jacobian SLSQP would approximate for the constraint ``fun``, with ``many(points)`` (the rows at
    each of a list of points) evaluating the perturbed points together.

    Parameters
    ----------
    fun : callable
        The rows at one point.
    many : callable
        The rows at each of a list of points, equal to ``fun`` at each.
    bounds : sequence of (float, float)
        The bounds given to ``scipy.optimize.minimize``.

    Returns
    -------
    callable or None
        None where this SciPy does not have the private functions SLSQP's own
        differencing uses (the caller then leaves the Jacobian to SLSQP: the
        same differences, one point at a time).
    """
    try:  # SciPy's private names (1.17): where another SciPy lacks them, SLSQP differentiates itself
        import inspect

        from scipy.optimize._constraints import old_bound_to_new
        from scipy.optimize._numdiff import approx_derivative
        from scipy.optimize._optimize import _check_clip_x
        from scipy.optimize._slsqp_py import _epsilon

        if "workers" not in inspect.signature(approx_derivative).parameters:
            return None
    except (ImportError, AttributeError, TypeError, ValueError):
        return None
    new_bounds = old_bound_to_new(bounds)

    def together(_wrapped, points):
        return [np.atleast_1d(r) for r in many(list(points))]

    def jac(x):
        # as SLSQP's own cjac (scipy.optimize._slsqp_py): clip, then two-point differences
        x = _check_clip_x(x, new_bounds)
        return approx_derivative(fun, x, method="2-point", abs_step=_epsilon, bounds=new_bounds, workers=together)

    return jac
