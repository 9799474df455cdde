"""The report's software versions: from the imported packages' ``__version__``, against their metadata."""

from importlib import metadata

import casadi  # noqa: F401  (imported, so that their own __version__ is what the report reads)
import cvxpy  # noqa: F401
import matplotlib  # noqa: F401
import numpy  # noqa: F401
import pint  # noqa: F401
import pydantic  # noqa: F401
import scipy  # noqa: F401

from codesign.review import _versions


def test_versions_are_the_installed_distributions():
    got = _versions()
    for name in ("codesign", "casadi", "cvxpy", "numpy", "scipy", "pint", "pydantic", "matplotlib"):
        assert got[name] == metadata.version(name), name
