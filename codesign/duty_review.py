"""What the report shows of a duty cycle (issue 15), computed once so the report only draws it.

For the recommendation of a task with ``requirements.duty_cycle``:

* the cycle itself (force and load position against time) and the piston's
  position ``x_p = x_l + F/k_s`` with the recommended spring;
* the valve's four-quadrant envelope in the (load pressure, flow) plane,
  ``Q ≤ Q_o √(1 − P_L/P_s)`` extending and ``−Q ≤ Q_o √(1 + P_L/P_s)``
  retracting, with the cycle's path ``(P_L, Q)`` (each sample on the area of
  its direction) drawn in it;
* the energy per cycle against the spring rate, every other parameter at the
  recommendation (the flow ``A(ẋ_l + Ḟ/k_s)`` depends on the spring, the area
  and the supply alone, so no re-optimisation is needed to read it);
* the **bandwidth–impedance middle**: the design the report recommends for the
  paper's trade alone — the same task with the duty cycle left out and the
  leximin balancing ``large_force_bandwidth`` against ``impedance`` (the
  recommended point of the bandwidth–impedance front) — and what the
  recommendation saves against it.

Compute only; :mod:`codesign.report.duty_section` draws it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .duty import analyze_cycle, direction_areas

__all__ = ["MIDDLE_WEIGHTS", "DutyReview", "duty_review", "energy_against_rate", "middle_found",
           "middle_of", "middle_problem"]

#: The weights of the bandwidth–impedance middle (the first wave's trade).
MIDDLE_WEIGHTS = (("large_force_bandwidth", 1.0), ("impedance", 1.0))

_RATE_POINTS = 161


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class DutyReview:
    """The duty cycle's figures and sentence, SI units; arrays read-only.

    Attributes
    ----------
    time, force, position : numpy.ndarray
        The cycle (s, N, m), periodic cycles closed (the first sample repeated at ``t = T``).
    piston_position : numpy.ndarray
        m, ``x_l + F/k_s`` with the recommended spring, on ``time``.
    load_pressure, flow : numpy.ndarray
        The recommendation's path, Pa and m³/s, on ``time``.
    envelope_pressure, envelope_extend, envelope_retract : numpy.ndarray
        The valve's envelope: ``P_L`` from ``−P_s`` to ``P_s`` (Pa), the largest flow
        extending (m³/s, ≥ 0) and retracting (m³/s, ≤ 0) at each.
    supply_pressure, rated_flow : float
    spring_rates, energies : numpy.ndarray
        N/m and J per cycle, every other parameter at the recommendation.
    window : tuple of float or None
        The spring window (N/m), when computed.
    recommended : Mapping[str, float]
        ``spring_rate`` (N/m), ``energy`` (J), ``impedance_margin``.
    middle : Mapping[str, float] or None
        The bandwidth–impedance middle's ``spring_rate``, ``piston_area``,
        ``energy`` and ``impedance_margin``, and its ``design`` (a dict);
        None when the task has no bandwidth or no impedance requirement, or
        that solve found no design.
    middle_note : str
        Why there is no middle, when there is none.
    """

    time: np.ndarray
    force: np.ndarray
    position: np.ndarray
    piston_position: np.ndarray
    load_pressure: np.ndarray
    flow: np.ndarray
    envelope_pressure: np.ndarray
    envelope_extend: np.ndarray
    envelope_retract: np.ndarray
    supply_pressure: float
    rated_flow: float
    spring_rates: np.ndarray
    energies: np.ndarray
    window: tuple[float, float] | None
    recommended: Mapping[str, float]
    middle: Mapping | None
    middle_note: str = ""

    @property
    def energy_cut(self) -> float | None:
        """``1 − E_recommended/E_middle`` (a fraction), or None without a middle."""
        if self.middle is None:
            return None
        return 1.0 - self.recommended["energy"] / self.middle["energy"]

    @property
    def impedance_share(self) -> float | None:
        """The recommendation's impedance margin over the middle's (a fraction), or None."""
        if self.middle is None:
            return None
        return self.recommended["impedance_margin"] / self.middle["impedance_margin"]


def _params(values: Mapping[str, float], metrics: Mapping[str, float]) -> dict:
    A, A_ret = direction_areas(values)
    return {"k_s": values["spring_rate"], "A": A, "A_ret": A_ret, "P_s": values["supply_pressure"],
            "Q_o": values["valve_rated_flow"], "kappa": values["kappa"], "I": values["I"],
            "V": metrics["V"], "omega_o": metrics["omega_o"]}


def energy_against_rate(cycle, values: Mapping[str, float], rates) -> np.ndarray:
    """Energy per cycle (J) at each spring rate (N/m), the other values (SI design keys) kept."""
    A, A_ret = direction_areas(values)
    xdot, Fdot = cycle.rates()
    w = cycle.weights()
    out = []
    for k in np.asarray(rates, dtype=float):
        v = xdot + Fdot / k
        out.append(values["supply_pressure"] * float(np.dot(w, np.where(v >= 0.0, A, A_ret) * np.abs(v))))
    return np.array(out)


def middle_problem(problem):
    """The task with its duty cycle left out and the leximin on bandwidth against impedance, or None."""
    names = {r.name for r in problem.requirements}
    if not all(n in names for n, _ in MIDDLE_WEIGHTS):
        return None
    return dataclasses.replace(
        problem, requirements=tuple(r for r in problem.requirements if not r.metric.startswith("duty_")),
        weights=MIDDLE_WEIGHTS, pareto_objectives=("large_force_bandwidth", "impedance"), duty_cycle=None)


def _closed(cycle, y):
    return np.append(y, y[0]) if cycle.periodic else np.asarray(y)


def middle_found(solution, middle=None) -> tuple[dict | None, str]:
    """The bandwidth–impedance middle's design (SI, a dict) of ``solution``'s task, or None and why.

    The task's own recommendation where its trade is the paper's; else :func:`middle_of` the
    task.  The one part of :func:`duty_review` that solves (so that it can run elsewhere:
    :mod:`codesign.review_fork`).
    """
    problem = solution.problem
    if dict(problem.weights) == dict(MIDDLE_WEIGHTS):
        return dict(solution.analysis.design.to_dict()), ""  # the task's own trade is the paper's
    return middle_of(problem, middle)


def middle_of(problem, middle=None) -> tuple[dict | None, str]:
    """The bandwidth–impedance middle's design of ``problem`` by its own solve (SI, a dict), or None
    and why: ``middle`` (a :class:`codesign.optimize.Solution` of :func:`middle_problem`) or, by
    default, that solve run here.  Reads the task alone."""
    reduced = middle_problem(problem)
    if reduced is None:
        return None, "the task bounds no large-force bandwidth or no impedance"
    if middle is None:
        from .optimize import solve

        middle = solve(reduced, diagnose=False)
    if middle.status != "optimal":
        return None, "no design meets the task's requirements other than the duty cycle's"
    return dict(middle.analysis.design.to_dict()), ""


def duty_review(solution, window=None, middle=None, found=None) -> DutyReview | None:
    """The duty cycle's review of an optimal ``solution`` (None without a cycle or a design).

    Parameters
    ----------
    solution : codesign.optimize.Solution
    window : codesign.optimize.SpringWindow, optional
    middle : codesign.optimize.Solution, optional
        The bandwidth–impedance middle, when the caller has solved it; by
        default solved here (one more solve of :func:`middle_problem`).
    found : tuple, optional
        :func:`middle_found` of ``solution``, when computed already (``middle`` is then not read).
    """
    from .metrics import analyze

    problem = solution.problem
    cycle = problem.duty_cycle
    if cycle is None or solution.status != "optimal":
        return None
    a = solution.analysis
    values = a.design.to_dict()
    run = analyze_cycle(cycle, _params(values, a.metrics))
    P_s, Q_o = values["supply_pressure"], values["valve_rated_flow"]
    P = np.linspace(-P_s, P_s, 401)
    spring = problem.parameter("spring_rate")
    lo, hi = (spring.lower, spring.upper) if not spring.fixed else (spring.value / 10.0, spring.value * 10.0)
    if window is not None:
        lo, hi = min(lo, window.lower / 2.0), max(hi, window.upper * 2.0)
    rates = np.geomspace(lo, hi, _RATE_POINTS)
    recommended = {"spring_rate": values["spring_rate"], "energy": run.metrics["duty_energy_per_cycle"],
                   "impedance_margin": _impedance_margin(a)}
    d, note = found if found is not None else middle_found(solution, middle)
    mid = None
    if d is not None:
        again = analyze(problem, d)  # on the whole task: the cycle's energy, the same impedance
        mid = {"spring_rate": d["spring_rate"], "piston_area": d["piston_area"],
               "energy": again.metrics["duty_energy_per_cycle"], "impedance_margin": _impedance_margin(again),
               "design": dict(d)}
    return DutyReview(
        time=_frozen(np.append(cycle.time, cycle.duration) if cycle.periodic else cycle.time),
        force=_frozen(_closed(cycle, cycle.force)), position=_frozen(_closed(cycle, cycle.position)),
        piston_position=_frozen(_closed(cycle, cycle.position + cycle.force / values["spring_rate"])),
        load_pressure=_frozen(_closed(cycle, run.load_pressure)), flow=_frozen(_closed(cycle, run.flow)),
        envelope_pressure=_frozen(P), envelope_extend=_frozen(Q_o * np.sqrt(1.0 - P / P_s)),
        envelope_retract=_frozen(-Q_o * np.sqrt(1.0 + P / P_s)), supply_pressure=P_s, rated_flow=Q_o,
        spring_rates=_frozen(rates), energies=_frozen(energy_against_rate(cycle, values, rates)),
        window=(window.lower, window.upper) if window is not None else None,
        recommended=recommended, middle=mid, middle_note=note)


def _impedance_margin(analysis) -> float:
    m = analysis.requirements.get("impedance")
    return m.margin if m is not None and m.margin is not None else math.nan
