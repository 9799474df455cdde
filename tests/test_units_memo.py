"""pint's answers kept between runs (codesign.units_memo): the same SI values as pint's, bit for bit.

Each value read through the memo is compared with pint asked directly (a fresh ``UnitRegistry``, the
conversion written out here), on every shipped task and on a list of units a user may write; the
units pint converts other than by one multiplication (dBm, Np) are never kept; a run that meets only
known units imports no pint; a memo that is garbage, foreign, of another pint or in a folder that
cannot be written changes no value.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pint
import pytest

from codesign import units, units_memo

ROOT = Path(__file__).resolve().parents[1]
TASKS = sorted((ROOT / "problems").glob("*.yaml"))

# (text, dimension) a user may write, with pint's own target unit for the dimension's SI value.
WRITTEN = [
    ("20 MPa", "pressure"), ("3000 psi", "pressure"), ("207 bar", "pressure"), ("1.5 GPa", "pressure"),
    ("9.7 L/min", "flow"), ("2.5 gal/min", "flow"), ("1.6e-4 m^3/s", "flow"), ("160 cm³/s", "flow"),
    ("315 kN/m", "stiffness"), ("1800 lbf/inch", "stiffness"), ("0.3 N/mm", "stiffness"),
    ("2000 N", "force"), ("450 lbf", "force"), ("2 kilonewton", "force"), ("0.5 m/s", "speed"),
    ("20 in/s", "speed"), ("1.29 cm^2", "area"), ("0.2 in^2", "area"), ("1.6 um", "length"), ("1.6 µm", "length"),
    ("3 mm", "length"), ("20 Hz", "frequency"), ("125 rad/s", "frequency"), ("600 rpm", "frequency"),
    ("1 kHz", "frequency"), ("2.5 ms", "time"), ("0.1 s", "time"), ("10 mA", "current"), ("1 kW", "power"),
    ("2 hp", "power"), ("1.5 kg", "mass"), ("3 lb", "mass"), ("10 cm^3", "volume"), ("1 L", "volume"),
    ("45 deg", "angle"), ("0.7 rad", "angle"), ("5 %", "dimensionless"), ("5 percent", "dimensionless"),
    ("-2.5e-3 N", "force"), ("1e999 N", "force"),
]
# pint converts these by more than a multiplication: never kept.
NOT_KEPT = [("10 dBm", "power"), ("1 Np", "dimensionless")]
_TARGET = {"dimensionless": "", "angle": "deg", "frequency": "1/s"}


@pytest.fixture(scope="module")
def ureg():
    return pint.UnitRegistry()


def _pint(ureg, text, dimension):
    """The value as pint gives it, the conversion written out (frequencies: Hz counts cycles)."""
    number, unit = text.split(" ", 1)
    q = ureg.Quantity(float(number), ureg.parse_units(unit))
    dim = units.DIMENSIONS[dimension]
    value = float(q.to(_TARGET.get(dimension, dim.pint_dim)).magnitude)
    if dimension == "frequency" and "radian" not in dict(q.to_base_units()._units):
        value = 2.0 * math.pi * value
    return value


@pytest.fixture
def fresh_memo(tmp_path, monkeypatch):
    """The memo as a fresh process finds it, with the user cache folder in ``tmp_path``."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(units_memo, "_entries", None)
    monkeypatch.setattr(units_memo, "_new", {})
    monkeypatch.setattr(units_memo, "_registered", True)  # saved by the tests, not at the test run's exit
    return tmp_path / "cache" / "codesign" / "units.json"


def _same(a: float, b: float) -> bool:
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b) or (math.isnan(a) and math.isnan(b))


def test_written_units_kept_give_pints_values_bit_for_bit(fresh_memo, ureg):
    asked = {t: units.parse_quantity(t, d) for t, d in WRITTEN}  # pint asked, the answers kept
    units_memo.save()
    assert fresh_memo.is_file()
    units_memo._entries, units_memo._new = None, {}  # a new run: the answers read back from the file
    kept = {t: units.parse_quantity(t, d) for t, d in WRITTEN}
    for text, dimension in WRITTEN:
        direct = _pint(ureg, text, dimension)
        assert _same(asked[text], direct) and _same(kept[text], direct), (text, asked[text], kept[text], direct)
        unit = units._split(text, units.DIMENSIONS[dimension])[1]
        assert units_memo.get(f"{dimension}|{unit}") is not None, text
    # Other numbers in a kept unit: still pint's value.
    for number in (1.0, 3.3, 7e-7, 123456.789, 0.1):
        for unit, dimension in (("L/min", "flow"), ("psi", "pressure"), ("rpm", "frequency"), ("kN/m", "stiffness")):
            text = f"{number!r} {unit}"
            assert _same(units.parse_quantity(text, dimension), _pint(ureg, text, dimension)), text


def test_shown_units_kept_give_pints_text(fresh_memo):
    cases = [(1234.5, "stiffness", None), (2 * math.pi * 100.0, "frequency", None), (100.0, "frequency", "rad/s"),
             (2 * math.pi * 5.0, "frequency", "rpm"), (3e-4, "area", None), (1e-4, "flow", "L/min"),
             (2e7, "pressure", "bar"), (2.0, "pressure", "psi"), (0.0123, "time", None)]
    asked = [units.format_quantity(*c) for c in cases]
    units_memo.save()
    units_memo._entries, units_memo._new = None, {}
    kept = [units.format_quantity(*c) for c in cases]
    assert asked == kept
    assert all(units_memo.get(f"show|{d}|{u or units._DEFAULT_DISPLAY[d]}") is not None for _, d, u in cases)


def test_units_pint_converts_otherwise_are_not_kept(fresh_memo, ureg):
    for text, dimension in NOT_KEPT:
        value = units.parse_quantity(text, dimension)
        number, unit = text.split(" ", 1)
        assert value == pytest.approx(float(ureg.Quantity(float(number), unit).to(
            _TARGET.get(dimension, units.DIMENSIONS[dimension].pint_dim)).magnitude), rel=1e-15)
        assert units_memo.get(f"{dimension}|{unit}") is None
        assert units.parse_quantity(text, dimension) == value  # asked of pint again: the same


def test_an_error_is_pints_and_not_kept(fresh_memo):
    units.parse_quantity("20 MPa", "pressure")
    for text, dimension in (("20 MPa", "force"), ("3 furlongs_per_fortnight", "speed"), ("20 Hz", "time")):
        with pytest.raises(units.QuantityError) as first:
            units.parse_quantity(text, dimension)
        with pytest.raises(units.QuantityError) as again:
            units.parse_quantity(text, dimension)
        assert str(first.value) == str(again.value)
        assert units_memo.get(f"{dimension}|{text.split(' ', 1)[1]}") is None


_PARSE = """
import json, sys
from codesign import load_problem
out = {}
for path in json.loads(sys.argv[1]):
    p = load_problem(path)
    out[path] = {"parameters": [[q.name, q.lower.hex(), q.upper.hex()] for q in p.parameters],
                 "requirements": [[r.name, float(r.required).hex()] for r in p.requirements]}
print(json.dumps({"tasks": out, "pint": "pint" in sys.modules}))
"""


def _parsed(cache_home: Path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(cache_home))
    proc = subprocess.run([sys.executable, "-c", _PARSE, json.dumps([str(t) for t in TASKS])], capture_output=True,
                          text=True, check=False, cwd=ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_every_task_parses_the_same_with_and_without_the_memo(tmp_path):
    first = _parsed(tmp_path / "c")  # pint asked; the memo written at exit
    memo = tmp_path / "c" / "codesign" / "units.json"
    assert first["pint"] and memo.is_file()
    again = _parsed(tmp_path / "c")  # every unit known: pint not imported
    assert not again["pint"]
    blocked = tmp_path / "a_file"  # a cache folder that cannot be made (below a file)
    blocked.write_text("not a folder\n")
    unwritable = _parsed(blocked)
    assert unwritable["pint"]
    good = memo.read_text(encoding="utf-8")
    data = json.loads(good)
    variants = {
        "garbage": "garbage\n",
        "truncated": good[: len(good) // 2],
        "another pint": json.dumps({**data, "stamp": data["stamp"][:-1] + [data["stamp"][-1] + 1]}),
        "wrong types": json.dumps({**data, "entries": {k: ["1e3", False] for k in data["entries"]}}),
        "zero factors": json.dumps({**data, "entries": {k: [0.0, False] for k in data["entries"]}}),
        "not an object": "[1, 2, 3]\n",
        # well-formed but edited by hand: each factor doubled (or angular flipped), its digest kept
        "edited factors": json.dumps({**data, "entries": {k: [2.0 * v[0], v[1], v[2]]
                                                          for k, v in data["entries"].items()}}),
        "edited angular": json.dumps({**data, "entries": {k: [v[0], not v[1], v[2]]
                                                          for k, v in data["entries"].items()}}),
        "no digests": json.dumps({**data, "entries": {k: v[:2] for k, v in data["entries"].items()}}),
    }
    for name, text in variants.items():
        memo.write_text(text, encoding="utf-8")
        got = _parsed(tmp_path / "c")
        assert got["pint"], name  # the memo ignored: pint asked again...
        assert got["tasks"] == first["tasks"], name  # ...and the same values
        assert json.loads(memo.read_text(encoding="utf-8"))["stamp"] == data["stamp"], name  # written anew
    assert again["tasks"] == first["tasks"] == unwritable["tasks"]
