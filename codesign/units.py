"""Physical quantities of the task file: parsing, dimension checks and display.

Every value in a task file is either a bare number in SI base units or a string
with units (``"20 MPa"``, ``"9.7 L/min"``).  This module turns such a value into
an SI float after checking its dimension, and formats SI floats back in the unit
the engineer wrote.

Two conventions need care because pint, like SI, treats the radian as
dimensionless:

* frequencies are returned as *angular* frequencies (rad/s).  A unit that
  carries an angle (``rad/s``, ``rpm``, ``deg/s``) is already angular; one that
  does not (``Hz``, ``kHz``, ``1/s``, a bare number) counts cycles and is
  multiplied by 2π.  pint alone would turn ``20 Hz`` into ``20 rad/s``.
* decibels are parsed here, not by pint, whose logarithmic units do not mix
  with plain arithmetic.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

__all__ = [
    "Dimension",
    "DIMENSIONS",
    "QuantityError",
    "parse_quantity",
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
    import pint

    try:
        # The parsed definitions are cached on disk: 0.04 s instead of 0.35 s.
        return pint.UnitRegistry(cache_folder=":auto:")
    except OSError:
        return pint.UnitRegistry()


_DB = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*dB\s*$")
_NUMBER = re.compile(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*$")


def _expected(dim: Dimension, raw: object) -> QuantityError:
    shown = raw if isinstance(raw, str) else repr(raw)
    if dim.name == "dimensionless":
        return QuantityError(f"expected a dimensionless number, got '{shown}'")
    return QuantityError(f"expected a {dim.name} ({dim.si}), got '{shown}'")


def _angular(quantity) -> bool:
    return "radian" in dict(quantity.to_base_units()._units)


def parse_quantity(raw: object, dimension: str) -> float:
    """Parse one task-file value into an SI float.

    Parameters
    ----------
    raw : float, int or str
        A bare number in SI units (Hz for frequencies, dB for decibels) or a
        string with units.
    dimension : str
        A key of :data:`DIMENSIONS`.

    Returns
    -------
    float
        The value in SI base units; frequencies in rad/s, angles in degrees,
        decibels in dB.

    Raises
    ------
    QuantityError
        The value is not a number or string, does not parse, or has the
        wrong dimension.  Finiteness and sign are checked by the caller.
    """
    dim = DIMENSIONS[dimension]
    if isinstance(raw, bool) or not isinstance(raw, (int, float, str)):
        raise _expected(dim, raw)
    if dim.name == "decibel":
        if isinstance(raw, str):
            match = _DB.match(raw) or _NUMBER.match(raw)
            if not match:
                raise _expected(dim, raw)
            return float(match.group(1) if match.re is _DB else raw)
        return float(raw)
    if isinstance(raw, str) and _NUMBER.match(raw):
        raw = float(raw)
    if not isinstance(raw, str):
        value = float(raw)
        if dim.name == "frequency":
            return 2.0 * math.pi * value
        if dim.name == "angle":
            # SI makes a bare number radians; 45 meant as degrees would be 2578 deg.
            if abs(value) > 2.0 * math.pi:
                raise QuantityError(f"expected an angle (a bare number is radians; write '{raw} deg'), got '{raw}'")
            return math.degrees(value)
        return value
    ureg = _registry()
    try:
        quantity = ureg.Quantity(raw)
    except Exception as exc:  # pint raises many kinds for unparsable text
        raise _expected(dim, raw) from exc
    if not isinstance(quantity, ureg.Quantity):
        raise _expected(dim, raw)
    if dim.name == "dimensionless":
        if not quantity.dimensionless or _angular(quantity):
            raise _expected(dim, raw)
        return float(quantity.to("").magnitude)
    if dim.name == "angle":
        if not quantity.dimensionless or not _angular(quantity):
            raise _expected(dim, raw)
        return float(quantity.to("deg").magnitude)
    if quantity.dimensionality != ureg.Quantity(1, dim.pint_dim).dimensionality:
        raise _expected(dim, raw)
    if dim.name == "frequency":
        per_second = float(quantity.to("1/s").magnitude)
        return per_second if _angular(quantity) else 2.0 * math.pi * per_second
    return float(quantity.to(dim.pint_dim).magnitude)


def unit_of(raw: object) -> str | None:
    """The unit text of a task-file value (``"20 MPa"`` gives ``"MPa"``), or ``None``."""
    if not isinstance(raw, str) or _NUMBER.match(raw):
        return None
    match = re.match(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*(.*?)\s*$", raw)
    return match.group(1) if match and match.group(1) else None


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
        return f"{value:.4g}"
    if dim.name == "angle":
        return f"{value:.3g} deg"
    unit = unit or _DEFAULT_DISPLAY.get(dim.name, dim.si)
    ureg = _registry()
    try:
        target = ureg.Quantity(1, unit)
    except Exception:
        unit, target = dim.si, ureg.Quantity(1, dim.si)
    if dim.name == "frequency":
        per_second = value if _angular(target) else value / (2.0 * math.pi)
        shown = ureg.Quantity(per_second, "1/s").to(unit).magnitude
    else:
        shown = ureg.Quantity(value, dim.pint_dim).to(unit).magnitude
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
