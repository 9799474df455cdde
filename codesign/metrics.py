"""Analysis of one design: every metric of DESIGN.md and each requirement's margin.

Frequencies are located exactly rather than by sampling: on ``S = jΩ`` the
squared magnitudes of eqs 13 and 14 are ratios of polynomials in ``x = Ω²``
(:func:`codesign.plant.magnitude_polynomials`), so the −3 dB point, the
resonance peak and the impedance peak are roots of polynomials, polished by
Newton steps, and the unit-gain crossover is the single positive root of a
cubic.  Values at those frequencies come from the plant's own expressions.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from types import MappingProxyType
from typing import Mapping

import numpy as np

from . import loopshape, plant, scenarios
from .exact_poly import Coef as _Coef
from .exact_poly import closed_loop_bandwidth as _closed_loop_bandwidth
from .exact_poly import magnitude_coefs as _magnitude
from .exact_poly import peak as _peak
from .exact_poly import positive_roots as _positive_roots
from .spec import DESIGN_KEYS, PLANT_KEYS, Problem, Requirement

__all__ = ["Design", "Margin", "Analysis", "METRIC_KEYS", "PLANT_METRIC_KEYS", "PLANT_METRIC_DIMENSIONS", "analyze", "evaluate", "margin_of",
           "second_wave_columns",
           "FrequencyResponse", "frequency_response", "ForceSpeedCurve", "force_speed_curve"]

METRIC_KEYS = (
    "omega_o",
    "kappa",
    "I",
    "V",
    "stable",
    "closed_loop_bandwidth",
    "resonance_peak_db",
    "phase_margin_deg",
    "impedance_peak",
    "max_force",
    "no_load_speed",
    "speed_at_power_point",
    "max_power",
    "hydraulic_power",
    "force_resolution",
    "spring_travel",
)

#: Metrics of the completed plant (DESIGN.md Part 2), present when a task uses it.
PLANT_METRIC_KEYS = (
    "gain_margin_db",
    "hydraulic_stiffness",
    "oil_resonance",
    "passivity_index",
    "max_force_retract",
    "no_load_speed_retract",
    "omega_o_retract",
)

#: Dimensions of :data:`PLANT_METRIC_KEYS` (keys of :data:`codesign.units.DIMENSIONS`), for tables.
PLANT_METRIC_DIMENSIONS = {
    "gain_margin_db": "decibel",
    "hydraulic_stiffness": "stiffness",
    "oil_resonance": "frequency",
    "passivity_index": "dimensionless",
    "max_force_retract": "force",
    "no_load_speed_retract": "speed",
    "omega_o_retract": "frequency",
}


def second_wave_columns(problem: Problem, design_keys=(), requirements=()) -> tuple[list[str], list[str]]:
    """The columns a results table (``pareto.csv``, ``sweep.csv``) adds to the first wave's design and
    metric keys, in the order of their tuples: the completed plant's design keys
    (:data:`codesign.spec.PLANT_KEYS`), its metrics (:data:`PLANT_METRIC_KEYS`) and a duty cycle's.

    They follow from the task, not from which points were solved: the plant terms ``problem`` gives
    (and ``design_keys``, a sweep's varied ones), the completed loop's metrics wherever that loop is
    analysed (a plant term, or a ``gain_margin`` or ``passive`` requirement, also among
    ``requirements``, a sweep's varied ones), a duty cycle's where it has one.  A task that uses none
    of them gets none: the first wave's table.

    Returns ``(design keys, metric keys)``.
    """
    from .duty import DUTY_METRIC_KEYS

    plant = [k for k in PLANT_KEYS if problem.parameter(k) is not None or k in design_keys]
    loop = bool(plant) or any(problem.requirement(n) is not None or n in requirements
                              for n in ("gain_margin", "passive"))
    return plant, [*(PLANT_METRIC_KEYS if loop else ()), *(DUTY_METRIC_KEYS if problem.duty_cycle else ())]


#: How each dynamic metric is combined over plant instances: the worse one.
_WORST = {"closed_loop_bandwidth": min, "resonance_peak_db": max, "phase_margin_deg": min,
          "impedance_peak": max, "gain_margin_db": min, "passivity_index": min}


@dataclass(frozen=True)
class Design:
    """One actuator, every value SI.

    Attributes
    ----------
    spring_rate : float
        ``k_s``, N/m.
    piston_area : float
        ``A``, m².
    supply_pressure : float
        ``P_s``, Pa.
    valve_rated_flow : float
        ``Q_o``, the valve's no-load flow at ``P_s``, m³/s.
    valve_time_constant : float
        ``τ_v``, s.
    kappa : float
        Dimensionless loop gain, eq 12.
    I : float
        Dimensionless integral zero ``K_i/ω_o``, eq 12.
    sensor_resolution : float or None
        Deflection resolution of the spring sensor, m.
    rod_diameter, bulk_modulus, oil_volume, piston_mass, hydraulic_damping,
    valve_natural_frequency, valve_damping, control_rate, control_delay : float or None
        The completed plant's terms (:data:`codesign.spec.PLANT_KEYS`; SI,
        ``valve_natural_frequency`` and ``control_rate`` in rad/s); None when
        the term is left out.
    """

    spring_rate: float
    piston_area: float
    supply_pressure: float
    valve_rated_flow: float
    valve_time_constant: float
    kappa: float
    I: float
    sensor_resolution: float | None = None
    rod_diameter: float | None = None
    bulk_modulus: float | None = None
    oil_volume: float | None = None
    piston_mass: float | None = None
    hydraulic_damping: float | None = None
    valve_natural_frequency: float | None = None
    valve_damping: float | None = None
    control_rate: float | None = None
    control_delay: float | None = None

    @classmethod
    def from_mapping(cls, values: Mapping[str, float]) -> "Design":
        """Build from a mapping with the keys of :data:`codesign.spec.DESIGN_KEYS`."""
        return cls(**{k: float(values[k]) for k in (*DESIGN_KEYS, *PLANT_KEYS) if values.get(k) is not None})

    def to_dict(self) -> dict[str, float]:
        """Design keys to SI values, leaving out ``sensor_resolution`` when unknown."""
        # Not dataclasses.asdict: its deep copy of each float was a tenth of an analysis.
        return {k: v for k in _DESIGN_FIELDS if (v := getattr(self, k)) is not None}


_DESIGN_FIELDS = tuple(f.name for f in fields(Design))


@dataclass(frozen=True)
class Margin:
    """One requirement checked against one design.

    ``margin`` is achieved/required for a floor and required/achieved for a
    ceiling (for decibels, the ratio of the linear magnitudes), so
    ``margin >= 1`` means met.
    """

    required: float
    achieved: float | None
    margin: float | None
    met: bool


@dataclass(frozen=True)
class Analysis:
    """Metrics and requirement margins of one design.

    Attributes
    ----------
    problem : str
        Task name.
    design : Design
    metrics : Mapping[str, float | bool | None]
        Keys :data:`METRIC_KEYS`, SI units, angular frequencies in rad/s.
    requirements : Mapping[str, Margin]
        By requirement name, in task-file order.
    directions : Mapping[str, str]
        For a design of several plant instances (a single-rod cylinder): by
        requirement name, the instance whose margin is the worse (empty otherwise).
    """

    problem: str
    design: Design
    metrics: Mapping[str, float | bool | None]
    requirements: Mapping[str, Margin]
    directions: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def feasible(self) -> bool:
        """True when every requirement is met."""
        return all(m.met for m in self.requirements.values())

    def to_json(self) -> dict:
        """The JSON object of DESIGN.md (non-finite numbers become ``null``)."""
        out = {
            "problem": self.problem,
            "design": {k: _finite(v) for k, v in self.design.to_dict().items()},
            "metrics": {k: _finite(v) for k, v in self.metrics.items()},
            "requirements": {
                name: {k: _finite(v) for k, v in asdict(m).items()} for name, m in self.requirements.items()
            },
        }
        if self.directions:
            out["directions"] = dict(self.directions)
        return out


def _finite(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _response(kappa, I, V, W):
    return plant.response_expressions(kappa, I, V, np.asarray(W, dtype=float))


def evaluate(problem: Problem, design: Design) -> Analysis:
    """Every metric of ``design`` and its margin against each requirement of ``problem``.

    The paper's model (no term of the completed plant, no gain-margin or
    passivity requirement) is analysed exactly by polynomial roots; the
    completed plant on each of its instances (:mod:`codesign.scenarios`),
    each margin the worse over them.
    """
    if scenarios.is_extended(problem, design.to_dict()):
        return _evaluate_full(problem, design)
    return _evaluate_ideal(problem, design)


def _duty(problem: Problem, values: Mapping[str, float], metrics: dict, instance: str = "nominal") -> dict:
    """The duty-cycle metrics of one plant (issue 15, :mod:`codesign.duty`); empty without a cycle.

    A single rod's flow takes the area of each sample's direction; its loop is the instance's."""
    if problem.duty_cycle is None:
        return {}
    from .duty import direction_areas, duty_metrics

    A, A_ret = direction_areas(values, instance)
    return duty_metrics(problem.duty_cycle, {
        "k_s": values["spring_rate"], "A": A, "A_ret": A_ret, "P_s": values["supply_pressure"],
        "Q_o": values["valve_rated_flow"], "kappa": metrics["kappa"], "I": metrics["I"], "V": metrics["V"],
        "omega_o": metrics["omega_o"]})


def _evaluate_ideal(problem: Problem, design: Design) -> Analysis:
    metrics = _ideal_metrics(problem, design)
    metrics.update(_duty(problem, design.to_dict(), metrics))
    margins = {r.name: margin_of(r, metrics[r.metric]) for r in problem.requirements}
    return Analysis(problem.name, design, MappingProxyType(metrics), MappingProxyType(margins))


def _ideal_metrics(problem: Problem, design: Design) -> dict:
    """Every metric of ``design`` in the paper's model, exactly (polynomial roots).

    Parameters
    ----------
    problem : Problem
        Supplies the requirements, the power point's force and the band of
        the impedance requirement.  Without an impedance requirement the
        impedance peak is taken up to ``omega_o`` (the paper's Fig 5 remark).
    design : Design

    Returns
    -------
    dict
        Keys :data:`METRIC_KEYS`.
    """
    power = problem.requirement("power")
    impedance = problem.requirement("impedance")
    static = plant.static_expressions(
        design.spring_rate, design.piston_area, design.supply_pressure, design.valve_rated_flow,
        design.valve_time_constant, power.point_force if power else 0.0,
        design.sensor_resolution if design.sensor_resolution is not None else math.nan,
    )
    omega_o, V = float(static["omega_o"]), float(static["V"])
    kappa, I = design.kappa, design.I

    poles = np.roots(plant.characteristic_polynomial(kappa, I, V))
    N_T, N_Z, D = _magnitude(kappa, I, V)  # plant.magnitude_polynomials' numbers, on bare coefficients

    x_c = _positive_roots(_Coef(plant.crossover_polynomial(kappa, I, V).coef))[0]
    L = _response(kappa, I, V, math.sqrt(x_c))
    phase = 180.0 + math.degrees(math.atan2(float(L["L_im"]), float(L["L_re"])))
    phase_margin = (phase + 180.0) % 360.0 - 180.0

    band = (impedance.band if impedance else omega_o) / omega_o
    metrics = {
        "omega_o": omega_o,
        "kappa": kappa,
        "I": I,
        "V": V,
        "stable": bool(np.all(poles.real < 0.0)),
        "closed_loop_bandwidth": _closed_loop_bandwidth(N_T, D) * omega_o,
        "resonance_peak_db": 10.0 * math.log10(_peak(N_T, D)),
        "phase_margin_deg": phase_margin,
        "impedance_peak": design.spring_rate * math.sqrt(_peak(N_Z, D, band**2)),
        "max_force": float(static["max_force"]),
        "no_load_speed": float(static["no_load_speed"]),
        "speed_at_power_point": float(static["speed_at_power_point"]) if power else None,
        "max_power": float(static["max_power"]),
        "hydraulic_power": float(static["hydraulic_power"]),
        "force_resolution": float(static["force_resolution"]) if design.sensor_resolution is not None else None,
        "spring_travel": float(static["spring_travel"]),
    }
    return metrics


def _instance_metrics(problem: Problem, values: Mapping[str, float], instance: str = "nominal") -> dict:
    """Every metric of one plant instance (physical values of :class:`codesign.scenarios.Instance`)."""
    power = problem.requirement("power")
    impedance = problem.requirement("impedance")
    passive = problem.requirement("passive")
    k_s, A = values["spring_rate"], values["piston_area"]
    delta = values.get("sensor_resolution")
    static = plant.static_expressions(k_s, A, values["supply_pressure"], values["valve_rated_flow"],
                                      values["valve_time_constant"], power.point_force if power else 0.0,
                                      delta if delta is not None else math.nan)
    omega_o, V = float(static["omega_o"]), float(static["V"])
    kappa, I = values["kappa"], values["I"]
    k_h = values.get("oil_stiffness")
    groups = plant.extended_groups(values, omega_o, k_s, k_h)
    if groups or passive is not None:
        band = (impedance.band if impedance else omega_o) / omega_o
        shape = loopshape.loop_shape(kappa, I, V, groups, band, passive.band / omega_o if passive else None)
        dynamic = {"stable": shape.stable, "closed_loop_bandwidth": shape.bandwidth * omega_o,
                   "resonance_peak_db": shape.resonance_peak_db, "phase_margin_deg": shape.phase_margin_deg,
                   "impedance_peak": k_s * shape.impedance_peak}
        gain_margin, passivity = shape.gain_margin_db, shape.passivity_index
    else:
        # The paper's loop (a tolerance scenario): the dynamic figures are the exact polynomial ones
        # (below), so of the loop-shape analysis only its gain margin is wanted, and only that is
        # computed (loopshape.gain_margin_db, the same number; the whole analysis was a quarter of
        # a toleranced task's front).
        dynamic = dict.fromkeys(("stable", "closed_loop_bandwidth", "resonance_peak_db", "phase_margin_deg",
                                 "impedance_peak"))
        gain_margin, passivity = loopshape.gain_margin_db(kappa, I, V), None
    out = {
        "omega_o": omega_o, "kappa": kappa, "I": I, "V": V,
        **dynamic,
        "max_force": float(static["max_force"]),
        "no_load_speed": float(static["no_load_speed"]),
        "speed_at_power_point": float(static["speed_at_power_point"]) if power else None,
        "max_power": float(static["max_power"]),
        "hydraulic_power": float(static["hydraulic_power"]),
        "force_resolution": float(static["force_resolution"]) if delta is not None else None,
        "spring_travel": float(static["spring_travel"]),
        "gain_margin_db": gain_margin,
        "hydraulic_stiffness": float(k_h) if k_h is not None else math.inf,
        "oil_resonance": float(groups["Wh"] * omega_o) if "Wh" in groups else None,
        "passivity_index": passivity,
    }
    if not groups:
        # The paper's loop: the exact polynomial figures, the first wave's numbers.
        ideal = _ideal_metrics(problem, Design.from_mapping(values))
        for key in ("stable", "closed_loop_bandwidth", "resonance_peak_db", "phase_margin_deg", "impedance_peak"):
            out[key] = ideal[key]
    out.update(_duty(problem, values, out, instance))
    return out


def _evaluate_full(problem: Problem, design: Design) -> Analysis:
    insts = scenarios.instances(problem, design.to_dict())
    per = [(inst.name, _instance_metrics(problem, inst.values, inst.name)) for inst in insts]
    metrics = dict(per[0][1])
    for key, worst in _WORST.items():
        vals = [m[key] for _, m in per if m[key] is not None]
        metrics[key] = worst(vals) if vals else None
    metrics["stable"] = all(m["stable"] for _, m in per)
    if problem.duty_cycle is not None:  # issue 15: each direction's loop tracks the cycle; the worse counts
        metrics["duty_tracking_error"] = max(m["duty_tracking_error"] for _, m in per)
    retract = dict(per).get("retract")
    for key in ("max_force", "no_load_speed", "omega_o"):
        metrics[f"{key}_retract"] = retract[key] if retract else None
    margins, directions = {}, {}
    for r in problem.requirements:
        checked = [(margin_of(r, m[r.metric]), name) for name, m in per]
        worst = min(checked, key=lambda c: -math.inf if c[0].margin is None else c[0].margin)
        margins[r.name] = worst[0]
        if len(per) > 1:
            directions[r.name] = worst[1]
    ordered = {k: metrics[k] for k in (*METRIC_KEYS, *PLANT_METRIC_KEYS)}
    ordered.update({k: v for k, v in metrics.items() if k.startswith("duty_")})  # the nominal plant's cycle
    return Analysis(problem.name, design, MappingProxyType(ordered), MappingProxyType(margins),
                    MappingProxyType(directions))


def margin_of(requirement: Requirement, achieved: float | None) -> Margin:
    """The margin of one requirement at an achieved metric value (see :class:`Margin`)."""
    req = requirement.required
    if achieved is None or (isinstance(achieved, float) and math.isnan(achieved)):
        return Margin(req, None, None, False)
    achieved = float(achieved)
    if requirement.metric == "passivity_index":
        # A floor at zero: the margin is one plus the index, so ≥ 1 means passive.
        margin = 1.0 + achieved
    elif requirement.dimension == "decibel":
        margin = 10.0 ** (((achieved - req) if requirement.sense == "min" else (req - achieved)) / 20.0)
    elif requirement.sense == "min":
        margin = achieved / req
    else:
        margin = req / achieved if achieved > 0.0 else math.inf
    return Margin(req, achieved, margin, bool(margin >= 1.0))


def analyze(problem: Problem, design: Design | Mapping[str, float] | None = None) -> Analysis:
    """Analyse a design of ``problem``: its baseline (or fixed design) by default.

    Parameters
    ----------
    problem : Problem
    design : Design or mapping, optional
        Values for the design keys; missing keys take the baseline's.

    Returns
    -------
    Analysis

    Raises
    ------
    SpecError
        No design given and the problem has free parameters the baseline
        does not fix.
    """
    if isinstance(design, Design):
        return evaluate(problem, design)
    if design is not None and all(design.get(p.name) is not None for p in problem.parameters):
        values = dict(design)
    else:
        values = problem.baseline_values()
        values.update(design or {})
    return evaluate(problem, Design.from_mapping(values))


@dataclass(frozen=True)
class FrequencyResponse:
    """Eqs 13 and 14 of one design on a grid of normalised frequencies (the paper's Figs 4–5).

    Attributes
    ----------
    Omega : numpy.ndarray
        Frequency over ``omega_o``.
    T_db, T_deg : numpy.ndarray
        Fixed-load force response ``F_l/F_d``: magnitude (dB) and phase (deg).
    Z_db, Z_deg : numpy.ndarray
        Free-load impedance over the spring rate ``F_l/(k_s x_l)``: magnitude (dB) and phase (deg).
    omega_o : float
        rad/s, to turn ``Omega`` into physical frequency.
    """

    Omega: np.ndarray
    T_db: np.ndarray
    T_deg: np.ndarray
    Z_db: np.ndarray
    Z_deg: np.ndarray
    omega_o: float


def frequency_response(design: Design, Omega: np.ndarray | None = None) -> FrequencyResponse:
    """The force response and impedance of ``design`` in the paper's dimensionless form.

    For a design with the completed plant's terms, the completed loop (extending, for a single rod).
    """
    Omega = np.logspace(-2, 2, 400) if Omega is None else np.asarray(Omega, dtype=float)
    static = plant.static_expressions(design.spring_rate, design.piston_area, design.supply_pressure,
                                      design.valve_rated_flow, design.valve_time_constant, 0.0, 1.0)
    omega_o, V = float(static["omega_o"]), float(static["V"])
    if scenarios.is_extended(None, design.to_dict()):
        # The completed plant, on its first instance (the cap side of a single rod).
        inst = scenarios.instances(None, design.to_dict())[0].values
        groups = plant.extended_groups(inst, omega_o, design.spring_rate, inst.get("oil_stiffness"))
        r = plant.full_response_expressions(design.kappa, design.I, V, groups, Omega)
    else:
        r = _response(design.kappa, design.I, V, Omega)
    T = r["T_re"] + 1j * r["T_im"]
    Z = r["Z_re"] + 1j * r["Z_im"]
    return FrequencyResponse(Omega, 20 * np.log10(np.abs(T)), np.degrees(np.unwrap(np.angle(T))),
                             20 * np.log10(np.abs(Z)), np.degrees(np.unwrap(np.angle(Z))), omega_o)


@dataclass(frozen=True)
class ForceSpeedCurve:
    """Eq 7's square-root force–speed curve of the valve and piston.

    Attributes
    ----------
    force, speed : numpy.ndarray
        N and m/s, from zero force to stall.
    max_power_force, max_power_speed : float
        Where ``F·v`` is largest (``F = 2/3 P_s A``).
    """

    force: np.ndarray
    speed: np.ndarray
    max_power_force: float
    max_power_speed: float


def force_speed_curve(design: Design, n: int = 200) -> ForceSpeedCurve:
    """The steady force–speed envelope of ``design`` (eq 7)."""
    stall = design.supply_pressure * design.piston_area
    v_nl = design.valve_rated_flow / design.piston_area
    force = np.linspace(0.0, stall, n)
    speed = v_nl * np.sqrt(np.clip(1.0 - force / stall, 0.0, None))
    return ForceSpeedCurve(force, speed, 2.0 / 3.0 * stall, v_nl / math.sqrt(3.0))
