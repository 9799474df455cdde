"""A nonlinear spring's design analysed at its operating forces (:mod:`codesign.springs_solve`'s check).

Each requirement holds at the operating forces of :func:`codesign.springs.operating_forces` (the NLP's
rows) or on a dense grid of them (the exact check), each force the linear plant of
:func:`codesign.springs.design_at_force`; every plant of a batch of designs is analysed at once by
:func:`codesign.robust_batch.metrics_of` (the paper's model on arrays, else one
:func:`codesign.metrics.evaluate` each).  A requirement's margin is the worst over its forces.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import springs
from .metrics import margin_of
from .robust_batch import metrics_of
from .spec import LOOP_SHAPE_REQUIREMENTS, Problem

__all__ = ["DENSE_FORCES", "OperatingAnalyses", "ProfileAnalysis", "analyze_profile", "analyze_profiles"]

#: Forces of the dense check per requirement range.
DENSE_FORCES = 201
_FLOOR = -20.0  # ln margin of an unstable or undefined metric
_WHOLE_RANGE = (*LOOP_SHAPE_REQUIREMENTS, "force_resolution")  # held over |F| ≤ max_force
_MEMO_MAX = 256  # analyses an OperatingAnalyses keeps (SLSQP's repeats are a few calls apart)


@dataclass(frozen=True)
class ProfileAnalysis:
    """Margins of one nonlinear-spring design, each the worst over its operating forces.

    Attributes
    ----------
    values : Mapping[str, float]
        The design (SI), with the profile's keys and ``spring_rate = k(0)``.
    profile : springs.Profile
    margins : Mapping[str, Margin]
        By requirement: the worst margin over its forces.
    worst_force : Mapping[str, float]
        By requirement: the force (N) of that worst margin.
    per_force : Mapping[str, tuple]
        By requirement: ``(force, margin)`` pairs checked.
    """

    values: Mapping[str, float]
    profile: springs.Profile
    margins: Mapping
    worst_force: Mapping[str, float]
    per_force: Mapping[str, tuple]

    @property
    def feasible(self) -> bool:
        return all(m.met for m in self.margins.values())

    def log_margins(self) -> dict[str, float]:
        return {n: (math.log(m.margin) if m.margin and m.margin > 0 else _FLOOR) for n, m in self.margins.items()}


def _max_force(values):
    return values["supply_pressure"] * values["piston_area"]


def _forces_for(problem, values, profile, req, extra, dense: bool):
    if not dense:
        return springs.operating_forces(problem, values, profile, req, extra.get(req.name, ()))
    forces = getattr(req, "forces", None)
    if forces is None and req.name in _WHOLE_RANGE:
        forces = (0.0, _max_force(values))
    if forces is None:
        return [0.0]
    if len(forces) == 1:
        return [forces[0]]
    pts = list(np.linspace(forces[0], forces[1], DENSE_FORCES))
    if profile.type == "dual_rate":  # both sides of the exact step
        Ft = profile.transition_force
        pts += [f for f in (Ft * (1 - 1e-9), Ft) if forces[0] <= f <= forces[1]]
    return sorted(set(pts))


def analyze_profile(problem: Problem, values: Mapping[str, float], *, smooth: bool = False, dense: bool = True,
                    extra: Mapping[str, tuple] | None = None) -> ProfileAnalysis:
    """Every requirement's margin at its operating forces (dense grid and exact profile by default)."""
    return analyze_profiles(problem, [values], smooth=smooth, dense=dense, extra=extra)[0]


def analyze_profiles(problem: Problem, designs, *, smooth: bool = False, dense: bool = True,
                     extra: Mapping[str, tuple] | None = None) -> list[ProfileAnalysis]:
    """:func:`analyze_profile` of several designs, their plants' metrics computed together (each
    plant's figures are its own, whatever else is in the batch)."""
    extra = extra or {}
    prepared, plants = [], {}
    for j, values in enumerate(designs):
        values = dict(values)
        profile = springs.profile_of(problem, values)
        values["spring_rate"] = profile.stiffness(0.0, smooth)
        forces = {r.name: _forces_for(problem, values, profile, r, extra, dense)
                  for r in problem.requirements if r.metric != "spring_travel"}
        # Keyed by k(F): only the spring rate and I (fixed by it) move with force, and most forces
        # of a range share a rate (a dual rate is piecewise constant away from its transition).
        # The plant (design_at_force, whose rate is this k(F)) is built once per rate.
        rate_at: dict[float, float] = {}
        for fs in forces.values():
            for F in fs:
                if F not in rate_at:
                    rate_at[F] = rate = profile.stiffness(F, smooth)
                    if (j, rate) not in plants:
                        plants[(j, rate)] = springs.design_at_force(values, profile, F, smooth, rate)
        prepared.append((values, profile, forces, rate_at))
    table = metrics_of(problem, plants)
    out = []
    for j, (values, profile, forces, rate_at) in enumerate(prepared):
        margins, worst_force, per = {}, {}, {}
        for r in problem.requirements:
            if r.metric == "spring_travel":  # the deflection at the largest force, on the profile
                pairs = [(_max_force(values), margin_of(r, abs(profile.deflection(_max_force(values)))))]
            else:  # one Margin per rate: the forces of a rate share its metric, hence its margin
                by_rate: dict[float, object] = {}
                for rate in {rate_at[F] for F in forces[r.name]}:
                    by_rate[rate] = margin_of(r, table[j, rate][r.metric])
                pairs = [(F, by_rate[rate_at[F]]) for F in forces[r.name]]
            F, m = min(pairs, key=lambda p: -math.inf if p[1].margin is None else p[1].margin)
            margins[r.name], worst_force[r.name], per[r.name] = m, F, tuple(pairs)
        out.append(ProfileAnalysis(values, profile, margins, worst_force, per))
    return out


class OperatingAnalyses:
    """The smoothed analyses at the operating forces of a search's points, each point analysed once.

    SLSQP evaluates its constraint at a point and then differentiates it there: SciPy's
    ``approx_derivative`` evaluates the centre again (its ``f0``), and the step in the level ``t``
    leaves the design, hence its analysis, unchanged; a run's first analysis (its start) is its
    first evaluation's too.  About a third of a spring solve's analyses were such repeats.  A repeat
    is the same computation on the same numbers (a point's figures do not depend on the rest of
    its batch, :func:`analyze_profiles`), so it is returned from here, the same object.

    Parameters
    ----------
    problem : Problem
    values_of : callable
        A point's design (SI) from its scaled coordinates ``u``.
    extra : callable
        The search's added operating forces by requirement (a mapping), asked for at each call: where
        they have changed since the last, every kept analysis is dropped.
    """

    def __init__(self, problem: Problem, values_of, extra):
        self.problem, self.values_of, self.extra = problem, values_of, extra
        self._memo: dict[bytes, ProfileAnalysis] = {}
        self._state: tuple | None = None
        self.computed = 0  # analyses made (not returned from the memo)

    def __call__(self, us) -> list[ProfileAnalysis]:
        """The analyses (``smooth``, at the operating forces) at each of the scaled points ``us``."""
        extra = self.extra()
        state = tuple(sorted(extra.items()))
        if state != self._state or len(self._memo) > _MEMO_MAX:
            self._memo.clear()
            self._state = state
        keys = [np.ascontiguousarray(u, dtype=float).tobytes() for u in us]
        missing = {k: u for k, u in zip(keys, us) if k not in self._memo}
        if missing:
            got = analyze_profiles(self.problem, [self.values_of(u) for u in missing.values()], smooth=True,
                                   dense=False, extra=extra)
            self._memo.update(zip(missing, got))
            self.computed += len(got)
        return [self._memo[k] for k in keys]
