"""Random task files for the solver's trust tests: requirements, valve, supply and bounds
drawn over wide ranges (log-uniform), with and without ``objective:``, some with catalogs.

Every task is a plain mapping as ``yaml.safe_load`` would give it, so a test can also
edit it (apply a printed relaxation) and parse it again.  Seeded: ``random_tasks(n, seed)``
gives the same tasks every time.
"""

from __future__ import annotations

import copy
import functools
import math
from pathlib import Path

import numpy as np
import yaml

__all__ = ["random_task", "random_tasks", "scan_tasks", "write_catalogs", "set_path", "PROTOTYPE"]

PROTOTYPE = Path(__file__).resolve().parent.parent / "problems" / "mit_leglab_prototype.yaml"


def _log(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _q(value, unit):
    return f"{value:.4g} {unit}"


def _range(rng, lo, hi, unit, fixed_p=0.0, span=(3.0, 100.0)):
    """A fixed value (with probability ``fixed_p``) or a {min, max} range inside [lo, hi]."""
    if rng.uniform() < fixed_p:
        return _q(_log(rng, lo, hi), unit)
    ratio = _log(rng, *span)
    a = _log(rng, lo, hi / ratio) if hi / ratio > lo else lo
    return {"min": _q(a, unit), "max": _q(a * ratio, unit)}


def random_task(rng: np.random.Generator, catalog_dir: Path | None = None) -> dict:
    """One random task mapping (see the module docstring)."""
    req: dict = {}
    if rng.uniform() < 0.8:
        req["force"] = _q(_log(rng, 100.0, 5000.0), "N")
    if rng.uniform() < 0.6:
        req["speed"] = _q(_log(rng, 0.05, 1.5), "m/s")
    if rng.uniform() < 0.5:
        req["power"] = {"force": _q(_log(rng, 50.0, 3000.0), "N"), "speed": _q(_log(rng, 0.02, 0.7), "m/s")}
    if rng.uniform() < 0.7:
        req["large_force_bandwidth"] = _q(_log(rng, 1.0, 60.0), "Hz")
    if rng.uniform() < 0.5:
        req["force_bandwidth"] = _q(_log(rng, 3.0, 150.0), "Hz")
    if rng.uniform() < 0.7:
        req["impedance"] = {"max": _q(_log(rng, 0.3, 60.0), "kN/m"), "up_to": _q(_log(rng, 0.3, 8.0), "Hz")}
    if rng.uniform() < 0.4:
        req["force_resolution"] = _q(_log(rng, 0.1, 10.0), "N")
    if rng.uniform() < 0.3:
        req["spring_travel"] = _q(_log(rng, 1.0, 60.0), "mm")
    if rng.uniform() < 0.4:
        req["phase_margin"] = _q(rng.uniform(25.0, 80.0), "deg")
    if rng.uniform() < 0.4:
        req["resonance_peak"] = _q(rng.uniform(0.3, 6.0), "dB")
    design = {
        "supply_pressure": _range(rng, 4.0, 35.0, "MPa", fixed_p=0.7, span=(1.5, 5.0)),
        "valve_rated_flow": _range(rng, 0.5, 60.0, "L/min", fixed_p=0.6, span=(2.0, 20.0)),
        "valve_bandwidth": _range(rng, 15.0, 400.0, "Hz", fixed_p=0.8, span=(1.5, 5.0)),
        "spring_rate": _range(rng, 2.0, 8000.0, "kN/m", span=(10.0, 1000.0)),
        "piston_area": _range(rng, 0.1, 12.0, "cm^2", span=(4.0, 40.0)),
        "kappa": {"min": round(_log(rng, 0.05, 0.5), 4), "max": round(_log(rng, 5.0, 200.0), 3)},
        "I": {"min": round(_log(rng, 0.005, 0.05), 5), "max": round(_log(rng, 1.0, 20.0), 3)},
    }
    if "force_resolution" in req or rng.uniform() < 0.3:
        design["sensor_resolution"] = _q(_log(rng, 0.3, 5.0), "um")
    if not req:
        req["force"] = _q(_log(rng, 100.0, 8000.0), "N")
    task = {"name": "random task", "requirements": req, "design": design}
    if rng.uniform() < 0.5:
        names = list(req)
        chosen = [n for n in names if rng.uniform() < 0.6] or [names[int(rng.integers(len(names)))]]
        task["objective"] = {"weights": {n: float(rng.choice([1, 1, 2, 3])) for n in chosen}}
    if catalog_dir is not None:
        springs, valves = write_catalogs(rng, catalog_dir)
        task["catalog"] = {"springs": str(springs), "valves": str(valves), "max_in_parallel": int(rng.integers(1, 3))}
        design["supply_pressure"] = _q(_log(rng, 5.0, 30.0), "MPa")  # a valve catalog needs it fixed
    return task


def write_catalogs(rng: np.random.Generator, folder: Path) -> tuple[Path, Path]:
    """A small random spring catalog and valve catalog in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    tag = int(rng.integers(1 << 30))
    springs = {"springs": [{"part": f"S{k}", "rate": _q(_log(rng, 20.0, 2000.0), "N/mm"),
                            "max_travel": _q(_log(rng, 2.0, 30.0), "mm")} for k in range(3)]}
    valves = {"valves": [{"part": f"V{k}", "rated_flow": _q(_log(rng, 1.0, 30.0), "L/min"),
                          "rated_pressure_drop": "7 MPa", "bandwidth": _q(_log(rng, 40.0, 300.0), "Hz")}
                         for k in range(2)]}
    s_path, v_path = folder / f"springs_{tag}.yaml", folder / f"valves_{tag}.yaml"
    s_path.write_text(yaml.safe_dump(springs))
    v_path.write_text(yaml.safe_dump(valves))
    return s_path, v_path


def random_tasks(n: int, seed: int = 0, catalog_dir: Path | None = None, catalog_every: int = 0) -> list[dict]:
    """``n`` random tasks; every ``catalog_every``-th gets catalogs (written into ``catalog_dir``)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        with_catalog = catalog_dir is not None and catalog_every and k % catalog_every == catalog_every - 1
        out.append(random_task(rng, catalog_dir if with_catalog else None))
    return out


@functools.lru_cache(maxsize=1)
def _prototype_read() -> dict:
    return yaml.safe_load(PROTOTYPE.read_text())


def _prototype() -> dict:
    """The prototype's task as read, a copy of its own each call: read once (each test process made
    the 49 scan tasks twice at collection, and pure-Python YAML made that seconds)."""
    return copy.deepcopy(_prototype_read())


#: The issue's scans on the paper's prototype task: 24 phase margins and 25 resonance peaks.
PHASE_MARGINS = tuple(float(v) for v in np.arange(30.0, 78.0, 2.0))
RESONANCE_PEAKS = (0.5, 0.6, 0.7, 0.75, 0.8, 0.9, 1.0, 1.1, 1.25, 1.4, 1.5, 1.6, 1.75, 1.8, 2.0, 2.2, 2.25, 2.5,
                   2.75, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0)


def scan_tasks() -> list[tuple[str, dict]]:
    """The 49 scan runs: (label, task) with the prototype's phase margin or resonance peak changed."""
    out = []
    for pm in PHASE_MARGINS:
        task = _prototype()
        task["requirements"]["phase_margin"] = f"{pm:g} deg"
        out.append((f"phase_margin={pm:g}deg", task))
    for rp in RESONANCE_PEAKS:
        task = _prototype()
        task["requirements"]["resonance_peak"] = f"{rp:g} dB"
        out.append((f"resonance_peak={rp:g}dB", task))
    return out


def set_path(task: dict, path: str, value) -> dict:
    """A copy of ``task`` with the dotted task-file ``path`` set to ``value`` (a string with units)."""
    task = copy.deepcopy(task)
    parts = path.split(".")
    node = task
    for key in parts[:-1]:
        if not isinstance(node.get(key), dict):
            # a fixed design value or a scalar requirement turned into a range/mapping
            old = node.get(key)
            node[key] = {"min": old, "max": old} if parts[0] == "design" and old is not None else {}
        node = node[key]
    node[parts[-1]] = value
    return task
