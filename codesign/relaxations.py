"""Task-file items a diagnosis may move: requirement bounds, the power point's force, design bounds.

Each item knows its dotted task-file path, the unit the user wrote, and which way
relaxing moves it; :func:`printed` rounds a relaxed value *outward* in that unit —
three significant digits, more when the rounding would swamp the change, so the
printed text is never the old value — and parses the text back, so the value that
is re-solved is the one printed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping

from .spec import DESIGN_KEYS, Problem
from .units import DIMENSIONS, parse_quantity, unit_of

__all__ = ["Item", "task_items", "moved", "log_move", "printed", "apply_changes", "relaxed_bound", "STATIC"]

# ---------------------------------------------------------------------------
# Items: what may move, in which direction, in which unit.
# ---------------------------------------------------------------------------

_REQ_PATHS = {"power": "power.speed", "impedance": "impedance.max",
              # issue 15: one task-file key, duty_cycle, gives several requirements
              "duty_flow": "duty_cycle.flow_margin", "duty_power": "duty_cycle.max_mean_power",
              "duty_tracking": "duty_cycle.tracking_error", "duty_travel": "duty_cycle.spring_travel"}
STATIC = ("force", "speed", "power", "large_force_bandwidth", "force_resolution", "spring_travel")


@dataclass(frozen=True)
class Item:
    key: str
    path: str
    dimension: str
    unit: str | None
    value: float  # SI now (for a valve bandwidth bound: rad/s)
    rises: bool  # relaxing raises the number
    additive: bool = False  # decibels: the log-relaxation moves the value by 20 δ / ln 10
    in_values: bool = False  # a value the NLP is built on (the passive band), not a row's margin


def relaxed_bound(req, delta: float) -> float:
    """The bound of requirement ``req`` after relaxing its log-margin by ``delta`` (> 0 loosens)."""
    if req.dimension == "decibel":
        return req.required + (1 if req.sense == "max" else -1) * 20.0 * delta / math.log(10.0)
    return req.required * (math.exp(-delta) if req.sense == "min" else math.exp(delta))


def task_items(problem: Problem) -> dict[str, Item]:
    out = {}
    for r in problem.requirements:
        if r.name == "passive":
            # A floor at zero on the passivity index has no bound to loosen; its band does: lowered.
            out[r.name] = Item(r.name, "requirements.passive.up_to", "frequency", unit_of(r.text.split("up to ")[-1]),
                                r.band, False, in_values=True)
            continue
        out[r.name] = Item(r.name, "requirements." + _REQ_PATHS.get(r.name, r.name), r.dimension, r.unit,
                            r.required, r.sense == "max", r.dimension == "decibel")
        if r.name == "power":
            unit = unit_of(r.text.split(" at ")[0])
            out["power.force"] = Item("power.force", "requirements.power.force", "force", unit, r.point_force, False)
    for p in problem.free:
        lo_text, _, hi_text = p.text.partition(" … ")
        units = (unit_of(lo_text), unit_of(hi_text))
        dim = DESIGN_KEYS[p.name]
        bandwidth = p.name == "valve_time_constant" and _is_frequency(lo_text)
        if bandwidth:  # the file gives the valve bandwidth: its max is 1/τ_min
            out[f"design.{p.name}.min"] = Item(f"design.{p.name}.min", "design.valve_bandwidth.max", "frequency",
                                                units[1], 1.0 / p.lower, True)
            out[f"design.{p.name}.max"] = Item(f"design.{p.name}.max", "design.valve_bandwidth.min", "frequency",
                                                units[0], 1.0 / p.upper, False)
        else:
            out[f"design.{p.name}.min"] = Item(f"design.{p.name}.min", f"design.{p.name}.min", dim, units[0],
                                                p.lower, False)
            out[f"design.{p.name}.max"] = Item(f"design.{p.name}.max", f"design.{p.name}.max", dim, units[1],
                                                p.upper, True)
    return out


def _is_frequency(text: str) -> bool:
    try:
        parse_quantity(text, "frequency")
        return True
    except Exception:
        return False


def moved(item: Item, delta: float) -> float:
    """The item's SI value after a log-relaxation ``delta``."""
    if item.additive:
        return item.value + (1 if item.rises else -1) * 20.0 * delta / math.log(10.0)
    return item.value * math.exp(delta if item.rises else -delta)


def log_move(item: Item, value: float) -> float:
    """The log-relaxation that moves the item to ``value`` (SI)."""
    if item.additive:
        return (value - item.value) * math.log(10.0) / 20.0 * (1 if item.rises else -1)
    return math.log(value / item.value) * (1 if item.rises else -1)


def _scale(item: Item) -> float:
    """SI per displayed unit."""
    if item.additive:
        return 1.0
    if item.unit is None:
        return parse_quantity(1.0, item.dimension) if item.dimension in ("frequency",) else 1.0
    return parse_quantity(f"1 {item.unit}", item.dimension)


def _unit_shown(item: Item) -> str:
    if item.additive:
        return "dB"
    if item.unit is not None:
        return item.unit
    if item.dimension == "dimensionless":
        return ""
    if item.dimension == "angle":
        return "deg"
    return DIMENSIONS[item.dimension].si


def _number(v: float, decimals: int) -> str:
    return f"{v:.{max(decimals, 0)}f}"


def printed(item: Item, value: float) -> tuple[str, float, str]:
    """Round ``value`` outward in the user's unit; returns (text, SI value of the text, old value's text)."""
    scale = _scale(item)
    unit = _unit_shown(item)
    if item.unit is None and item.dimension == "angle":
        scale = 1.0
    new, old = value / scale, item.value / scale
    need = abs(new - old)
    best = None
    for k in range(3, 11):
        mag = abs(new) if new != 0 else max(need, 1e-12)
        q = 10.0 ** (math.floor(math.log10(mag)) - k + 1)
        r = math.ceil(new / q - 1e-9) * q if item.rises else math.floor(new / q + 1e-9) * q
        if (not item.additive) and r <= 0:
            continue
        if (r > old) != item.rises or r == old:
            continue
        decimals = -int(math.floor(math.log10(q) + 1e-9))
        best = (r, decimals)
        if abs(r - old) <= 2.0 * need + 1e-300:
            break
    if best is None:
        r, decimals = new, 12
    else:
        r, decimals = best
    text = _number(r, decimals) + (f" {unit}" if unit else "")
    old_text = f"{old:.10g}" + (f" {unit}" if unit else "")
    if item.additive:
        si = parse_quantity(text, "decibel")
    elif item.unit is None and item.dimension == "angle":
        si = r
    elif item.unit is None:
        si = r * scale
    else:
        si = parse_quantity(text, item.dimension)
    return text, si, old_text


def apply_changes(problem: Problem, changes: Mapping[str, float]) -> Problem:
    """The task with each item moved to its SI value (``changes``: item key → value)."""
    reqs = []
    for r in problem.requirements:
        if r.name == "passive" and r.name in changes:  # its item is the band (task_items)
            r = replace(r, band=changes[r.name], text=f"passive up to {changes[r.name] / (2 * math.pi):.6g} Hz")
        elif r.name in changes:
            r = replace(r, required=changes[r.name])
        if r.name == "power" and "power.force" in changes:
            r = replace(r, point_force=changes["power.force"])
        reqs.append(r)
    params = []
    for p in problem.parameters:
        lo, hi = p.lower, p.upper
        if f"design.{p.name}.min" in changes:
            lo = changes[f"design.{p.name}.min"]
        if f"design.{p.name}.max" in changes:
            hi = changes[f"design.{p.name}.max"]
        params.append(replace(p, lower=lo, upper=hi) if (lo, hi) != (p.lower, p.upper) else p)
    return replace(problem, requirements=tuple(reqs), parameters=tuple(params))


