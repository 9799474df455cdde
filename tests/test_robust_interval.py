"""The yield's Clopper–Pearson interval (:func:`codesign.robust.clopper_pearson`) against its textbook
form: the quantiles of ``scipy.stats.beta`` (what it was computed by before it took
:func:`scipy.special.betaincinv`, to spare a solve the import of ``scipy.stats``).  Equal to the last bit."""

from __future__ import annotations

import pytest
from scipy.stats import beta

from codesign import robust


@pytest.mark.parametrize("n", [1, 2, 7, 100, 2000, 4000])
@pytest.mark.parametrize("confidence", [robust.CONFIDENCE, 0.99])
def test_the_interval_is_the_beta_quantiles(n, confidence):
    alpha = 1.0 - confidence
    ks = sorted({*range(min(n, 40) + 1), *range(max(0, n - 40), n + 1), *range(0, n + 1, 37)})
    for k in ks:
        lo = 0.0 if k == 0 else float(beta.ppf(alpha / 2.0, k, n - k + 1))
        hi = 1.0 if k == n else float(beta.ppf(1.0 - alpha / 2.0, k + 1, n - k))
        assert robust.clopper_pearson(k, n, confidence) == (lo, hi), k
