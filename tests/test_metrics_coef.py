"""The analysis on bare coefficients (``metrics._Coef``) against the same analysis through
``numpy.polynomial.Polynomial``, which it replaced: every metric and margin, on random designs of
every shipped task (met, unmet, unstable), to the bit; ``Design.to_dict`` against ``asdict``; the dense
check's single responses (``plant.response_part``) against ``plant.response_expressions``."""

import dataclasses
import glob
import math

import numpy as np
import pytest

from codesign import load_problem, metrics, plant
from codesign.metrics import Design, evaluate

TASKS = sorted(glob.glob("problems/*.yaml"))


def _random_designs(problem, n, rng):
    """Log-uniform over each free parameter's bounds, the fixed values as given; and a few beyond
    the bounds (a loop gain far too high: unstable, or metrics without a crossing)."""
    out = []
    for k in range(n):
        values = {}
        for p in problem.parameters:
            if p.fixed:
                values[p.name] = p.value
            else:
                lo, hi = math.log(p.lower), math.log(p.upper)
                if k % 5 == 4:
                    lo, hi = lo - 2.0, hi + 2.0
                values[p.name] = math.exp(rng.uniform(lo, hi))
        out.append(Design.from_mapping(values))
    return out


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.mark.parametrize("path", TASKS)
def test_coefficient_analysis_is_the_polynomial_class_analysis(path, monkeypatch):
    problem = load_problem(path)
    rng = np.random.default_rng(17)
    designs = _random_designs(problem, 30 if "full" not in path and "toleranced" not in path else 8, rng)
    fast = [evaluate(problem, d) for d in designs]
    # The route before: the class itself, and plant's polynomials built with it.
    monkeypatch.setattr(metrics, "_Coef", np.polynomial.Polynomial)
    monkeypatch.setattr(metrics, "_magnitude", plant.magnitude_polynomials)
    slow = [evaluate(problem, d) for d in designs]
    unmet = 0
    for f, s in zip(fast, slow):
        assert f.metrics.keys() == s.metrics.keys()
        for key in s.metrics:
            assert _same(f.metrics[key], s.metrics[key]), (path, key, f.metrics[key], s.metrics[key])
        assert f.requirements == s.requirements
        unmet += not s.feasible
    assert unmet > 0  # the comparison covers designs that miss a requirement


def test_to_dict_is_asdict_without_the_nones():
    d = Design(1e5, 1e-4, 2e7, 1e-4, 1e-3, 2.0, 0.3, sensor_resolution=None, bulk_modulus=1.5e9)
    assert d.to_dict() == {k: v for k, v in dataclasses.asdict(d).items() if v is not None}
    assert list(d.to_dict()) == [k for k, v in dataclasses.asdict(d).items() if v is not None]


def test_response_part_is_response_expressions():
    """The dense check's single responses against the full set they are taken from, to the bit."""
    from codesign import plant

    rng = np.random.default_rng(3)
    for _ in range(50):
        kappa, I, V = np.exp(rng.uniform(-3.0, 5.0, 3))
        W = np.exp(rng.uniform(-7.0, 4.0, 200))
        full = plant.response_expressions(kappa, I, V, W)
        for which in ("T", "Z", "L"):
            re, im = plant.response_part(kappa, I, V, W, which)
            np.testing.assert_array_equal(re, full[f"{which}_re"])
            np.testing.assert_array_equal(im, full[f"{which}_im"])
