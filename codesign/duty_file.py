"""A duty cycle and its file (issue 15): :class:`DutyCycle`, :func:`make_cycle`, :func:`read_cycle`.

One period of the load's motion on a uniform grid, with its spectral (or
finite-difference) derivatives; the file's format and checks are
:func:`read_cycle`'s docstring, its errors name the row (the line of the file)
and the column.  :mod:`codesign.duty` re-exports these names and computes the
metrics on them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CLOSURE_TOLERANCE", "MIN_SAMPLES", "CycleError", "DutyCycle", "make_cycle", "read_cycle"]

#: Fewest data rows a cycle may have.
MIN_SAMPLES = 32

#: A periodic cycle closes when force and position at the last row are within
#: this fraction of their range (max − min) of the first row's.
CLOSURE_TOLERANCE = 0.01

#: Sample times count as uniform when every step is within this fraction of
#: the mean step; otherwise the cycle is resampled (cubic spline) onto a
#: uniform grid with as many samples.
_UNIFORM_TOL = 1e-3

_COLUMNS = {"time": "time", "force": "force", "position": "length"}


class CycleError(ValueError):
    """A cycle file that cannot be used; ``errors`` holds one message per problem.

    Each message names the row (the line of the file, 1-based) and column
    where it can, ``row 17, column force: expected a number, got 'abc'``.
    """

    def __init__(self, source: str, errors: list[str]):
        self.source = source
        self.errors = list(errors)
        super().__init__("\n".join(f"{source}: {e}" for e in self.errors))


@dataclass(frozen=True, eq=False)
class DutyCycle:
    """One cycle on a uniform time grid, SI units.  Arrays are read-only.

    Attributes
    ----------
    time : numpy.ndarray
        s, uniform, starting at 0; a periodic cycle leaves out its closing
        sample (``time[-1] + dt`` is the period).
    force : numpy.ndarray
        N, on the load.
    position : numpy.ndarray
        m, of the load.
    periodic : bool
    duration : float
        The period (periodic) or ``time[-1]`` (not periodic), s.
    source : str
        The file it came from.
    """

    time: np.ndarray
    force: np.ndarray
    position: np.ndarray
    periodic: bool
    duration: float
    source: str = "<cycle>"

    @property
    def step(self) -> float:
        """The sample interval, s."""
        return float(self.time[1] - self.time[0])

    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ẋ_l, Ḟ)``: spectral for a periodic cycle, finite differences otherwise."""
        return _derivative(self, self.position), _derivative(self, self.force)

    def weights(self) -> np.ndarray:
        """Quadrature weights (s) of ``∫ … dt`` over the cycle."""
        if self.periodic:
            return np.full(self.time.size, self.step)
        w = np.full(self.time.size, self.step)
        w[0] = w[-1] = 0.5 * self.step
        return w


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def make_cycle(time, force, position, periodic: bool = True, source: str = "<cycle>") -> DutyCycle:
    """A :class:`DutyCycle` from arrays (SI), resampled to a uniform grid when needed.

    A periodic cycle's last sample closes the period (it repeats the first at
    ``t = T``) and is dropped.  Checks are :func:`read_cycle`'s business.
    """
    t = np.asarray(time, dtype=float) - float(time[0])
    F = np.asarray(force, dtype=float)
    x = np.asarray(position, dtype=float)
    n = t.size
    steps = np.diff(t)
    mean = t[-1] / (n - 1)
    if np.max(np.abs(steps - mean)) > _UNIFORM_TOL * mean:
        from scipy.interpolate import CubicSpline

        bc = "periodic" if periodic else "not-a-knot"
        grid = np.linspace(0.0, t[-1], n)
        Fc, xc = F.copy(), x.copy()
        if periodic:  # the spline needs the ends equal; they are, to the closure tolerance
            Fc[-1], xc[-1] = Fc[0], xc[0]
        F, x, t = CubicSpline(t, Fc, bc_type=bc)(grid), CubicSpline(t, xc, bc_type=bc)(grid), grid
    else:
        t = mean * np.arange(n)
    if periodic:
        return DutyCycle(_frozen(t[:-1]), _frozen(F[:-1]), _frozen(x[:-1]), True, float(t[-1]), source)
    return DutyCycle(_frozen(t), _frozen(F), _frozen(x), False, float(t[-1]), source)


def _derivative(cycle: DutyCycle, y: np.ndarray) -> np.ndarray:
    if not cycle.periodic:
        return np.gradient(y, cycle.step, edge_order=2)
    n = y.size
    k = np.fft.rfftfreq(n, d=cycle.step) * 2.0 * math.pi
    Y = np.fft.rfft(y)
    if n % 2 == 0:
        k[-1] = 0.0  # the Nyquist mode has no derivative a real signal can carry
    return np.fft.irfft(1j * k * Y, n)



_HEADER = re.compile(r"^\s*([A-Za-z_]+)\s*(?:\[([^\]]*)\])?\s*$")
_DIRECTIVE = re.compile(r"^#\s*periodic\s*:\s*(\S+)\s*$", re.IGNORECASE)


def _unit_factor(unit: str, dimension: str) -> float:
    from .units import QuantityError, parse_quantity

    try:
        return parse_quantity(f"1 {unit}", dimension)
    except QuantityError:
        raise ValueError from None


def read_cycle(path: str | Path, shown: str | None = None) -> DutyCycle:
    """Read and check a cycle file.

    Format: comment lines start with ``#``; ``# periodic: false`` (anywhere
    among them) marks a motion that is not one period of a periodic one.  The
    first other line is the header, naming the columns ``time``, ``force`` and
    ``position`` in any order, each with its unit in brackets (``time [ms]``,
    ``force [kN]``, ``position [mm]``) or without one for SI (s, N, m).  Then
    one row per sample, comma-separated numbers.

    Checks: every cell a finite number, time strictly increasing, at least
    :data:`MIN_SAMPLES` rows, and for a periodic cycle force and position at
    the last row within :data:`CLOSURE_TOLERANCE` of their range of the
    first row's (the last row closes the period, ``t = T``).

    Parameters
    ----------
    path : str or Path
    shown : str, optional
        The name errors give the file (the path as the task file wrote it).

    Raises
    ------
    CycleError
        One message per problem, each naming the row (the line of the file)
        and the column.
    """
    path = Path(path)
    source = shown or str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CycleError(source, ["no such file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CycleError(source, [f"cannot read the file ({exc.__class__.__name__})"]) from None
    errors: list[str] = []
    periodic = True
    header = None
    rows: list[tuple[int, list[str]]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            match = _DIRECTIVE.match(stripped)
            if match:
                word = match.group(1).lower()
                if word not in ("true", "false"):
                    errors.append(f"row {number}: expected '# periodic: true' or '# periodic: false', "
                                  f"got '{stripped}'")
                periodic = word != "false"
            continue
        cells = [c.strip() for c in stripped.split(",")]
        if header is None:
            header = (number, cells)
        else:
            rows.append((number, cells))
    if header is None:
        raise CycleError(source, ["no header (expected a line 'time [s], force [N], position [m]')"])
    hrow, hcells = header
    columns: dict[str, tuple[int, float]] = {}
    for index, cell in enumerate(hcells):
        match = _HEADER.match(cell)
        name = match.group(1).lower() if match else cell
        if not match or name not in _COLUMNS:
            errors.append(f"row {hrow}, column {index + 1}: unknown column '{cell}' "
                          f"(expected time, force and position, units in brackets)")
            continue
        if name in columns:
            errors.append(f"row {hrow}, column {name}: given twice")
            continue
        unit = (match.group(2) or "").strip()
        dimension = _COLUMNS[name]
        factor = 1.0
        if unit:
            try:
                factor = _unit_factor(unit, dimension)
            except ValueError:
                from .units import DIMENSIONS

                errors.append(f"row {hrow}, column {name}: expected a unit of {DIMENSIONS[dimension].name} "
                              f"({DIMENSIONS[dimension].si}), got '{unit}'")
        columns[name] = (index, factor)
    for name in _COLUMNS:
        if name not in columns and not any("unknown column" in e for e in errors):
            errors.append(f"row {hrow}: missing the column {name}")
    if errors:
        raise CycleError(source, errors)

    data = {name: [] for name in _COLUMNS}
    lines = []
    for number, cells in rows:
        if len(cells) != len(hcells):
            errors.append(f"row {number}: expected {len(hcells)} cells, got {len(cells)}")
            continue
        for name, (index, factor) in columns.items():
            try:
                value = float(cells[index])
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                errors.append(f"row {number}, column {name}: expected a number, got '{cells[index]}'")
            data[name].append(value * factor)
        lines.append(number)
    if len(rows) < MIN_SAMPLES:
        errors.append(f"row {rows[-1][0] if rows else hrow}: {len(rows)} samples, expected at least {MIN_SAMPLES}")
    if errors:
        raise CycleError(source, errors[:20] + ([f"… and {len(errors) - 20} more"] if len(errors) > 20 else []))

    t, F, x = (np.array(data[k]) for k in ("time", "force", "position"))
    for k in np.flatnonzero(np.diff(t) <= 0.0)[:5]:
        errors.append(f"row {lines[k + 1]}, column time: time must increase "
                      f"({t[k + 1]:.6g} s after {t[k]:.6g} s)")
    if np.max(np.abs(F)) == 0.0:
        errors.append(f"row {lines[0]}, column force: every force is zero (nothing to track)")
    if periodic:
        for name, y, unit in (("force", F, "N"), ("position", x, "m")):
            tol = CLOSURE_TOLERANCE * (np.max(y) - np.min(y)) + 1e-12 * max(1.0, float(np.max(np.abs(y))))
            if abs(y[-1] - y[0]) > tol:
                errors.append(f"row {lines[-1]}, column {name}: the period does not close ({y[-1]:.6g} {unit} at "
                              f"the end, {y[0]:.6g} {unit} at the start, tolerance {tol:.3g} {unit}); "
                              f"a motion that is not periodic says '# periodic: false'")
    if errors:
        raise CycleError(source, errors)
    return make_cycle(t, F, x, periodic, source)
