"""The spring window: the spring rates for which the task can be met at all (issue 12).

Each end is an NLP on the co-design NLP's virtual rows (push the spring rate down, or up),
every requirement hard, each answer verified by :func:`codesign.metrics.evaluate`.  Split
from :mod:`codesign.optimize`, which re-exports both names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

from .metrics import Analysis, Design, evaluate
from .nlp import INACTIVE, CoDesignNLP
from .nlp_structure import shared_window_rows, window_rows
from .sizing import Sizing
from .spec import Problem

__all__ = ["SpringWindow", "assemble", "cached", "remember", "spring_window", "window_end"]


#: A requirement whose margin is below this at a window's end binds that end.
_WINDOW_BINDING = 1.0 + 1e-4


@dataclass(frozen=True)
class SpringWindow:
    """The spring rates for which the task can be met at all (the paper's steps 2–4, completed).

    The window is the projection of the feasible set onto ``k_s``: a spring
    rate is inside when *some* design with that spring — every other free
    parameter within its bounds, the PI gains re-tuned — meets every
    requirement, static and dynamic.  It depends on the task alone, not on
    the recommendation, so a design that meets every requirement (the
    baseline, say) always lies inside it.

    Attributes
    ----------
    lower, upper : float
        The ends, N/m: each the spring rate of a design found by the NLP and
        verified by direct analysis (so the window certainly reaches them).
    binding : Mapping[str, tuple of str]
        ``"lower"``/``"upper"`` → the requirements at margin 1 in the design at
        that end (what ends the window), or ``("spring_rate bound",)`` when the
        task's own bound on the spring ends it.
    ends : Mapping[str, Mapping[str, float]]
        The design (SI) at each end.
    static : tuple of (float, float) or None
        The static requirements' window of the GP (other parameters free): an
        outer bound, since it leaves the dynamic requirements out.
    chosen : float
        The recommendation's spring rate, N/m.
    limits : tuple of (float, float)
        The task's own bounds on the spring rate, N/m.
    """

    lower: float
    upper: float
    binding: Mapping[str, tuple[str, ...]]
    ends: Mapping[str, Mapping[str, float]]
    static: tuple[float, float] | None
    chosen: float
    limits: tuple[float, float]

    @property
    def bounds(self) -> tuple[tuple[str, str, float], ...]:
        """``(requirement, "lower" or "upper", spring rate N/m)`` for each requirement binding an end."""
        return tuple((name, kind, self.lower if kind == "lower" else self.upper)
                     for kind in ("lower", "upper") for name in self.binding[kind])

    @property
    def exact(self) -> bool:
        """Both ends meet the GP's outer bound (or the task's bounds): the window is exact."""
        if self.static is None:
            return False
        return (math.isclose(self.lower, self.static[0], rel_tol=1e-4)
                and math.isclose(self.upper, self.static[1], rel_tol=1e-4))

    def to_json(self) -> dict:
        return {"min": self.lower, "max": self.upper, "binding": {k: list(v) for k, v in self.binding.items()},
                "static_min": self.static[0] if self.static else None,
                "static_max": self.static[1] if self.static else None, "exact": self.exact}


# key -> (problem, sizing, window); holding the objects keeps their ids from being reused.
_WINDOW_CACHE: dict[tuple, tuple] = {}


def spring_window(problem: Problem, analysis: Analysis, sizing: Sizing | None = None) -> SpringWindow:
    """The spring window of ``problem`` (see :class:`SpringWindow`).

    Each end is an NLP: the smallest (largest) spring rate subject to every
    requirement, started from the recommendation and from the GP's start, each
    answer re-analysed by :func:`codesign.metrics.evaluate`; the best verified
    design gives the end.  Cached per (problem, recommendation), so the CLI,
    ``design.json`` and the report compute it once and show the same one.
    """
    hit = cached(problem, analysis, sizing)
    if hit is not None:
        return hit
    p = problem.parameter("spring_rate")
    if p.fixed:
        window = assemble(problem, analysis, sizing, {})
    else:
        window = assemble(problem, analysis, sizing, {kind: window_end(problem, analysis, sizing, kind)
                                                      for kind in ("lower", "upper")})
    remember(problem, analysis, sizing, window)
    return window


def cached(problem: Problem, analysis: Analysis, sizing: Sizing | None) -> SpringWindow | None:
    """:func:`spring_window`'s answer for these arguments when it is kept, else None."""
    hit = _WINDOW_CACHE.get(_key(problem, analysis, sizing))
    if hit is not None and hit[0] is problem and hit[1] is sizing:
        return hit[2]
    return None


def _key(problem, analysis, sizing) -> tuple:
    return (id(problem), tuple(sorted(analysis.design.to_dict().items())), id(sizing))


def window_end(problem: Problem, analysis: Analysis, sizing: Sizing | None, kind: str) -> tuple:
    """One end of the window of a free spring rate (``kind`` ``"lower"`` or ``"upper"``):
    ``(spring rate, the design there, what binds it)``.  The two ends share nothing but the built
    NLP (neither refines a grid), so each may be solved apart (:mod:`codesign.review_fork`)."""
    design = analysis.design.to_dict()
    p = problem.parameter("spring_rate")
    static = tuple(sizing.windows["spring_rate"]) if sizing is not None else None
    starts = [design] + ([dict(sizing.start)] if sizing is not None and sizing.feasible else [])
    refs = static if static else (design["spring_rate"], design["spring_rate"])
    # One NLP, two virtual rows (push the spring down / up); the unused one stays inactive.
    targets = window_rows(problem, refs)
    # Behind the report front's rows (inactive), so that it is the front's built solver (one build for the two).
    nlp = CoDesignNLP(problem, shared_window_rows(problem, sizing, targets))
    target, better = (targets[0], min) if kind == "lower" else (targets[1], max)
    a, b = nlp.base_ab()
    j = nlp.index(target.name)
    a[j], b[j] = 1.0, 0.0
    found = [design]  # the recommendation meets every requirement: the window reaches it
    # and, should neither start converge, the recommendation moved to the GP's end of the window
    extra = [dict(design, spring_rate=target.required)] if static else []
    converged = False
    for group in (starts, extra):
        for start in group:
            ok, _, x, *_ = nlp.run(nlp.x0(start), a, b, t_bounds=(INACTIVE, 40.0))
            if ok:
                cand = nlp.design(x)
                if evaluate(problem, Design.from_mapping(cand)).feasible:
                    found.append(cand)
                    converged = True
        if converged:
            break
    end = better(found, key=lambda d: d["spring_rate"])
    limit = p.lower if kind == "lower" else p.upper
    if not converged:
        binding = ("unknown: the optimizer found no design beyond the recommendation",)
    elif math.isclose(end["spring_rate"], limit, rel_tol=1e-5):
        binding = ("spring_rate bound",)
    else:
        an = evaluate(problem, Design.from_mapping(end))
        binding = tuple(n for n, m in an.requirements.items()
                        if m.margin is not None and m.margin < _WINDOW_BINDING)
    return end["spring_rate"], dict(end), binding


def assemble(problem: Problem, analysis: Analysis, sizing: Sizing | None, ends: Mapping[str, tuple]) -> SpringWindow:
    """The window from its two :func:`window_end` answers by kind (none needed for a fixed spring rate)."""
    design = analysis.design.to_dict()
    p = problem.parameter("spring_rate")
    static = tuple(sizing.windows["spring_rate"]) if sizing is not None else None
    if p.fixed:
        k = p.value
        return SpringWindow(k, k, MappingProxyType({"lower": ("spring_rate bound",), "upper": ("spring_rate bound",)}),
                            MappingProxyType({"lower": design, "upper": design}), static, k, (k, k))
    values = {kind: ends[kind][0] for kind in ("lower", "upper")}
    designs = {kind: MappingProxyType(dict(ends[kind][1])) for kind in ("lower", "upper")}
    binding = {kind: tuple(ends[kind][2]) for kind in ("lower", "upper")}
    return SpringWindow(values["lower"], values["upper"], MappingProxyType(binding), MappingProxyType(designs),
                        static, analysis.design.spring_rate, (p.lower, p.upper))


def remember(problem: Problem, analysis: Analysis, sizing: Sizing | None, window: SpringWindow) -> None:
    """Keep ``window`` as :func:`spring_window`'s answer for these arguments: one computed
    elsewhere (the report's forked child, :mod:`codesign.review_fork`) is then the one that
    ``design.json`` and the report's text read, not computed a second time."""
    if len(_WINDOW_CACHE) > 32:
        _WINDOW_CACHE.clear()
    _WINDOW_CACHE[_key(problem, analysis, sizing)] = (problem, sizing, window)
