"""One design, many plants: the plant instances a design must satisfy together.

A design (spring, piston, valve, gains) is built once but meets the world as
several plants: each direction of a single-rod cylinder (later: each tolerance
scenario, each operating force of a nonlinear spring).  :func:`instances`
turns a problem and a design into those instances, each a named set of
physical values for :mod:`codesign.plant`; :mod:`codesign.metrics` evaluates
one instance at a time and the NLP imposes the rows of every instance, each
margin the worst over them.  Nothing downstream learns which feature made the
instances.

The controller's *physical* gains ``K`` and ``K_i`` are set in software and
do not change between instances, so the dimensionless groups do: with the
direction's area ``A_d`` (``A`` extending, the annulus ``A − πd²/4``
retracting), ``ω_o ∝ 1/A_d²``, ``κ = K K_v P_s A_d/Q_o ∝ A_d`` and
``I = K_i/ω_o ∝ A_d²``.  The design's ``kappa`` and ``I`` are those of the
cap side.  The arithmetic works on floats and on CasADi expressions alike.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from . import plant
from .spec import PLANT_KEYS, Problem

__all__ = ["DIRECTIONS", "Instance", "annulus_area", "instance_values", "instances", "is_extended",
           "toleranced_values"]

#: Names of the two directions of a single-rod cylinder, cap side first.
DIRECTIONS = ("extend", "retract")


@dataclass(frozen=True)
class Instance:
    """One plant a design must meet its requirements on.

    Attributes
    ----------
    name : str
        ``"nominal"`` for the only plant of a double-rod cylinder, else the
        direction (``"extend"``, ``"retract"``).
    values : Mapping[str, float]
        Physical values (SI) in the design keys: ``piston_area`` is the area
        this direction drives, ``kappa`` and ``I`` are this instance's groups;
        ``oil_stiffness`` (N/m) is added when the oil is compressible.
    """

    name: str
    values: Mapping[str, float]


def annulus_area(area, rod_diameter):
    """The rod side's area ``A − πd²/4``, m²."""
    return area - math.pi * rod_diameter**2 / 4.0


def is_extended(problem: Problem | None, values: Mapping[str, float]) -> bool:
    """True when the completed plant's terms or requirements are in play (the first wave's model otherwise)."""
    if any(values.get(k) is not None for k in PLANT_KEYS):
        return True
    if problem is not None and problem.scenarios:  # tolerance scenarios: the instance path
        return True
    return problem is not None and any(problem.requirement(n) is not None for n in ("gain_margin", "passive"))


def instance_values(values: Mapping[str, float], direction: str | None) -> dict:
    """Physical values of one direction (``None``: a double-rod cylinder), see the module docstring."""
    out = dict(values)
    A = values["piston_area"]
    rod = values.get("rod_diameter")
    A_r = annulus_area(A, rod) if rod is not None else None
    if values.get("bulk_modulus") is not None:
        out["oil_stiffness"] = plant.oil_stiffness(values["bulk_modulus"], values["oil_volume"], A, A_r)
    if direction == "retract":
        ratio = A_r / A
        out["piston_area"] = A_r
        out["kappa"] = values["kappa"] * ratio
        out["I"] = values["I"] * ratio**2
    return out


def toleranced_values(problem: Problem, values: Mapping[str, float], coords: Mapping[str, float]) -> dict:
    """The plant actually built: each toleranced parameter at its box coordinate (0: low edge, 1: high).

    The physical gains ``K`` (A/N) and ``K_i`` (rad/s) stay those of the nominal plant, so the groups
    move: with ``K_v ∝ Q_o``, ``κ = K k_s K_v/(ω_o A) ∝ P_s A`` and ``I = K_i/ω_o ∝ P_s A²/(k_s Q_o)``.
    A parameter without a coordinate keeps its value.  Floats and CasADi expressions alike.
    """
    out = dict(values)
    for tol in problem.tolerances:
        if tol.name in coords and values.get(tol.name) is not None:
            out[tol.name] = tol.value(values[tol.name], coords[tol.name])

    def omega(v):  # eq 12's ω_o = k_s Q_o/(P_s A²), up to a constant
        return v["spring_rate"] * v["valve_rated_flow"] / (v["supply_pressure"] * v["piston_area"] ** 2)

    out["kappa"] = values["kappa"] * (out["supply_pressure"] * out["piston_area"]) / (
        values["supply_pressure"] * values["piston_area"])
    out["I"] = values["I"] * omega(values) / omega(out)
    return out


def instances(problem: Problem | None, values: Mapping[str, float]) -> tuple[Instance, ...]:
    """The plant instances of a design.

    Parameters
    ----------
    problem : Problem or None
        Reserved for the instances a task adds (tolerances); the directions
        come from the design alone.
    values : mapping
        Design keys to SI values (floats or CasADi expressions).

    Returns
    -------
    tuple of Instance
        One ``"nominal"`` instance, or ``"extend"`` then ``"retract"`` for a
        single-rod cylinder.
    """
    if problem is not None and problem.scenarios:  # one plant per tolerance scenario (× direction)
        out = []
        for k, coords in enumerate(problem.scenarios):
            plant_k = toleranced_values(problem, values, coords)
            for inst in instances(None, plant_k):
                name = f"scenario {k}" if inst.name == "nominal" else f"scenario {k} {inst.name}"
                out.append(Instance(name, inst.values))
        return tuple(out)
    if values.get("rod_diameter") is None:
        return (Instance("nominal", MappingProxyType(instance_values(values, None))),)
    return tuple(Instance(d, MappingProxyType(instance_values(values, d))) for d in DIRECTIONS)
