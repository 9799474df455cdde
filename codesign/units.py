"""Physical quantities of the task file: parsing, dimension checks and display.

Every physical value in a task file is a string with units (``"20 MPa"``,
``"9.7 L/min"``); a bare number is accepted only for a dimensionless value (κ, I,
weights).  This module turns such a value into an SI float after checking its
dimension and its span (:data:`SPANS`), and formats SI floats back in the unit
the engineer wrote.  Nothing is evaluated: the number is read by ``float`` from a
bounded decimal, the unit is a product of names pint looks up.

Two conventions need care because pint, like SI, treats the radian as
dimensionless:

* frequencies are returned as *angular* frequencies (rad/s).  A unit that
  carries an angle (``rad/s``, ``rpm``, ``deg/s``) is already angular; one that
  does not (``Hz``, ``kHz``, ``1/s``) counts cycles and is
  multiplied by 2π.  pint alone would turn ``20 Hz`` into ``20 rad/s``.
* decibels are parsed here, not by pint, whose logarithmic units do not mix
  with plain arithmetic.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

from . import units_memo
from .errors import shown

__all__ = [
    "Dimension",
    "DIMENSIONS",
    "QuantityError",
    "Span",
    "SPANS",
    "MAX_TEXT",
    "parse_quantity",
    "parse_in_span",
    "format_quantity",
    "unit_of",
]


@dataclass(frozen=True)
class Dimension:
    """A kind of physical quantity accepted in a task file.

    Attributes
    ----------
    name : str
        Plain word used in error messages (``"stiffness"``).
    si : str
        The SI unit values are returned in (``"N/m"``), also shown in errors.
    pint_dim : str or None
        A unit whose dimensionality a parsed value must share; ``None`` for the
        special kinds (decibel, dimensionless).
    """

    name: str
    si: str
    pint_dim: str | None


DIMENSIONS: dict[str, Dimension] = {
    d.name: d
    for d in (
        Dimension("force", "N", "N"),
        Dimension("speed", "m/s", "m/s"),
        Dimension("length", "m", "m"),
        Dimension("area", "m^2", "m^2"),
        Dimension("stiffness", "N/m", "N/m"),
        Dimension("pressure", "Pa", "Pa"),
        Dimension("flow", "m^3/s", "m^3/s"),
        Dimension("frequency", "Hz", "Hz"),
        Dimension("time", "s", "s"),
        Dimension("angle", "deg", "rad"),
        Dimension("current", "A", "A"),
        Dimension("power", "W", "W"),
        Dimension("mass", "kg", "kg"),
        Dimension("volume", "m^3", "m^3"),
        Dimension("decibel", "dB", None),
        Dimension("dimensionless", "1", None),
    )
}


class QuantityError(ValueError):
    """A value that is not a quantity of the expected dimension."""


@lru_cache(maxsize=1)
def _registry():
    # Imported lazily: building pint's registry costs about half a second,
    # which commands that never see a unit string should not pay.
    import sys

    hide = "dask" not in sys.modules
    if hide:
        # pint.compat imports dask.base whenever dask is installed (0.1–0.2 s per command); codesign
        # never hands pint a dask array, so pint is shown no dask (it then sets HAS_DASK = False).
        sys.modules["dask"] = None
    try:
        import pint
    finally:
        if hide and sys.modules.get("dask", 0) is None:
            del sys.modules["dask"]

    try:
        # pint's own cache of the parsed definitions, in the user's cache folder (platformdirs'
        # user_cache_dir, e.g. ~/.cache/pint; never the project's): 0.04 s instead of 0.35 s.
        # pint skips a folder it cannot write; a cache it cannot read back (a truncated or
        # foreign file raises ValueError, EOFError, pickle's errors...) must not stop a
        # command either, so any failure falls back to parsing the definitions.
        return pint.UnitRegistry(cache_folder=":auto:")
    except Exception:  # noqa: BLE001 - see above: the cache is an optimisation only
        return pint.UnitRegistry()


#: Longest quantity text read, in characters: "9.7 L/min" needs 9.
MAX_TEXT = 64

# A number: at most 30 digits before and after the point and a 3-digit exponent,
# read by float() only, never evaluated.  The unit is a product of unit names
# with small integer powers, looked up by pint, never evaluated either: pint's
# Quantity("10**10**10 N") would compute the power.
_NUMBER_TEXT = r"[-+]?(?:\d{1,30}(?:\.\d{0,30})?|\.\d{1,30})(?:[eE][-+]?\d{1,3})?"
_SPLIT = re.compile(rf"({_NUMBER_TEXT})\s*(.*)")
_NAME = r"[A-Za-zµμΩ°%²³]{1,24}"
_FACTOR = rf"{_NAME}(?:(?:\^|\*\*)[-+]?\d{{1,2}})?"
_UNIT = re.compile(rf"(?:1/)?{_FACTOR}(?:[*/·⋅ ]{_FACTOR})*")


@dataclass(frozen=True)
class Span:
    """The values of one dimension a task file may give: wide for real actuators, finite for the numerics.

    Attributes
    ----------
    lower, upper : float
        SI bounds (rad/s for frequencies, degrees, dB).
    text : str
        The bounds as people read them, for error messages and the schema.
    open : bool
        True when the bounds themselves are excluded (angles).
    """

    lower: float
    upper: float
    text: str
    open: bool = False

    def __contains__(self, value: float) -> bool:
        if self.open:
            return self.lower < value < self.upper
        return self.lower <= value <= self.upper


_TWO_PI = 2.0 * math.pi

#: The span of each dimension.  Every value outside it is refused: it is no real
#: actuator's, and values like 1e-300 or 1e300 overflow the model's arithmetic.
SPANS: dict[str, Span] = {
    "force": Span(1e-6, 1e9, "from 1 uN to 1 GN"),
    "speed": Span(1e-6, 1e3, "from 1 um/s to 1 km/s"),
    "length": Span(1e-9, 1e2, "from 1 nm to 100 m"),
    "area": Span(1e-10, 10.0, "from 1e-10 m^2 (100 um^2) to 10 m^2"),
    "stiffness": Span(1.0, 1e12, "from 1 N/m to 1e12 N/m"),
    "pressure": Span(1e2, 1e10, "from 100 Pa to 10 GPa"),  # 10 GPa: room for an oil's bulk modulus (~1.5 GPa)
    "flow": Span(1e-12, 1.0, "from 1e-12 m^3/s (6e-8 L/min) to 1 m^3/s"),
    "frequency": Span(_TWO_PI * 1e-4, _TWO_PI * 1e6, "from 0.0001 Hz to 1 MHz"),
    "time": Span(1e-9, 1e4, "from 1 ns to 10000 s"),
    "current": Span(1e-9, 1e3, "from 1 nA to 1 kA"),
    "power": Span(1e-6, 1e9, "from 1 uW to 1 GW"),
    "mass": Span(1e-9, 1e6, "from 1 ug to 1000 t"),
    "angle": Span(0.0, 180.0, "above 0 deg and below 180 deg", open=True),
    "decibel": Span(0.0, 100.0, "from 0 dB to 100 dB"),
    "dimensionless": Span(1e-6, 1e6, "from 1e-6 to 1e6"),
}


def _a(word: str) -> str:
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def _expected(dim: Dimension, raw: object) -> QuantityError:
    if dim.name == "dimensionless":
        return QuantityError(f"expected a dimensionless number, got '{shown(raw)}'")
    return QuantityError(f"expected {_a(dim.name)} ({dim.si}), got '{shown(raw)}'")


def _needs_unit(dim: Dimension, raw: object) -> QuantityError:
    text = shown(raw)
    why = " (Hz and rad/s differ by 2 pi)" if dim.name == "frequency" else ""
    # The example in the unit such values are usually written in (a supply pressure of 20 is 20 MPa,
    # not the SI 20 Pa), the one the reports show.
    unit = _DEFAULT_DISPLAY.get(dim.name, dim.si)
    return QuantityError(f"expected {_a(dim.name)} with units, e.g. '{text} {unit}'{why}, got '{text}'")


def _angular(quantity) -> bool:
    return "radian" in dict(quantity.to_base_units()._units)


def _split(raw: str, dim: Dimension) -> tuple[float, str]:
    """The number and the unit text of a quantity string, without evaluating either."""
    text = " ".join(raw.split())
    if len(text) > MAX_TEXT:
        raise QuantityError(f"expected {_a(dim.name)} of at most {MAX_TEXT} characters, got '{shown(raw)}'")
    match = _SPLIT.fullmatch(text)
    if not match:
        raise _expected(dim, raw)
    # Spaces around operators carry no meaning; a space between names is a product.
    unit = re.sub(r"\s*([*/·⋅^])\s*", r"\1", match.group(2))
    if unit and not _UNIT.fullmatch(unit):
        raise _expected(dim, raw)
    return float(match.group(1)), unit


def parse_quantity(raw: object, dimension: str) -> float:
    """Parse one task-file value into an SI float.

    Parameters
    ----------
    raw : float, int or str
        A string with units (``"20 MPa"``, ``"9.7 L/min"``): a decimal number
        (at most 30 digits each side of the point, an exponent of at most 3
        digits) and a unit pint knows, of at most :data:`MAX_TEXT` characters
        in all.  A bare number (or a string holding only one) only for a
        dimensionless value.
    dimension : str
        A key of :data:`DIMENSIONS`.

    Returns
    -------
    float
        The value in SI base units; frequencies in rad/s, angles in degrees,
        decibels in dB.  Possibly infinite (``1e999 N``): the span is checked
        by :func:`parse_in_span`.

    Raises
    ------
    QuantityError
        The value is not a number or string, does not parse, has no unit
        where one is needed, or has the wrong dimension.
    """
    dim = DIMENSIONS[dimension]
    if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
        raise _expected(dim, raw)
    if isinstance(raw, int):
        # Whole numbers beyond any float: float() would raise OverflowError.
        number, unit = (float(raw) if abs(raw) < 1e308 else (math.inf if raw > 0 else -math.inf)), ""
    elif isinstance(raw, float):
        number, unit = raw, ""
    else:
        number, unit = _split(raw, dim)
    if not unit:
        if dim.name != "dimensionless":
            raise _needs_unit(dim, raw)
        return number
    if dim.name == "decibel":
        if unit != "dB":
            raise _expected(dim, raw)
        return number
    key = f"{dim.name}|{unit}"
    kept = units_memo.get(key)
    if kept is not None:  # pint's answer for this unit, from an earlier run: pint not imported
        factor, angular = kept
        value = number * factor
    else:
        value, angular = _ask_pint(number, unit, dim, raw, key)
    if dim.name == "frequency":
        return value if angular else 2.0 * math.pi * value
    return value


def _ask_pint(number: float, unit: str, dim: Dimension, raw: object, key: str) -> tuple[float, bool]:
    """pint's value of ``number unit`` in the dimension's SI unit (a frequency per second, and whether the
    unit is angular); kept in :mod:`codesign.units_memo` when it is ``number`` times a factor."""
    ureg = _registry()
    try:
        units = ureg.parse_units(unit)
        quantity = ureg.Quantity(number, units)
    except Exception as exc:  # pint raises many kinds for unknown units
        raise _expected(dim, raw) from exc
    try:
        angular = dim.name in ("dimensionless", "angle", "frequency") and _angular(quantity)
        if dim.name == "dimensionless":
            if not quantity.dimensionless or angular:
                raise _expected(dim, raw)
            target = ""
        elif dim.name == "angle":
            if not quantity.dimensionless or not angular:
                raise _expected(dim, raw)
            target = "deg"
        elif quantity.dimensionality != ureg.Quantity(1, dim.pint_dim).dimensionality:
            raise _expected(dim, raw)
        else:
            target = "1/s" if dim.name == "frequency" else dim.pint_dim
        value = float(quantity.to(target).magnitude)
    except QuantityError:
        raise
    except Exception as exc:  # logarithmic or offset units pint will not convert
        raise _expected(dim, raw) from exc
    _keep(key, ureg, units, target, number, value, angular)
    return value, angular


def _keep(key, ureg, units, target, number, value, angular) -> None:
    """Keep pint's factor from ``units`` to ``target`` if pint's conversion is that one multiplication."""
    try:
        factor = float(ureg.Quantity(1.0, units).to(target).magnitude)
        zero = float(ureg.Quantity(0.0, units).to(target).magnitude)
    except Exception:  # noqa: BLE001 - not kept: the next run asks pint again
        return
    if zero == 0.0 and number * factor == value and math.isfinite(factor) and factor != 0.0:
        units_memo.put(key, factor, angular)


def parse_in_span(raw: object, dimension: str, span: Span | None = None) -> float:
    """:func:`parse_quantity`, then the value checked finite and within its span.

    Parameters
    ----------
    raw : float, int or str
    dimension : str
        A key of :data:`DIMENSIONS`.
    span : Span, optional
        Default :data:`SPANS` ``[dimension]``.

    Returns
    -------
    float
        SI value inside the span.

    Raises
    ------
    QuantityError
        As :func:`parse_quantity`, or the value is not finite, not positive
        (for a span above zero) or outside the span.
    """
    value = parse_quantity(raw, dimension)
    # A dimension without a span of its own is held to finite and positive.
    span = span or SPANS.get(dimension) or Span(0.0, math.inf, "above 0", open=True)
    kind = "number" if dimension == "dimensionless" else DIMENSIONS[dimension].name
    if not math.isfinite(value):
        raise QuantityError(f"expected a finite {kind}, got '{shown(raw)}'")
    if value not in span:
        if value <= 0.0 and (span.lower > 0.0 or span.open):
            raise QuantityError(f"expected a positive {kind}, got '{shown(raw)}'")
        raise QuantityError(f"expected {_a(kind)} {span.text}, got '{shown(raw)}'")
    return value


def unit_of(raw: object) -> str | None:
    """The unit text of a task-file value (``"20 MPa"`` gives ``"MPa"``), or ``None``."""
    if not isinstance(raw, str) or len(raw) > MAX_TEXT:
        return None
    match = _SPLIT.fullmatch(" ".join(raw.split()))
    return match.group(2) if match and match.group(2) else None


def format_quantity(value: float | None, dimension: str, unit: str | None = None) -> str:
    """Format an SI float for people, in ``unit`` when given (the unit a user wrote).

    Parameters
    ----------
    value : float or None
        SI value (rad/s for frequencies, degrees for angles, dB for decibels).
    dimension : str
        A key of :data:`DIMENSIONS`.
    unit : str, optional
        Unit to display in; defaults to a readable SI unit.

    Returns
    -------
    str
        For example ``"20.0 Hz"`` or ``"315 kN/m"``; ``"—"`` for ``None``.
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float) and math.isinf(value):
        return "∞"
    dim = DIMENSIONS[dimension]
    if dim.name == "decibel":
        return f"{value:.3g} dB"
    if dim.name == "dimensionless":
        if unit in ("%", "percent"):  # written as a percentage: shown as one
            return f"{100.0 * value:.4g} %"
        return f"{value:.4g}"
    if dim.name == "angle":
        return f"{value:.3g} deg"
    unit = unit or _DEFAULT_DISPLAY.get(dim.name, dim.si)
    key = f"show|{dim.name}|{unit}"
    kept = units_memo.get(key)
    if kept is not None:  # pint's factor from an earlier run: pint not imported
        factor, angular = kept
        if dim.name == "frequency":
            shown = (value if angular else value / (2.0 * math.pi)) * factor
        else:
            shown = value * factor
        return f"{shown:.4g} {unit}"
    ureg = _registry()
    try:
        target = ureg.Quantity(1, unit)
    except Exception:
        unit, target = dim.si, ureg.Quantity(1, dim.si)
        key = None  # the display unit pint refused: not kept, pint asked again next time
    angular = dim.name == "frequency" and _angular(target)
    if dim.name == "frequency":
        per_second = value if angular else value / (2.0 * math.pi)
        source, number = "1/s", per_second
    else:
        source, number = dim.pint_dim, value
    shown = ureg.Quantity(number, source).to(unit).magnitude
    if key is not None:
        _keep(key, ureg, ureg.parse_units(source), unit, number, shown, angular)
    return f"{shown:.4g} {unit}"


_DEFAULT_DISPLAY = {
    "force": "N",
    "speed": "m/s",
    "length": "mm",
    "area": "cm^2",
    "stiffness": "kN/m",
    "pressure": "MPa",
    "flow": "L/min",
    "frequency": "Hz",
    "time": "ms",
    "current": "mA",
    "power": "W",
    "mass": "kg",
    "volume": "cm^3",
}
