"""Nonlinear springs: force–deflection profiles and the operating-force plants they make.

A spring profile gives the deflection ``δ(F)`` and the local stiffness
``k(F) = dF/dδ`` (symmetric in the sign of ``F``):

* ``linear`` — ``k(F) = k``;
* ``dual_rate`` — a soft and a stiff spring in series, the soft one solid at
  the transition force ``F_t``: ``k = k_soft k_stiff/(k_soft + k_stiff)`` for
  ``|F| < F_t`` and ``k_stiff`` above;
* ``table`` — force–deflection points, ``δ(F)`` a monotone PCHIP.

Each linear metric at an operating force ``F`` is the linear plant's with the
local stiffness ``k(F)`` and the *physical* PI gains, which software sets and
which do not change with force.  From :func:`codesign.plant.physical_gains`,
``K = κ ω_o A/(k K_v) = κ Q_o/(P_s A K_v)`` does not involve the spring, so
``κ`` is the same at every force, and ``K_i = I ω_o`` fixed gives
``I(F) = I(0) k(0)/k(F)``; ``ω_o ∝ k`` and ``V ∝ 1/k`` follow from eq 12.
The design's ``kappa`` and ``I`` are referred to ``k(0)``.

The optimizer sees the dual-rate transition through a logistic blend of the
compliance of width :data:`SMOOTH_WIDTH` × ``F_t`` (smooth for the solver);
every check after a solve uses the exact piecewise profile.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = [
    "SMOOTH_WIDTH",
    "SPRING_KEYS",
    "Profile",
    "design_at_force",
    "is_nonlinear",
    "operating_force_instances",
    "operating_forces",
    "profile_of",
    "read_table",
    "refuse_profile",
    "series_rate",
]

#: Design keys of a dual-rate profile (SI: N/m, N/m, N).
SPRING_KEYS = ("soft_rate", "stiff_rate", "transition_force")

#: Width of the smoothed transition, as a fraction of the transition force.
SMOOTH_WIDTH = 0.015


def series_rate(k_soft, k_stiff):
    """Rate of two springs in series, N/m."""
    return k_soft * k_stiff / (k_soft + k_stiff)


def _logistic(x):
    return 0.5 * (1.0 + math.tanh(0.5 * x))


@dataclass(frozen=True)
class Profile:
    """One spring's force–deflection profile (SI).

    Attributes
    ----------
    type : {"linear", "dual_rate", "table"}
    rate : float or None
        ``linear``: the rate, N/m.
    soft_rate, stiff_rate, transition_force : float or None
        ``dual_rate``: N/m, N/m, N.
    forces, deflections : tuple of float
        ``table``: the points (N, m), from ``(0, 0)``, both increasing.
    """

    type: str
    rate: float | None = None
    soft_rate: float | None = None
    stiff_rate: float | None = None
    transition_force: float | None = None
    forces: tuple = ()
    deflections: tuple = ()

    def _pchip(self):
        from scipy.interpolate import PchipInterpolator

        return PchipInterpolator(np.array(self.forces), np.array(self.deflections), extrapolate=True)

    def stiffness(self, force, smooth: bool = False):
        """Local stiffness ``k(F) = dF/dδ``, N/m; ``smooth`` blends the dual-rate transition."""
        F = abs(float(force))
        if self.type == "linear":
            return self.rate
        if self.type == "table":
            slope = float(self._pchip().derivative()(min(F, self.forces[-1])))
            return 1.0 / slope
        if smooth:
            w = SMOOTH_WIDTH * self.transition_force
            c = 1.0 / self.stiff_rate + _logistic((self.transition_force - F) / w) / self.soft_rate
            return 1.0 / c
        return series_rate(self.soft_rate, self.stiff_rate) if F < self.transition_force else self.stiff_rate

    def deflection(self, force) -> float:
        """Spring deflection ``δ(F)``, m (odd in F)."""
        F, sign = abs(float(force)), math.copysign(1.0, float(force))
        if self.type == "linear":
            return sign * F / self.rate
        if self.type == "table":
            return sign * float(self._pchip()(F))
        k0, Ft = series_rate(self.soft_rate, self.stiff_rate), self.transition_force
        d = F / k0 if F <= Ft else Ft / k0 + (F - Ft) / self.stiff_rate
        return sign * d

    def energy(self, force) -> float:
        """Energy stored at force F, ``∫ F dδ``, J."""
        F = abs(float(force))
        if self.type == "linear":
            return F * F / (2.0 * self.rate)
        if self.type == "table":
            from scipy.integrate import quad

            p = self._pchip().derivative()
            return float(quad(lambda f: f * float(p(f)), 0.0, F, limit=200)[0])
        k0, Ft = series_rate(self.soft_rate, self.stiff_rate), self.transition_force
        if F <= Ft:
            return F * F / (2.0 * k0)
        return Ft * Ft / (2.0 * k0) + (F * F - Ft * Ft) / (2.0 * self.stiff_rate)

    @property
    def rate_at_zero(self) -> float:
        return self.stiffness(0.0)

    def rate_max(self, max_force: float) -> float:
        """The largest local stiffness for ``|F| ≤ max_force``, N/m."""
        if self.type == "table":
            return max(self.stiffness(f) for f in np.linspace(0.0, max_force, 400))
        return self.stiff_rate if self.type == "dual_rate" and max_force >= self.transition_force else self.rate_at_zero

    def to_json(self, max_force: float) -> dict:
        out = {"type": self.type}
        if self.type == "dual_rate":
            out.update(soft_rate=self.soft_rate, stiff_rate=self.stiff_rate, transition_force=self.transition_force)
        out.update(rate_at_zero=self.rate_at_zero, rate_max=self.rate_max(max_force))
        return out


def read_table(path, source: str = "design.spring.file") -> tuple[tuple, tuple]:
    """Force–deflection points of a CSV file (``force_N, deflection_m`` per row; a header is allowed).

    Raises
    ------
    SpecError
        One line per bad row/column, or the file unreadable.
    """
    from .errors import SpecError
    from .yamlfile import read_text

    text = read_text(path)
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    errors, forces, defl = [], [], []
    for n, row in enumerate(rows, 1):
        if len(row) != 2:
            errors.append((f"{source} row {n}", f"expected two columns (force in N, deflection in m), got {len(row)}"))
            continue
        try:
            f, d = float(row[0]), float(row[1])
        except ValueError:
            if n == 1:  # a header
                continue
            errors.append((f"{source} row {n}", f"expected two numbers, got '{','.join(row)[:60]}'"))
            continue
        for col, v in ((1, f), (2, d)):
            if not math.isfinite(v) or v < 0.0:
                errors.append((f"{source} row {n} column {col}", f"expected a finite number ≥ 0, got {v!r}"))
        if forces and (f <= forces[-1] or d <= defl[-1]):
            errors.append((f"{source} row {n}", "expected force and deflection both increasing (a monotone spring)"))
        forces.append(f)
        defl.append(d)
    if not errors and len(forces) < 2:
        errors.append((source, "expected at least two force–deflection points"))
    if errors:
        raise SpecError(str(path), errors)
    if forces[0] > 0.0:
        forces.insert(0, 0.0)
        defl.insert(0, 0.0)
    elif defl[0] != 0.0:
        raise SpecError(str(path), [(f"{source} row 1", "expected zero deflection at zero force")])
    return tuple(forces), tuple(defl)


def is_nonlinear(problem) -> bool:
    """True when the task gives a dual-rate or tabulated spring."""
    spring = getattr(problem, "spring", None)
    return spring is not None and spring["type"] != "linear"


def profile_of(problem, values: Mapping[str, float]) -> Profile:
    """The profile of a design (``values`` carries the dual-rate keys)."""
    spring = getattr(problem, "spring", None)
    if spring is None or spring["type"] == "linear":
        return Profile("linear", rate=values["spring_rate"])
    if spring["type"] == "table":
        return Profile("table", forces=spring["forces"], deflections=spring["deflections"])
    return Profile("dual_rate", soft_rate=values["soft_rate"], stiff_rate=values["stiff_rate"],
                   transition_force=values["transition_force"])


def design_at_force(values: Mapping[str, float], profile: Profile, force: float, smooth: bool = False,
                    rate: float | None = None) -> dict:
    """The linear plant at one operating force: ``spring_rate = k(F)``, ``I`` scaled (module docstring);
    ``rate``: ``profile.stiffness(force, smooth)`` when the caller has it already."""
    out = {k: v for k, v in values.items() if k not in SPRING_KEYS}
    k0 = profile.rate_at_zero if not smooth else profile.stiffness(0.0, True)
    kF = profile.stiffness(force, smooth) if rate is None else rate
    out["spring_rate"] = kF
    out["I"] = values["I"] * k0 / kF
    return out


#: Interior points of a force range, as fractions of it.
_INTERIOR = (0.25, 0.5, 0.75)


def operating_forces(problem, values: Mapping[str, float], profile: Profile, req, extra=()) -> list[float]:
    """The forces a requirement is imposed at (N): its range's ends, interior points and the
    transition's two sides; loop-shape requirements and the force resolution over ``|F| ≤ max_force``;
    others at 0."""
    from .spec import LOOP_SHAPE_REQUIREMENTS

    whole_range = (*LOOP_SHAPE_REQUIREMENTS, "force_resolution")  # k·δ_sensor is coarsest where k is largest
    forces = getattr(req, "forces", None)
    if forces is None and req.name in whole_range and profile.type != "linear":
        forces = (0.0, values["supply_pressure"] * values["piston_area"])
    if forces is None:
        return [0.0]
    if len(forces) == 1:
        return [forces[0]]
    lo, hi = forces
    out = [lo, hi] + [lo + f * (hi - lo) for f in _INTERIOR]
    if profile.type == "dual_rate":
        Ft = profile.transition_force
        out += [f for f in (Ft * (1 - 2 * SMOOTH_WIDTH), Ft * (1 + 2 * SMOOTH_WIDTH)) if lo <= f <= hi]
    if profile.type == "table":
        out += [f for f in profile.forces if lo <= f <= hi]
    out += [f for f in extra if lo <= f <= hi]
    return sorted(set(out))


def operating_force_instances(problem, values: Mapping[str, float], smooth: bool = False, extra=None) -> list:
    """Per requirement name: the ``(force, linear design values)`` it must hold on."""
    profile = profile_of(problem, values)
    extra = extra or {}
    return {r.name: [(F, design_at_force(values, profile, F, smooth))
                     for F in operating_forces(problem, values, profile, r, extra.get(r.name, ()))]
            for r in problem.requirements}


def refuse_profile(problem, command: str) -> None:
    """Exit 2 in one line for a command that does not yet handle a nonlinear spring."""
    if is_nonlinear(problem):
        from .errors import SpecError

        message = (f"'{command}' does not handle a {problem.spring['type']} spring yet (solve and analyze do); "
                   "use spring_rate for a linear spring")
        raise SpecError(problem.source, [("design.spring", message)])
