"""Task files: YAML in, a frozen, unit-checked :class:`Problem` out.

The structure (which keys exist, which are mappings, which are required) is a
pydantic schema with unknown keys forbidden; each physical value is parsed by
:func:`codesign.units.parse_in_span`: units required (bare numbers only where
the value is dimensionless), the dimension checked, and the value held to its
dimension's span (:data:`codesign.units.SPANS`), so that whatever is accepted
here the model can evaluate.  Files are read by :mod:`codesign.yamlfile`
(regular files only, size, depth and alias limits, YAML 1.2 numbers, duplicated
keys refused).  Every problem found is reported, one ``path: message`` line
each, through :class:`SpecError`; nothing is checked with ``assert``.
"""

from __future__ import annotations

import math
import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, WithJsonSchema
from pydantic_core import PydanticCustomError

from .errors import SpecError, no_value, shown
from .units import DIMENSIONS, SPANS, QuantityError, Span, parse_in_span, unit_of
from .yamlfile import read_yaml

__all__ = [
    "SpecError",
    "Parameter",
    "Requirement",
    "Problem",
    "Tolerance",
    "RobustSettings",
    "REQUIREMENTS",
    "DESIGN_KEYS",
    "LOOP_SHAPE_REQUIREMENTS",
    "PLANT_KEYS",
    "PLANT_DEFAULTS",
    "PARETO_OBJECTIVES",
    "load_problem",
    "parse_problem",
    "read_yaml",
    "task_file_schema",
]


# ---------------------------------------------------------------------------
# What a task file may say.  Requirements: name -> (metric, sense, dimension);
# sense "min" is a floor on the metric (achieved >= required), "max" a ceiling.
# ---------------------------------------------------------------------------

REQUIREMENTS: dict[str, tuple[str, str, str]] = {
    "force": ("max_force", "min", "force"),
    "speed": ("no_load_speed", "min", "speed"),
    "power": ("speed_at_power_point", "min", "speed"),
    "large_force_bandwidth": ("omega_o", "min", "frequency"),
    "force_bandwidth": ("closed_loop_bandwidth", "min", "frequency"),
    "impedance": ("impedance_peak", "max", "stiffness"),
    "force_resolution": ("force_resolution", "max", "force"),
    "spring_travel": ("spring_travel", "max", "length"),
    "phase_margin": ("phase_margin_deg", "min", "angle"),
    "resonance_peak": ("resonance_peak_db", "max", "decibel"),
    "gain_margin": ("gain_margin_db", "min", "decibel"),
    "passive": ("passivity_index", "min", "dimensionless"),
}

#: Defaults applied when the task file leaves these requirements out.
DEFAULT_REQUIREMENTS = {"phase_margin": "45 deg", "resonance_peak": "3 dB"}

#: Constraints on the loop's shape: never weighted by default (DESIGN.md).
LOOP_SHAPE_REQUIREMENTS = ("phase_margin", "resonance_peak", "gain_margin", "passive")

#: Design parameters, in the order results list them, with their dimensions.
DESIGN_KEYS: dict[str, str] = {
    "spring_rate": "stiffness",
    "piston_area": "area",
    "supply_pressure": "pressure",
    "valve_rated_flow": "flow",
    "valve_time_constant": "time",
    "kappa": "dimensionless",
    "I": "dimensionless",
    "sensor_resolution": "length",
}

#: The completed plant's optional design keys (DESIGN.md Part 2), with their dimensions.  A task
#: without any of them is the paper's ideal model.
PLANT_KEYS: dict[str, str] = {
    "rod_diameter": "length",
    "bulk_modulus": "pressure",
    "oil_volume": "volume",
    "piston_mass": "mass",
    "hydraulic_damping": "dimensionless",
    "valve_natural_frequency": "frequency",
    "valve_damping": "dimensionless",
    "control_rate": "frequency",
    "control_delay": "time",
}

#: Damping ratios taken when the stage they damp is given without them.
PLANT_DEFAULTS = {"hydraulic_damping": ("piston_mass", 0.1), "valve_damping": ("valve_natural_frequency", 0.7)}

#: A computation delay longer than this many sample periods is taken as a typing error.
MAX_DELAY_PERIODS = 5.0

PARETO_OBJECTIVES = ("large_force_bandwidth", "impedance", "hydraulic_power", "force_bandwidth", "duty_mean_power")


# ---------------------------------------------------------------------------
# Parsed values keep the text the engineer wrote, for tables and reports.
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Given:
    value: float
    text: str


@dataclass(frozen=True)
class _Range:
    lower: float
    upper: float
    text: str


def _fail(message: str, sub: str = "") -> PydanticCustomError:
    return PydanticCustomError("codesign", "{message}", {"message": message, "sub": sub})


#: Objective weights: only their ratios matter; beyond 1e-3..1e3 the GP's power ``τ**w``
#: is rounded by cvxpy to a zero exponent (1e-6 ended in ZeroDivisionError).
WEIGHT_SPAN = Span(1e-3, 1e3, "from 1e-3 to 1e3")


def _positive(raw: Any, dimension: str, sub: str = "", allow_zero: bool = False, span: Span | None = None) -> _Given:
    # allow_zero is kept for callers; the dimension's span says whether 0 is a value (0 dB is).
    try:
        value = parse_in_span(raw, dimension, span)
    except QuantityError as exc:
        raise _fail(str(exc), sub) from None
    return _Given(value, " ".join(str(raw).split()))


def _described(dimension: str, span: Span | None = None) -> str:
    span = span or SPANS.get(dimension)
    within = f", {span.text}" if span else ""
    if dimension == "dimensionless":
        return f"a number{within}"
    dim = DIMENSIONS[dimension]
    article = "an" if dim.name[0] in "aeiou" else "a"
    return f"{article} {dim.name}: a string with units (e.g. '1 {dim.si}'){within}"


def _quantity(dimension: str, allow_zero: bool = False, span: Span | None = None):
    """A single value within ``span`` (default the dimension's; pass one that starts at 0 for a delay)."""

    def parse(raw: Any) -> _Given:
        return _positive(raw, dimension, allow_zero=allow_zero, span=span)

    value = {"type": "number"} if dimension == "dimensionless" else {"type": "string"}
    schema = value | {"description": _described(dimension, span)}
    return Annotated[_Given, BeforeValidator(parse), WithJsonSchema(schema)]


def _parameter(dimension: str, span: Span | None = None):
    """A design key: a value (fixed) or ``{min, max}`` (chosen), each within ``span`` (default the dimension's)."""

    def parse(raw: Any) -> _Range:
        if isinstance(raw, dict):
            extra = sorted(set(map(str, raw)) - {"min", "max"})
            if extra:
                raise _fail("unknown key (expected min and max)", extra[0])
            for bound in ("min", "max"):
                if bound not in raw:
                    raise _fail("missing (a range needs both min and max)", bound)
            lower = _positive(raw["min"], dimension, "min", span=span)
            upper = _positive(raw["max"], dimension, "max", span=span)
            if lower.value > upper.value:
                raise _fail(f"min ({lower.text}) is greater than max ({upper.text})")
            return _Range(lower.value, upper.value, f"{lower.text} … {upper.text}")
        given = _positive(raw, dimension, span=span)
        return _Range(given.value, given.value, given.text)

    number = {"type": "number"} if dimension == "dimensionless" else {"type": "string"}
    schema = {
        "anyOf": [
            number,
            {
                "type": "object",
                "properties": {"min": number, "max": number},
                "required": ["min", "max"],
                "additionalProperties": False,
            },
        ],
        "description": f"{_described(dimension, span)}; a value (fixed) or {{min, max}} (chosen)",
    }
    return Annotated[_Range, BeforeValidator(parse), WithJsonSchema(schema)]


def _text(longest: int):
    """A one-line string: it is printed in reports and on the terminal as it is."""

    def check(text: str) -> str:
        if any(unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp") for ch in text):
            raise _fail(f"expected one line without control characters, got '{shown(text)}'")
        if len(text) > longest:
            raise _fail(f"expected at most {longest} characters, got {len(text)}")
        return text

    return Annotated[str, AfterValidator(check)]


@dataclass(frozen=True)
class _LazyJsonSchema:
    """``WithJsonSchema`` whose schema is made only when a JSON Schema is asked for (``codesign schema``),
    not at import: a model's JSON Schema costs more than building the model."""

    make: Any

    def __get_pydantic_json_schema__(self, core_schema, handler):
        return self.make()


class _Strict(BaseModel):
    # defer_build: a model's validator is built when it first validates, not at import.  A task is
    # validated through _TaskFile, whose one validator holds the sections; a section's own (only
    # _AtForce's is ever used alone) is then never built.
    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True, defer_build=True)


class _Power(_Strict):
    force: _quantity("force")
    speed: _quantity("speed")


#: Operating forces may start at zero (a nonlinear spring's backdrivable end).
OPERATING_FORCE_SPAN = Span(0.0, 1e9, "from 0 N to 1 GN")


def _force_range():
    """``[F1, F2]``: two forces, the first not above the second (issue 16)."""

    def check(raw):
        if not isinstance(raw, list) or len(raw) != 2:
            raise _fail("expected a list of two forces [F1, F2]")
        lo = _positive(raw[0], "force", "0", span=OPERATING_FORCE_SPAN)
        hi = _positive(raw[1], "force", "1", span=OPERATING_FORCE_SPAN)
        if lo.value > hi.value:
            raise _fail(f"expected F1 ≤ F2, got [{lo.text}, {hi.text}]")
        return (lo, hi)

    return Annotated[tuple, BeforeValidator(check), WithJsonSchema({"type": "array", "items": {"type": "string"},
                                                                    "minItems": 2, "maxItems": 2})]


class _Impedance(_Strict):
    max: _quantity("stiffness")
    up_to: _quantity("frequency")
    force_range: _force_range() | None = None


class _AtForce(_Strict):
    """A frequency floor held at an operating force (or over a range of them) of a nonlinear spring."""

    min: _quantity("frequency")
    at_force: _quantity("force", span=OPERATING_FORCE_SPAN) | None = None
    force_range: _force_range() | None = None


def _floor_at_force():
    """A frequency floor: a value, or ``{min, at_force}`` / ``{min, force_range}`` (one error either way)."""

    def parse(raw):
        if isinstance(raw, dict):
            return _AtForce.model_validate(raw)
        return _positive(raw, "frequency")

    def schema():
        return {"anyOf": [{"type": "string"}, _AtForce.model_json_schema()],
                "description": _described("frequency") + "; or {min, at_force} / {min, force_range}"}

    return Annotated[Any, BeforeValidator(parse), _LazyJsonSchema(schema)]


class _Spring(_Strict):
    """``design.spring`` (issue 16): the spring's force–deflection profile."""

    type: Literal["linear", "dual_rate", "table"] = "linear"
    soft_rate: _parameter("stiffness") | None = None
    stiff_rate: _parameter("stiffness") | None = None
    transition_force: _parameter("force") | None = None
    file: _text(4096) | None = None


class _Passive(_Strict):
    up_to: _quantity("frequency")


class _DutyCycle(_Strict):
    """``requirements.duty_cycle``: the task's own trajectory (codesign.duty reads the file)."""

    file: str
    flow_margin: _quantity("dimensionless") | None = None  # default 1: the valve can pass the flow
    max_mean_power: _quantity("power") | None = None
    tracking_error: _quantity("dimensionless") | None = None
    spring_travel: _quantity("length") | None = None


class _Requirements(_Strict):
    force: _quantity("force") | None = None
    speed: _quantity("speed") | None = None
    power: _Power | None = None
    large_force_bandwidth: _floor_at_force() | None = None
    force_bandwidth: _floor_at_force() | None = None
    impedance: _Impedance | None = None
    force_resolution: _quantity("force") | None = None
    spring_travel: _quantity("length") | None = None
    phase_margin: _quantity("angle") | None = None
    resonance_peak: _quantity("decibel", allow_zero=True) | None = None
    gain_margin: _quantity("decibel", allow_zero=True) | None = None
    passive: _Passive | None = None
    duty_cycle: _DutyCycle | None = None


class _Design(_Strict):
    supply_pressure: _parameter("pressure")
    valve_rated_flow: _parameter("flow")
    valve_bandwidth: _parameter("frequency") | None = None
    valve_time_constant: _parameter("time") | None = None
    valve_rated_current: _quantity("current") | None = None
    sensor_resolution: _parameter("length") | None = None
    spring_rate: _parameter("stiffness") | None = None
    spring: _Spring | None = None
    piston_area: _parameter("area")
    kappa: _parameter("dimensionless")
    I: _parameter("dimensionless")
    rod_diameter: _parameter("length") | None = None
    bulk_modulus: _parameter("pressure") | None = None
    oil_volume: _parameter("volume") | None = None
    piston_mass: _parameter("mass") | None = None
    hydraulic_damping: _parameter("dimensionless") | None = None
    valve_natural_frequency: _parameter("frequency") | None = None
    valve_damping: _parameter("dimensionless") | None = None
    control_rate: _parameter("frequency") | None = None
    control_delay: _parameter("time") | None = None


class _Objective(_Strict):
    weights: dict[str, _quantity("dimensionless", span=WEIGHT_SPAN)]


def _no_bool(what: str):
    """A BeforeValidator refusing a YAML boolean where ``what`` is expected (the schema would read
    ``true`` as 1 and ``false`` as 0)."""
    def check(raw):
        if isinstance(raw, bool):
            raise _fail(f"expected {what}, got '{shown(raw)}'")
        return raw

    return BeforeValidator(check)


class _Pareto(_Strict):
    objectives: list[str] = Field(default_factory=lambda: ["large_force_bandwidth", "impedance"])
    points: Annotated[int, _no_bool("a whole number"), Field(ge=2, le=2000)] = 40


class _Baseline(_Strict):
    spring_rate: _quantity("stiffness") | None = None
    soft_rate: _quantity("stiffness") | None = None
    stiff_rate: _quantity("stiffness") | None = None
    transition_force: _quantity("force") | None = None
    piston_area: _quantity("area") | None = None
    supply_pressure: _quantity("pressure") | None = None
    valve_rated_flow: _quantity("flow") | None = None
    valve_bandwidth: _quantity("frequency") | None = None
    valve_time_constant: _quantity("time") | None = None
    sensor_resolution: _quantity("length") | None = None
    kappa: _quantity("dimensionless") | None = None
    I: _quantity("dimensionless") | None = None
    rod_diameter: _quantity("length") | None = None
    bulk_modulus: _quantity("pressure") | None = None
    oil_volume: _quantity("volume") | None = None
    piston_mass: _quantity("mass") | None = None
    hydraulic_damping: _quantity("dimensionless") | None = None
    valve_natural_frequency: _quantity("frequency") | None = None
    valve_damping: _quantity("dimensionless") | None = None
    control_rate: _quantity("frequency") | None = None
    control_delay: _quantity("time") | None = None


class _Catalog(_Strict):
    springs: _text(4096) | None = None
    max_in_parallel: Annotated[int, _no_bool("a whole number"), Field(ge=1, le=16)] = 1
    valves: _text(4096) | None = None


class _Robust(_Strict):
    method: Literal["worst_case", "yield"] = "worst_case"
    target: Annotated[float, _no_bool("a number")] | None = None
    samples: Annotated[int, _no_bool("a whole number"), Field(ge=100, le=100000)] = 4000
    seed: Annotated[int, _no_bool("a whole number"), Field(ge=0)] = 0


class _TaskFile(_Strict):
    name: _text(200) | None = None
    catalog: _Catalog | None = None
    requirements: _Requirements = Field(default_factory=_Requirements)
    design: _Design
    objective: _Objective | None = None
    pareto: _Pareto = Field(default_factory=_Pareto)
    baseline: _Baseline | None = None
    tolerances: dict[str, Any] | None = None
    robust: _Robust | None = None


_SECTIONS: dict[tuple[str, ...], type[BaseModel]] = {
    (): _TaskFile,
    ("requirements",): _Requirements,
    ("requirements", "power"): _Power,
    ("requirements", "impedance"): _Impedance,
    ("requirements", "passive"): _Passive,
    ("requirements", "duty_cycle"): _DutyCycle,
    ("design",): _Design,
    ("design", "spring"): _Spring,
    ("requirements", "large_force_bandwidth"): _AtForce,
    ("requirements", "force_bandwidth"): _AtForce,
    ("objective",): _Objective,
    ("pareto",): _Pareto,
    ("baseline",): _Baseline,
    ("catalog",): _Catalog,
    ("robust",): _Robust,
}


def task_file_schema() -> dict:
    """The JSON Schema of a task file, for editors that complete and check YAML."""
    schema = _without_null(_TaskFile.model_json_schema())
    schema["title"] = "codesign task file"
    return schema


def _without_null(node):
    """``node`` with every ``null`` branch and ``null`` default taken out: the reader refuses a key
    written without a value (:func:`parse_problem`), so an editor should not offer one."""
    if isinstance(node, list):
        return [_without_null(item) for item in node]
    if not isinstance(node, dict):
        return node
    out = {k: _without_null(v) for k, v in node.items() if not (k == "default" and v is None)}
    branches = [b for b in out.get("anyOf", ()) if b != {"type": "null"}]
    if "anyOf" in out:
        if len(branches) == 1:
            del out["anyOf"]
            out = {**branches[0], **out}
        else:
            out["anyOf"] = branches
    return out


# ---------------------------------------------------------------------------
# The frozen problem the rest of the package reads.
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Parameter:
    """One design parameter: fixed when ``lower == upper``.

    Attributes
    ----------
    name : str
        A key of :data:`DESIGN_KEYS`.
    lower, upper : float
        Bounds in SI units (equal for a fixed value).
    text : str
        The value as written in the task file.
    """

    name: str
    lower: float
    upper: float
    text: str

    @property
    def fixed(self) -> bool:
        """True when the task file gives a single value."""
        return self.lower == self.upper

    @property
    def value(self) -> float:
        """The fixed value (SI); raises for a free parameter."""
        if not self.fixed:
            raise ValueError(f"design.{self.name} is free ({self.text}), it has no single value")
        return self.lower


@dataclass(frozen=True)
class Requirement:
    """One requirement: a bound on one metric.

    Attributes
    ----------
    name : str
        Task-file key (``"impedance"``).
    metric : str
        The metric it bounds (``"impedance_peak"``).
    sense : {"min", "max"}
        ``"min"``: achieved ≥ required (a floor); ``"max"``: achieved ≤ required.
    required : float
        The bound in SI units (rad/s for frequencies, deg, dB).
    dimension : str
        Key of :data:`codesign.units.DIMENSIONS`.
    text : str
        As written, for tables.
    unit : str or None
        The unit the engineer wrote the bound in, for display.
    band : float or None
        ``impedance`` and ``passive``: the upper end of the frequency band, rad/s.
    point_force : float or None
        ``power`` only: the force of the power point, N.
    default : bool
        True for a requirement the file left out and that took its default.
    forces : tuple of float or None
        Operating forces (N) of a nonlinear spring: ``(F1, F2)`` for a
        ``force_range``, ``(F,)`` for ``at_force``; None: at zero force.
    """

    name: str
    metric: str
    sense: str
    required: float
    dimension: str
    text: str
    unit: str | None = None
    band: float | None = None
    point_force: float | None = None
    default: bool = False
    forces: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Tolerance:
    """The manufacturing spread of one design parameter.

    Attributes
    ----------
    name : str
        The design key it applies to (a valve bandwidth's is ``valve_time_constant``).
    relative : bool
        True: ``lower`` and ``upper`` are factors on the design's value; False: SI values.
    lower, upper : float
        The box's edges (factors or SI values), ``lower ≤ upper``.
    text : str
        As written.
    """

    name: str
    relative: bool
    lower: float
    upper: float
    text: str

    def value(self, nominal, c: float):
        """The parameter at box coordinate ``c ∈ [0, 1]`` (0: ``lower``), for a nominal value (float or CasADi)."""
        edge = self.lower + c * (self.upper - self.lower)
        return nominal * edge if self.relative else edge


@dataclass(frozen=True)
class RobustSettings:
    """``robust:``: ``method`` is ``"worst_case"`` or ``"yield"`` (with ``target``, ``samples``, ``seed``)."""

    method: str = "worst_case"
    target: float | None = None
    samples: int = 4000
    seed: int = 0


@dataclass(frozen=True)
class Problem:
    """A task file, parsed and checked.  All values SI.

    Attributes
    ----------
    name : str
        Title of the task.
    source : str
        Path of the file it came from (``"<string>"`` otherwise).
    requirements : tuple of Requirement
        In task-file order, defaults last.
    parameters : tuple of Parameter
        One per design key present, in :data:`DESIGN_KEYS` order.
    weights : tuple of (str, float)
        Objective weights by requirement name.
    pareto_objectives : tuple of str
    pareto_points : int
    baseline : tuple of (str, float) or None
        Values for the design keys the baseline gives.
    valve_rated_current : float or None
        A, for the physical PI gains.
    catalog : dict or None
        ``springs`` and ``valves`` (paths, resolved against the task file's
        folder) and ``max_in_parallel``, when the task chooses real parts.
    duty_cycle : codesign.duty.DutyCycle or None
        The cycle of ``requirements.duty_cycle``, read and checked.
    """

    name: str
    source: str
    requirements: tuple[Requirement, ...]
    parameters: tuple[Parameter, ...]
    weights: tuple[tuple[str, float], ...]
    pareto_objectives: tuple[str, ...]
    pareto_points: int
    baseline: tuple[tuple[str, float], ...] | None = None
    valve_rated_current: float | None = None
    catalog: dict | None = None
    duty_cycle: object | None = None
    tolerances: tuple[Tolerance, ...] = ()
    robust: RobustSettings | None = None
    #: Box coordinates (one ``{name: c}`` per scenario) of the plants every requirement is imposed on;
    #: empty: the nominal plant only.  Set by :mod:`codesign.robust`, never by a task file.
    scenarios: tuple = ()
    spring: dict | None = None

    def requirement(self, name: str) -> Requirement | None:
        """The requirement called ``name``, or ``None``."""
        return next((r for r in self.requirements if r.name == name), None)

    def parameter(self, name: str) -> Parameter | None:
        """The design parameter called ``name``, or ``None``."""
        return next((p for p in self.parameters if p.name == name), None)

    @property
    def free(self) -> tuple[Parameter, ...]:
        """The parameters the optimizer chooses."""
        return tuple(p for p in self.parameters if not p.fixed)

    def baseline_values(self) -> dict[str, float]:
        """Every design value of the baseline: its own, else the fixed design value.

        Raises
        ------
        SpecError
            A parameter is free in the design and the baseline does not give it.
        """
        given = dict(self.baseline or ())
        values, errors = {}, []
        for p in self.parameters:
            if p.name in given:
                values[p.name] = given[p.name]
            elif p.fixed:
                values[p.name] = p.value
            else:
                errors.append(
                    (f"baseline.{p.name}", f"missing (design.{p.name} is a range, so analyze needs a value)")
                )
        if errors:
            raise SpecError(self.source, errors)
        return values


def _pydantic_errors(exc: ValidationError) -> list[tuple[str, str]]:
    out = []
    for err in exc.errors():
        kind = err["type"]
        # A key YAML read as null or a number is no name to give: its parent is named instead.
        parts = err["loc"][:-1] if kind == "invalid_key" else err["loc"]
        loc = [str(part) for part in parts if not isinstance(part, int)]
        # A field typed "X | None" reports under the branch name; drop it.
        loc = [part for part in loc if not part.startswith(("function-", "union["))]
        ctx = err.get("ctx") or {}
        if kind == "codesign":
            if ctx.get("sub"):
                loc.append(ctx["sub"])
            message = ctx["message"]
        elif kind == "extra_forbidden":
            section = _SECTIONS.get(tuple(loc[:-1]))
            keys = ", ".join(section.model_fields) if section else ""
            message = f"unknown key (expected one of: {keys})" if keys else "unknown key"
        elif kind == "missing":
            message = "missing (required)"
        elif kind == "invalid_key":
            message = f"a key written as '{shown(err['input'])}' (expected a name)"
        elif kind in ("model_type", "model_attributes_type", "dict_type"):
            message = f"expected a mapping, got '{shown(err['input'])}'"
        else:
            message = f"{err['msg'][0].lower()}{err['msg'][1:]}, got '{shown(err['input'])}'"
        out.append((".".join(loc), message))
    return out


#: The span of V = 1/(τ_v ω_o) (eq 12) within which the model's metrics are sound: far
#: outside it no actuator is meant (the valve 10⁶ times faster or slower than the
#: large-force bandwidth) and the crossover cubic loses its positive root in floating point.
V_SPAN = Span(1e-6, 1e6, "from 1e-6 to 1e6")


def _valve_ratio(k_s: float, A: float, P_s: float, Q_o: float, tau_v: float) -> float:
    return P_s * A * A / (tau_v * k_s * Q_o)  # 1/(τ_v ω_o), ω_o = k_s Q_o/(P_s A²)


def _check_valve_ratio(parameters: list, baseline, errors: list) -> None:
    """Refuse a design box, or a baseline, whose V lies wholly outside :data:`V_SPAN`."""
    keys = ("spring_rate", "piston_area", "supply_pressure", "valve_rated_flow", "valve_time_constant")
    box = {p.name: (p.lower, p.upper) for p in parameters}
    if not all(k in box for k in keys):
        return  # a missing key is reported on its own
    k, A, P, Q, tau = (box[key] for key in keys)
    lowest = _valve_ratio(k[1], A[0], P[0], Q[1], tau[1])
    highest = _valve_ratio(k[0], A[1], P[1], Q[0], tau[0])
    ratio = "V = 1/(τ_v ω_o), the valve's bandwidth over the large-force bandwidth ω_o = k_s Q_o/(P_s A²),"
    check = (f"expected {V_SPAN.text} (check the units of spring_rate, piston_area, supply_pressure, "
             "valve_rated_flow and the valve's bandwidth)")
    if highest < V_SPAN.lower or lowest > V_SPAN.upper:
        shown_v = f"{lowest:.3g}" if lowest == highest else f"{lowest:.3g} … {highest:.3g}"
        errors.append(("design", f"{ratio} is {shown_v} over the design; {check}"))
        return
    values = {key: lo for key, (lo, hi) in box.items() if lo == hi} | dict(baseline or ())
    if baseline is not None and all(key in values for key in keys):
        v = _valve_ratio(*(values[key] for key in keys))
        if v not in V_SPAN:
            errors.append(("baseline", f"{ratio} is {v:.3g} at the baseline; {check}"))


def _build(task: _TaskFile, source: str, stem: str, base: Path | None = None) -> Problem:
    errors: list[tuple[str, str]] = []
    req_model = task.requirements
    requirements = []
    for name in _Requirements.model_fields:
        if name == "duty_cycle":
            continue  # its requirements come from _duty_cycle, below
        metric, sense, dimension = REQUIREMENTS[name]
        given = getattr(req_model, name)
        default = given is None and name in DEFAULT_REQUIREMENTS
        if given is None and not default:
            continue
        if default:
            given = _positive(DEFAULT_REQUIREMENTS[name], dimension, allow_zero=True)
        if name == "power":
            requirements.append(
                Requirement(name, metric, sense, given.speed.value, dimension,
                            f"{given.force.text} at {given.speed.text}", unit_of(given.speed.text),
                            point_force=given.force.value)
            )
        elif name == "impedance":
            rng = given.force_range
            requirements.append(
                Requirement(name, metric, sense, given.max.value, dimension,
                            f"{given.max.text} up to {given.up_to.text}"
                            + (f" at {rng[0].text}–{rng[1].text}" if rng else ""), unit_of(given.max.text),
                            band=given.up_to.value, forces=(rng[0].value, rng[1].value) if rng else None)
            )
        elif isinstance(given, _AtForce):
            requirements.append(_at_force_requirement(name, metric, sense, dimension, given, errors))
        elif name == "passive":
            requirements.append(
                Requirement(name, metric, sense, 0.0, dimension, f"passive up to {given.up_to.text}",
                            None, band=given.up_to.value)
            )
        else:
            requirements.append(
                Requirement(name, metric, sense, given.value, dimension, given.text,
                            unit_of(given.text), default=default)
            )
    cycle = None
    if req_model.duty_cycle is not None:
        cycle, duty_reqs, duty_errors = _duty_cycle(req_model.duty_cycle, base)
        requirements.extend(duty_reqs)
        errors.extend(duty_errors)
    # Written requirements first, in file order; defaults after them.
    requirements.sort(key=lambda r: r.default)

    design = task.design
    spring = _spring_section(design, base, errors)
    if (design.valve_bandwidth is None) == (design.valve_time_constant is None):
        errors.append(("design.valve_bandwidth", "give exactly one of valve_bandwidth and valve_time_constant"))
    parameters = []
    for name, dimension in DESIGN_KEYS.items():
        if name == "valve_time_constant" and design.valve_bandwidth is not None:
            bw = design.valve_bandwidth
            # tau_v = 1/omega: the bounds swap.
            parameters.append(Parameter(name, 1.0 / bw.upper, 1.0 / bw.lower, bw.text))
            continue
        given = getattr(design, name)
        if name == "spring_rate" and spring is not None and spring["parameter"] is not None:
            parameters.append(spring["parameter"])
        elif given is not None:
            parameters.append(Parameter(name, given.lower, given.upper, given.text))
    parameters += _plant_parameters(design, errors)
    if req_model.force_resolution is not None and design.sensor_resolution is None:
        errors.append(("design.sensor_resolution", "missing (requirements.force_resolution needs it)"))

    present = {r.name for r in requirements}
    if task.objective is not None:
        for name in task.objective.weights:
            if name not in present:
                known = ", ".join(r.name for r in requirements)
                errors.append((f"objective.weights.{name}", f"not a requirement of this task (expected one of: {known})"))
        weights = tuple((name, given.value) for name, given in task.objective.weights.items())
    else:
        # Every requirement the file states but the loop-shape constraints, which would trade
        # bandwidth for a phase margin nobody asked for; a task that states nothing else
        # balances its loop-shape margins (never passivity, a constraint only).
        weights = tuple((r.name, 1.0) for r in requirements
                        if not r.default and r.name not in LOOP_SHAPE_REQUIREMENTS) or tuple(
            (r.name, 1.0) for r in requirements if r.name != "passive")
    if task.objective is not None and not task.objective.weights:
        errors.append(("objective.weights", "expected at least one weighted requirement"))

    objectives = tuple(task.pareto.objectives)
    for obj in objectives:
        if obj not in PARETO_OBJECTIVES:
            errors.append(("pareto.objectives", f"unknown objective '{obj}' (expected some of: {', '.join(PARETO_OBJECTIVES)})"))
    if "duty_mean_power" in objectives and req_model.duty_cycle is None:
        errors.append(("pareto.objectives", "duty_mean_power needs requirements.duty_cycle"))
    if not 2 <= len(objectives) <= 3 or len(set(objectives)) != len(objectives):
        errors.append(("pareto.objectives", f"expected two or three different objectives, got {list(objectives)}"))

    baseline = None
    if task.baseline is not None:
        values = {}
        for name in _Baseline.model_fields:
            given = getattr(task.baseline, name)
            if given is None:
                continue
            if name == "valve_bandwidth":
                values["valve_time_constant"] = 1.0 / given.value
            else:
                values[name] = given.value
        if "sensor_resolution" in values and design.sensor_resolution is None:
            errors.append(("baseline.sensor_resolution", "design.sensor_resolution is not given"))
        if task.baseline.valve_bandwidth is not None and task.baseline.valve_time_constant is not None:
            errors.append(("baseline.valve_bandwidth", "give at most one of valve_bandwidth and valve_time_constant"))
        given_keys = {p.name for p in parameters}
        for name in PLANT_KEYS:
            if name in values and name not in given_keys:
                errors.append((f"baseline.{name}", f"design.{name} is not given"))
        if "rod_diameter" in values and math.pi * values["rod_diameter"] ** 2 / 4.0 >= values.get(
                "piston_area", design.piston_area.lower):
            errors.append(("baseline.rod_diameter", "expected a rod thinner than the bore (π d²/4 below piston_area)"))
        spring_base = {k: values.pop(k) for k in ("soft_rate", "stiff_rate", "transition_force") if k in values}
        if spring_base and (spring is None or spring["type"] != "dual_rate"):
            errors.append((f"baseline.{next(iter(spring_base))}", "design.spring is not a dual_rate profile"))
        elif spring_base:
            spring["baseline"] = spring_base
        baseline = tuple((k, values[k]) for k in (*DESIGN_KEYS, *PLANT_KEYS) if k in values)

    _check_valve_ratio(parameters, baseline, errors)

    catalog = None
    if task.catalog is not None:
        catalog = {"max_in_parallel": task.catalog.max_in_parallel}
        for key in ("springs", "valves"):
            given = getattr(task.catalog, key)
            if given is None:
                continue
            path = Path(given) if Path(given).is_absolute() else (base or Path(".")) / given
            if not path.is_file():
                errors.append((f"catalog.{key}", f"no such file '{given}' (paths are relative to the task file)"))
            catalog[key] = str(path)
        if not task.catalog.springs and not task.catalog.valves:
            errors.append(("catalog", "expected springs, valves or both"))
    tolerances = _tolerances(task.tolerances, parameters, errors)
    robust = None
    if task.robust is not None:
        r = task.robust
        if r.method == "yield" and (r.target is None or not 0.0 < r.target < 1.0):
            errors.append(("robust.target", f"expected a yield target strictly between 0 and 1, got {r.target}"))
        if r.method == "worst_case" and r.target is not None:
            errors.append(("robust.target", "only the yield method takes a target"))
        robust = RobustSettings(r.method, r.target, r.samples, r.seed)
        if not tolerances:
            errors.append(("robust", "needs tolerances: (nothing to be robust to)"))
    elif tolerances:
        robust = RobustSettings()
    if errors:
        raise SpecError(source, errors)
    return Problem(
        name=task.name or stem,
        source=source,
        requirements=tuple(requirements),
        parameters=tuple(parameters),
        weights=weights,
        pareto_objectives=objectives,
        pareto_points=task.pareto.points,
        baseline=baseline,
        valve_rated_current=design.valve_rated_current.value if design.valve_rated_current else None,
        catalog=catalog,
        duty_cycle=cycle,
        tolerances=tolerances,
        robust=robust,
        spring={k: v for k, v in spring.items() if k != "parameter"} if spring is not None else None,
    )


#: Parameters set in software: exact, never toleranced.
_EXACT = ("kappa", "I")
_TOL_SPAN = Span(0.0, 10.0, "from 0 to 1000 %")


def _tolerances(given: dict | None, parameters, errors) -> tuple[Tolerance, ...]:
    """``tolerances:`` as :class:`Tolerance` records (a valve bandwidth's turned into its time constant's)."""
    if not given:
        return ()
    present = {p.name: p for p in parameters}
    dims = {**DESIGN_KEYS, **PLANT_KEYS, "valve_bandwidth": "frequency"}
    out = []
    for raw_name, raw in given.items():
        name = str(raw_name)
        field = f"tolerances.{name}"
        key = "valve_time_constant" if name == "valve_bandwidth" else name
        if name in _EXACT:
            errors.append((field, "the controller's gains are set in software and exact (no tolerance)"))
            continue
        if key not in present or name not in dims:
            known = ", ".join(p.name for p in parameters if p.name not in _EXACT)
            errors.append((field, f"not a parameter of this task (expected one of: {known}, valve_bandwidth)"))
            continue
        try:
            if isinstance(raw, dict) and set(map(str, raw)) <= {"min", "max"} and raw:
                if set(raw) != {"min", "max"}:
                    raise QuantityError("an absolute tolerance needs both min and max")
                lo, hi = (parse_in_span(raw[k], dims[name]) for k in ("min", "max"))
                if lo > hi:
                    raise QuantityError("min is greater than max")
                if name == "valve_bandwidth":
                    lo, hi = 1.0 / hi, 1.0 / lo
                text = f"{raw['min']} … {raw['max']}"
                out.append(Tolerance(key, False, lo, hi, f"(valve_bandwidth {text})" if key != name else text))
                continue
            if isinstance(raw, dict):
                extra = sorted(set(map(str, raw)) - {"minus", "plus"})
                if extra or set(raw) != {"minus", "plus"}:
                    raise QuantityError("expected a relative tolerance ('10 %'), {minus, plus} or {min, max}")
                minus, plus = (parse_in_span(raw[k], "dimensionless", _TOL_SPAN) for k in ("minus", "plus"))
                text = f"−{raw['minus']} / +{raw['plus']}"
            else:
                minus = plus = parse_in_span(raw, "dimensionless", _TOL_SPAN)
                text = f"±{raw}"
        except QuantityError as exc:
            errors.append((field, str(exc)))
            continue
        if minus >= 1.0:
            errors.append((field, f"expected a minus below 100 % (a value cannot reach zero), got {100.0 * minus:.4g} %"))
            continue
        lo, hi = 1.0 - minus, 1.0 + plus
        if name == "valve_bandwidth":
            lo, hi = 1.0 / hi, 1.0 / lo
            text = f"(valve_bandwidth {text})"
        out.append(Tolerance(key, True, lo, hi, text))
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        errors.append(("tolerances", "valve_bandwidth and valve_time_constant are the same tolerance: give one"))
    return tuple(out)


def _at_force_requirement(name, metric, sense, dimension, given, errors) -> Requirement:
    """A frequency floor ``{min, at_force}`` or ``{min, force_range}``."""
    if (given.at_force is None) == (given.force_range is None):
        errors.append((f"requirements.{name}", "give exactly one of at_force and force_range with min"))
    if given.at_force is not None:
        forces, where = (given.at_force.value,), f" at {given.at_force.text}"
    elif given.force_range is not None:
        rng = given.force_range
        forces, where = (rng[0].value, rng[1].value), f" at {rng[0].text}–{rng[1].text}"
    else:
        forces, where = None, ""
    return Requirement(name, metric, sense, given.min.value, dimension, given.min.text + where,
                       unit_of(given.min.text), forces=forces)


def _spring_section(design, base, errors) -> dict | None:
    """``design.spring`` checked: the profile's parameters, and the derived ``spring_rate`` (= k(0))."""
    spring = design.spring
    if spring is None:
        if design.spring_rate is None:
            errors.append(("design.spring_rate", "missing (give spring_rate, or spring: {type: ...})"))
        return None
    if spring.type == "linear":
        if design.spring_rate is None:
            errors.append(("design.spring_rate", "missing (a linear spring's rate is design.spring_rate)"))
        return None
    if design.spring_rate is not None:
        errors.append(("design.spring", f"give spring_rate or a {spring.type} spring, not both (the profile "
                       "sets the rate)"))
        return None
    out = {"type": spring.type, "parameter": None}
    needed = {"linear": (), "dual_rate": ("soft_rate", "stiff_rate", "transition_force"), "table": ("file",)}
    for key in ("soft_rate", "stiff_rate", "transition_force", "file"):
        present = getattr(spring, key) is not None
        if key in needed[spring.type] and not present:
            errors.append((f"design.spring.{key}", f"missing (a {spring.type} spring needs it)"))
        elif present and key not in needed[spring.type]:
            errors.append((f"design.spring.{key}", f"not a key of a {spring.type} spring"))
    if spring.type == "table" and spring.file is not None:
        from . import springs

        path = Path(spring.file) if Path(spring.file).is_absolute() else (base or Path(".")) / spring.file
        try:
            out["forces"], out["deflections"] = springs.read_table(path)
        except SpecError as exc:
            # The reader names no field for an unreadable file: it is this key's file.
            errors.extend((f or "design.spring.file", m if f else f"{m} ('{spring.file}', paths are relative to the "
                           "task file)") for f, m in getattr(exc, "errors", [("", str(exc))]))
            return None
        k0 = springs.Profile("table", forces=out["forces"], deflections=out["deflections"]).rate_at_zero
        out["parameter"] = Parameter("spring_rate", k0, k0, f"{k0:.6g} N/m (k(0) of {spring.file})")
        return out
    if spring.type == "dual_rate" and all(getattr(spring, k) is not None for k in needed["dual_rate"]):
        soft, stiff = spring.soft_rate, spring.stiff_rate
        if stiff.upper < soft.lower:  # overlapping ranges: the solve imposes stiff ≥ soft (springs_solve)
            errors.append(("design.spring.stiff_rate", f"expected a stiff stage at least as stiff as the soft "
                           f"stage (soft_rate '{soft.text}'), got '{stiff.text}'"))
        for key in needed["dual_rate"]:
            r = getattr(spring, key)
            out[key] = (r.lower, r.upper, r.text)
        lo, hi = soft.lower * stiff.lower / (soft.lower + stiff.lower), soft.upper * stiff.upper / (soft.upper + stiff.upper)
        out["parameter"] = Parameter("spring_rate", lo, hi, "k(0) of design.spring")
    return out


def _plant_parameters(design: _Design, errors: list[tuple[str, str]]) -> list[Parameter]:
    """The completed plant's parameters (with their default damping ratios), and its consistency checks."""
    out = []
    for name in PLANT_KEYS:
        given = getattr(design, name)
        if given is not None:
            out.append(Parameter(name, given.lower, given.upper, given.text))
        elif name in PLANT_DEFAULTS and getattr(design, PLANT_DEFAULTS[name][0]) is not None:
            value = PLANT_DEFAULTS[name][1]
            out.append(Parameter(name, value, value, f"{value} (default)"))
    rod, area = design.rod_diameter, design.piston_area
    if rod is not None and math.pi * rod.upper**2 / 4.0 >= area.lower:
        errors.append(("design.rod_diameter", f"expected a rod thinner than the bore: its section "
                       f"π d²/4 must stay below piston_area ({area.text}), got '{rod.text}'"))
    if (design.bulk_modulus is None) != (design.oil_volume is None):
        errors.append(("design.bulk_modulus" if design.bulk_modulus is None else "design.oil_volume",
                       "missing (bulk_modulus and oil_volume give the oil column's stiffness together)"))
    if design.piston_mass is not None and design.bulk_modulus is None:
        errors.append(("design.piston_mass", "needs bulk_modulus and oil_volume (on incompressible oil the "
                       "piston's mass does not enter the force loop)"))
    if design.hydraulic_damping is not None and design.piston_mass is None:
        errors.append(("design.hydraulic_damping", "needs piston_mass (it damps the piston on the oil column)"))
    if design.valve_damping is not None and design.valve_natural_frequency is None:
        errors.append(("design.valve_damping", "needs valve_natural_frequency (it damps the valve's second-order stage)"))
    for name in ("hydraulic_damping", "valve_damping"):
        given = getattr(design, name)
        if given is not None and given.upper > 10.0:
            errors.append((f"design.{name}", f"expected a damping ratio (at most 10), got '{given.text}'"))
    delay, rate = design.control_delay, design.control_rate
    if delay is not None and rate is not None:
        period = 2.0 * math.pi / rate.upper  # the shortest sample period
        if delay.upper > MAX_DELAY_PERIODS * period:
            errors.append(("design.control_delay", f"expected at most {MAX_DELAY_PERIODS:g} sample periods of "
                           f"control_rate ({rate.text}), got '{delay.text}'"))
    return out


def _duty_cycle(given: _DutyCycle, base: Path | None):
    """The cycle of ``requirements.duty_cycle`` and its requirements (flow margin ≥ 1 always)."""
    from .duty import DUTY_REQUIREMENTS, CycleError, read_cycle

    path = Path(given.file) if Path(given.file).is_absolute() else (base or Path(".")) / given.file
    cycle, errors = None, []
    try:
        cycle = read_cycle(path, shown=given.file)
    except CycleError as exc:
        errors = [("requirements.duty_cycle.file", line) for line in str(exc).splitlines()]
    bounds = {"duty_flow": given.flow_margin or _Given(1.0, "1"), "duty_power": given.max_mean_power,
              "duty_tracking": given.tracking_error, "duty_travel": given.spring_travel}
    reqs = []
    for name, (metric, sense, dimension, _) in DUTY_REQUIREMENTS.items():
        bound = bounds[name]
        if bound is not None:
            reqs.append(Requirement(name, metric, sense, bound.value, dimension, bound.text, unit_of(bound.text)))
    return cycle, reqs, errors


def parse_problem(data: Any, source: str = "<string>", stem: str = "problem", base: Path | None = None) -> Problem:
    """Check an already-loaded task mapping and build the :class:`Problem`.

    Parameters
    ----------
    data : Any
        What ``yaml.safe_load`` gave.
    source : str
        Name used at the start of every error line.
    stem : str
        Default name of the task.
    base : Path, optional
        The folder catalog paths are relative to (the task file's).

    Raises
    ------
    SpecError
        With one entry per problem found.
    """
    if data is None:
        raise SpecError(source, [("", "the file is empty (expected a mapping with requirements and design)")])
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise SpecError(source, [("", f"expected a mapping at the top level, got a {kind}")])
    # A key written with nothing after its colon would read as absent: a requirement or a design
    # value the user meant to give, dropped without a word.  Each one is said instead, beside every
    # other error of the file (read as if those lines were not there).
    empty, data = _without_empty(data)
    try:
        task, errors = _TaskFile.model_validate(data), []
    except ValidationError as exc:
        task, errors = None, _pydantic_errors(exc)
    if not empty:
        if errors:
            raise SpecError(source, errors)
        return _build(task, source, stem, base)
    if task is not None:
        try:
            _build(task, source, stem, base)
        except SpecError as exc:
            errors = list(exc.errors)

    def under(where, w):
        w = _unindexed(w)
        return where == w or where.startswith(w + ".")

    # An error the file has without an emptied key, at that key (a range's other end, a value another
    # requirement needs, one of two alternatives), says it cannot simply be left out.
    needed = {w for w, _ in empty if any(under(where, w) for where, _ in errors)}
    errors = [(where, message) for where, message in errors if not any(under(where, w) for w, _ in empty)]
    raise SpecError(source, [(w, no_value(optional and w not in needed)) for w, optional in empty] + errors)


def _unindexed(path: str) -> str:
    """A dotted path as the schema's errors name it: list indices left out."""
    return re.sub(r"\[\d+\]", "", path)


def _without_empty(data, where: tuple = ()):
    """``(empty, reduced)``: the entries of ``data`` whose value is YAML null (``key:`` alone, ``~``,
    ``null``) as ``(dotted path, optional)`` in file order, and ``data`` without them.

    A key its section does not know is kept (the schema then names it an unknown key, what it is
    first); an empty list item stays in place (its list's errors are the item's).  ``optional``:
    the key may be left out (its section's field has a default).
    """
    empty: list[tuple[str, bool]] = []
    if isinstance(data, list):
        out = []
        for i, value in enumerate(data):
            if value is None:
                empty.append((_dotted((*where, i)), False))
            else:
                more, value = _without_empty(value, (*where, i))
                empty += more
            out.append(value)
        return empty, out
    if not isinstance(data, dict):
        return empty, data
    section = _SECTIONS.get(where)
    out = {}
    for key, value in data.items():
        if value is None and isinstance(key, str) and (section is None or key in section.model_fields):
            empty.append((_dotted((*where, key)), section is None or not section.model_fields[key].is_required()))
            continue
        more, value = _without_empty(value, (*where, key))
        empty += more
        out[key] = value
    return empty, out


def _dotted(where: tuple) -> str:
    """``("a", "b", 1, "c")`` as ``a.b[1].c``."""
    out = ""
    for part in where:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def load_problem(path: str | Path) -> Problem:
    """Read and check a task file.

    Parameters
    ----------
    path : str or Path
        A YAML task file (see DESIGN.md for its format).

    Returns
    -------
    Problem
        Frozen; every value in SI units.

    Raises
    ------
    SpecError
        The file is missing, unreadable, not YAML, or not a valid task.
    """
    path = Path(path)
    return parse_problem(read_yaml(path), str(path), path.stem, path.parent)
