"""GPs compiled once per structure and re-solved with new values (issue 17).

cvxpy spends nearly all of a small GP's time canonicalising it (``get_problem_data``),
not solving it.  A GP whose numbers are ``cp.Parameter(pos=True)`` and that is DPP
(``is_dgp(dpp=True)``) keeps its canonical form: a re-solve with new parameter values
only substitutes them (cvxpy takes their logarithms) and calls the solver.  The static
sizing of :mod:`codesign.sizing` asks for the same few GPs over and over — every catalog
candidate, sweep point and leximin stage of one *structure* (which parameters are free,
which requirements are present, their senses and weights) differ only in numbers.

A DPP build costs about twice an ordinary one (some 7 ms more), but every GP of a key is
built the same way, the first included: the solver is then given the same form every time,
and where the optimum is not unique (a direction no requirement pushes) it returns the same
point whatever was solved before — a one-off build first would make an answer depend on
the order of the calls.  Only a problem with a number that cannot be a positive parameter
(a zero) is built with plain numbers, every time.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Mapping

__all__ = ["CACHE_MAX", "PARAMETRIC", "CompiledGP", "clear", "compiled"]

#: Compiled GPs kept (least recently used first out).
CACHE_MAX = 64

#: False: every GP is built afresh with plain numbers and not kept (the reference the tests
#: compare the kept, parametric GPs with).
PARAMETRIC = True

_CACHE: OrderedDict = OrderedDict()
_ONE_OFF: set = set()  # keys whose parametric form was not DPP: always built with plain numbers


class CompiledGP:
    """One GP: the cvxpy problem, its handles, and its numbers (parameters when ``dpp``).

    A builder writes every number of the problem as ``gp.num(name)``: a float from
    ``numbers`` for a one-off build, a positive ``cp.Parameter`` of that name for a
    kept one.  The builder stores the problem in ``prob`` and whatever it needs to read
    the answer (variables, constraints) in ``handles``.

    Parameters
    ----------
    cp : module
        cvxpy.
    dpp : bool
        Numbers as parameters (kept and re-solved) or as constants (one-off).
    numbers : mapping
        Name → positive finite value.
    """

    def __init__(self, cp, dpp: bool, numbers: Mapping[str, float]):
        self.cp, self.dpp, self.numbers = cp, dpp, dict(numbers)
        self.params: dict = {}
        self.prob = None
        self.handles: dict = {}

    def num(self, name: str):
        """The number called ``name``: a float, or its parameter (set to the value)."""
        value = self.numbers[name]
        if not self.dpp:
            return value
        p = self.params.get(name)
        if p is None:
            p = self.params[name] = self.cp.Parameter(pos=True, name=name)
            p.value = value
        return p

    def load(self, numbers: Mapping[str, float]) -> None:
        """Set every parameter to its value in ``numbers`` (a re-solve with another problem's numbers)."""
        old, self.numbers = self.numbers, dict(numbers)
        for name, p in self.params.items():
            # Only the changed ones: cvxpy validates every value set (~0.1 ms each), and the
            # problems of one structure passed in turn (catalog candidates) share most numbers.
            if numbers[name] != old[name]:
                p.value = numbers[name]


def _positive(numbers: Mapping[str, float]) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in numbers.values())


def compiled(cp, key: tuple, numbers: Mapping[str, float], build: Callable[[CompiledGP], None]) -> tuple[CompiledGP, bool]:
    """The GP of ``key`` with ``numbers``: the kept one re-loaded, or a new build.

    Parameters
    ----------
    cp : module
        cvxpy.
    key : tuple
        Everything the problem's form depends on beyond ``numbers`` (hashable; include
        the thread: a kept problem holds its last answer, so two threads must not share it).
    numbers : mapping
        Every number ``build`` asks for, by name.
    build : callable
        Fills a fresh :class:`CompiledGP` (see there).

    Returns
    -------
    (CompiledGP, bool)
        The GP, and whether its DGP form is already checked (a kept DPP build was
        checked with ``is_dgp(dpp=True)`` when built; a one-off build is for the caller to check).
    """
    gp = _CACHE.get(key) if PARAMETRIC else None
    if gp is not None:
        gp.load(numbers)
        _CACHE.move_to_end(key)
        return gp, True
    # Parameters must be positive: a zero (no rod, no power point force) is built as a constant.
    dpp = PARAMETRIC and key not in _ONE_OFF and _positive(numbers)
    gp = CompiledGP(cp, dpp, numbers)
    build(gp)
    if not dpp:
        return gp, False
    if not gp.prob.is_dgp(dpp=True):  # not expected: then this key is built one-off every time
        _ONE_OFF.add(key)
        gp = CompiledGP(cp, False, numbers)
        build(gp)
        return gp, False
    _CACHE[key] = gp
    if len(_CACHE) > CACHE_MAX:
        _CACHE.popitem(last=False)
    return gp, True


def clear() -> None:
    """Forget every kept GP (tests: the next call of each key builds it afresh)."""
    _CACHE.clear()
    _ONE_OFF.clear()
