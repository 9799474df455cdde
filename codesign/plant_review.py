"""What a design review of the completed plant reads (computed here; the report only shows it).

* the model table: which of the completed plant's terms are in, their numbers
  and what each does to the loop;
* the hydraulic stiffness against the spring's (the paper's ``k_h ≫ k_s``
  made explicit), the gain margin and the passivity verdict;
* the open-loop response of valve, piston, spring and sensor (current to
  spring force, the paper's Fig 6 form, in Hz) per plant instance;
* how far the recommendation moves against the ideal model: the same task
  solved without any of the new terms, spring, gains and bandwidth side by side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from . import plant, scenarios
from .spec import PLANT_KEYS, Problem

__all__ = ["PlantReview", "ideal_found", "ideal_of", "ideal_problem", "open_loop", "prepare", "reviewed"]

_EFFECT = {
    "rod_diameter": "single-rod cylinder: retracting on the annulus (less force, more speed, faster ω_o)",
    "bulk_modulus": "oil compressibility: the oil column k_h = β(A₁² + A₂²)/V in series with the spring",
    "oil_volume": "oil per chamber incl. lines (sets k_h with β)",
    "piston_mass": "piston mass between oil column and spring: the oil resonance √((k_s + k_h)/m_p)",
    "hydraulic_damping": "damping ratio of the oil resonance (leakage, seal friction)",
    "valve_natural_frequency": "servo valve's second-order stage (the paper's 'full third order' valve)",
    "valve_damping": "damping ratio of the valve's second-order stage",
    "control_rate": "digital PI: zero-order hold, (1 − e^{−sT})/(sT), a lag of half a sample",
    "control_delay": "computation delay e^{−sT_d}",
}


@dataclass(frozen=True)
class PlantReview:
    """See the module docstring; frequencies in rad/s, stiffnesses N/m.

    ``terms`` rows (key, SI value, effect); ``open_loop`` per instance name:
    (frequency Hz, magnitude dB of N per unit of rated current, phase deg);
    ``ideal`` the ideal model's recommendation (design dict, metrics) or None.
    """

    terms: tuple[tuple[str, float, str], ...]
    hydraulic_stiffness: float | None
    spring_rate: float
    gain_margin_db: float | None
    passivity_index: float | None
    directions: Mapping[str, str]
    open_loop: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    ideal_design: Mapping[str, float] | None
    ideal_metrics: Mapping[str, object] | None
    crossover: float | None = None
    lag_at_crossover: Mapping[str, float] | None = None


def _lags(values: Mapping[str, float]):
    """The unit-gain crossover (rad/s) of the instance with the least phase margin, and the phase each
    new term takes there (deg): the reason the completed loop needs a lower gain."""
    from . import loopshape

    worst = None
    for inst in scenarios.instances(None, values):
        v = inst.values
        st = plant.static_expressions(v["spring_rate"], v["piston_area"], v["supply_pressure"],
                                      v["valve_rated_flow"], v["valve_time_constant"], 0.0, 1.0)
        w_o, V = float(st["omega_o"]), float(st["V"])
        groups = plant.extended_groups(v, w_o, v["spring_rate"], v.get("oil_stiffness"))
        shape = loopshape.loop_shape(v["kappa"], v["I"], V, groups, 1.0)
        if shape.crossovers and (worst is None or shape.phase_margin_deg < worst[0]):
            worst = (shape.phase_margin_deg, w_o, groups, max(shape.crossovers))
    if worst is None:
        return None, None
    _, w_o, groups, W = worst
    lags = {}
    if "Wv" in groups:
        x = W / groups["Wv"]
        lags["valve stage"] = math.degrees(math.atan2(2 * groups["zv"] * x, 1 - x**2))
    if "Wh" in groups:
        x = W / groups["Wh"]
        lags["oil resonance"] = math.degrees(math.atan2(2 * groups["zh"] * x, 1 - x**2))
    if "th" in groups:
        lags["zero-order hold"] = math.degrees(0.5 * W * groups["th"])
    if "td" in groups:
        lags["computation delay"] = math.degrees(W * groups["td"])
    return W * w_o, lags


def ideal_problem(problem: Problem) -> Problem:
    """The same task in the paper's model: every completed-plant term and requirement dropped."""
    keep = tuple(p for p in problem.parameters if p.name not in PLANT_KEYS)
    reqs = tuple(r for r in problem.requirements if r.name not in ("gain_margin", "passive"))
    weights = tuple((n, w) for n, w in problem.weights if n not in ("gain_margin", "passive"))
    baseline = tuple((k, v) for k, v in problem.baseline if k not in PLANT_KEYS) if problem.baseline else None
    return replace(problem, parameters=keep, requirements=reqs, weights=weights, baseline=baseline)


def open_loop(values: Mapping[str, float], f_hz: np.ndarray | None = None):
    """Valve, piston, spring and sensor: spring force per unit of rated current at a fixed load, per instance.

    Returns
    -------
    dict
        Instance name → (frequency Hz, magnitude dB re 1 N, phase deg (unwrapped)).
    """
    f_hz = np.geomspace(1.0, 3000.0, 600) if f_hz is None else np.asarray(f_hz, dtype=float)
    out = {}
    for inst in scenarios.instances(None, values):
        v = inst.values
        st = plant.static_expressions(v["spring_rate"], v["piston_area"], v["supply_pressure"],
                                      v["valve_rated_flow"], v["valve_time_constant"], 0.0, 1.0)
        w_o = float(st["omega_o"])
        groups = plant.extended_groups(v, w_o, v["spring_rate"], v.get("oil_stiffness"))
        groups = {k: g for k, g in groups.items() if k not in ("th", "td")}  # the controller is not in Fig 6
        s = 2j * math.pi * f_hz
        H_re, H_im, _, _ = plant.extra_factors(groups, s.imag / w_o)
        P = (v["valve_rated_flow"] / (v["valve_time_constant"] * s + 1.0)) * v["spring_rate"] / (v["piston_area"] * s)
        P = P * (H_re + 1j * H_im)
        out[inst.name] = (f_hz, 20 * np.log10(np.abs(P)), np.degrees(np.unwrap(np.angle(P))))
    return out


def reviewed(solution) -> bool:
    """Whether ``solution`` has a plant review: its design is in the completed plant's model."""
    a = solution.analysis
    return a is not None and scenarios.is_extended(solution.problem, a.design.to_dict())


def ideal_found(solution, ideal_solution=None) -> tuple[dict | None, dict | None]:
    """The ideal model's recommendation of ``solution``'s task: (design, metrics), SI dicts, or
    ``(None, None)`` (no optimal solve, or ``solution`` not optimal).

    ``ideal_solution``: the task solved in the ideal model, when the caller has it; by default
    solved here.  The one part of :func:`prepare` that solves (so that it can run elsewhere:
    :mod:`codesign.review_fork`).
    """
    if solution.status != "optimal":
        return None, None
    return ideal_of(solution.problem, ideal_solution)


def ideal_of(problem: Problem, ideal_solution=None) -> tuple[dict | None, dict | None]:
    """:func:`ideal_found` of an optimal solution of ``problem``: it reads the task alone."""
    if ideal_solution is None:
        from .optimize import solve

        ideal_solution = solve(ideal_problem(problem))
    if ideal_solution.status != "optimal":
        return None, None
    return dict(ideal_solution.analysis.design.to_dict()), dict(ideal_solution.analysis.metrics)


def prepare(solution, ideal_solution=None, ideal=None) -> PlantReview | None:
    """The plant review of a solve (None for a task in the paper's model).

    Parameters
    ----------
    solution : codesign.optimize.Solution
    ideal_solution : Solution, optional
        The task solved in the ideal model; solved here when not given.
    ideal : tuple, optional
        :func:`ideal_found` of ``solution``, when computed already (``ideal_solution`` is then not read).
    """
    if not reviewed(solution):
        return None
    a = solution.analysis
    values = a.design.to_dict()
    terms = tuple((k, values[k], _EFFECT[k]) for k in PLANT_KEYS if k in values)
    ideal_design, ideal_metrics = ideal if ideal is not None else ideal_found(solution, ideal_solution)
    k_h = a.metrics.get("hydraulic_stiffness")
    crossover, lags = _lags(values)
    return PlantReview(terms, k_h if k_h is not None and math.isfinite(k_h) else None, values["spring_rate"],
                       a.metrics.get("gain_margin_db"), a.metrics.get("passivity_index"), dict(a.directions),
                       open_loop(values), ideal_design, ideal_metrics, crossover, lags)
