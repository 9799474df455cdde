"""Task files: units, defaults, and every kind of bad file refused with its one line."""

import fnmatch
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from codesign import SpecError, load_problem, parse_problem

GOOD = {
    "name": "t",
    "requirements": {"force": "2000 N", "impedance": {"max": "30 kN/m", "up_to": "3 Hz"}},
    "design": {
        "supply_pressure": "20 MPa",
        "valve_rated_flow": "9.7 L/min",
        "valve_bandwidth": "107 Hz",
        "sensor_resolution": "1.6 um",
        "spring_rate": {"min": "20 kN/m", "max": "2 MN/m"},
        "piston_area": {"min": "0.5 cm^2", "max": "5 cm^2"},
        "kappa": {"min": 0.1, "max": 100},
        "I": {"min": 0.01, "max": 10},
    },
}


def _with(path: str, value):
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    keys = path.split(".")
    node = data
    for key in keys[:-1]:
        node = node.setdefault(key, {})
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


_DELETE = object()


def test_units_are_converted_to_si():
    p = parse_problem(GOOD)
    assert math.isclose(p.parameter("supply_pressure").value, 20e6)
    assert math.isclose(p.parameter("valve_rated_flow").value, 9.7e-3 / 60)
    assert math.isclose(p.parameter("valve_time_constant").value, 1 / (2 * math.pi * 107))
    assert math.isclose(p.parameter("sensor_resolution").value, 1.6e-6)
    assert (p.parameter("spring_rate").lower, p.parameter("spring_rate").upper) == (20e3, 2e6)
    assert math.isclose(p.parameter("piston_area").upper, 5e-4)
    imp = p.requirement("impedance")
    assert (imp.required, imp.band) == (30e3, 2 * math.pi * 3)
    # Defaults the task file left out.
    assert p.requirement("phase_margin").required == 45.0 and p.requirement("phase_margin").default
    assert p.requirement("resonance_peak").required == 3.0


@pytest.mark.parametrize("written,expected", [
    ("20 Hz", 2 * math.pi * 20),
    ("0.02 kHz", 2 * math.pi * 20),
    ("125.66 rad/s", 125.66),
    ("1200 rpm", 1200 * 2 * math.pi / 60),
])
def test_frequencies_are_angular(written, expected):
    p = parse_problem(_with("requirements.large_force_bandwidth", written))
    assert math.isclose(p.requirement("large_force_bandwidth").required, expected, rel_tol=1e-12)


def test_valve_time_constant_and_angles_and_decibels():
    data = _with("design.valve_bandwidth", _DELETE)
    data["design"]["valve_time_constant"] = "1.5 ms"
    data["requirements"]["phase_margin"] = "0.5 rad"
    data["requirements"]["resonance_peak"] = "2 dB"
    p = parse_problem(data)
    assert math.isclose(p.parameter("valve_time_constant").value, 1.5e-3)
    assert math.isclose(p.requirement("phase_margin").required, math.degrees(0.5))
    assert p.requirement("resonance_peak").required == 2.0


def test_problem_is_frozen():
    p = parse_problem(GOOD)
    with pytest.raises(AttributeError):
        p.name = "x"


BAD = [
    ("unknown top-level key", _with("colour", "red"),
     "F: colour: unknown key (expected one of: name, catalog, requirements, design, objective, pareto, baseline, tolerances, robust)"),
    ("unknown requirement", _with("requirements.torque", "3 N"),
     "F: requirements.torque: unknown key (expected one of: force, speed, power, large_force_bandwidth, "
     "force_bandwidth, impedance, force_resolution, spring_travel, phase_margin, resonance_peak, gain_margin, passive, duty_cycle)"),
    ("wrong dimension", _with("requirements.impedance.max", "30 MPa"),
     "F: requirements.impedance.max: expected a stiffness (N/m), got '30 MPa'"),
    ("unknown unit", _with("design.supply_pressure", "20 bananas"),
     "F: design.supply_pressure: expected a pressure (Pa), got '20 bananas'"),
    ("not a number", _with("requirements.force", [1, 2]),
     "F: requirements.force: expected a force (N), got '[1, 2]'"),
    ("negative", _with("requirements.force", "-5 N"),
     "F: requirements.force: expected a positive force, got '-5 N'"),
    ("zero", _with("design.spring_rate", "0 N/m"),
     "F: design.spring_rate: expected a positive stiffness, got '0 N/m'"),
    ("infinite", _with("design.kappa", float("inf")),
     "F: design.kappa: expected a finite number, got 'inf'"),
    ("nan", _with("design.I", {"min": float("nan"), "max": 3}),
     "F: design.I.min: expected a finite number, got 'nan'"),
    ("min above max", _with("design.spring_rate", {"min": "2 MN/m", "max": "20 kN/m"}),
     "F: design.spring_rate: min (2 MN/m) is greater than max (20 kN/m)"),
    ("range without max", _with("design.piston_area", {"min": "1 cm^2"}),
     "F: design.piston_area.max: missing (a range needs both min and max)"),
    ("range with a stray key", _with("design.piston_area", {"min": "1 cm^2", "max": "2 cm^2", "mean": 1}),
     "F: design.piston_area.mean: unknown key (expected min and max)"),
    ("power without speed", _with("requirements.power", {"force": "2000 N"}),
     "F: requirements.power.speed: missing (required)"),
    ("power without force", _with("requirements.power", {"speed": "0.5 m/s"}),
     "F: requirements.power.force: missing (required)"),
    ("missing design key", _with("design.piston_area", _DELETE),
     "F: design.piston_area: missing (required)"),
    ("missing design", _with("design", _DELETE), "F: design: missing (required)"),
    ("section not a mapping", _with("requirements", "fast"),
     "F: requirements: expected a mapping, got 'fast'"),
    ("both valve forms", _with("design.valve_time_constant", "1 ms"),
     "F: design.valve_bandwidth: give exactly one of valve_bandwidth and valve_time_constant"),
    ("no valve dynamics", _with("design.valve_bandwidth", _DELETE),
     "F: design.valve_bandwidth: give exactly one of valve_bandwidth and valve_time_constant"),
    ("resolution without sensor", _with("design.sensor_resolution", _DELETE) | {
        "requirements": {"force_resolution": "1 N"}},
     "F: design.sensor_resolution: missing (requirements.force_resolution needs it)"),
    ("weight on an absent requirement", _with("objective", {"weights": {"speed": 1}}),
     "F: objective.weights.speed: not a requirement of this task (expected one of: force, impedance, "
     "phase_margin, resonance_peak)"),
    ("non-positive weight", _with("objective", {"weights": {"force": 0}}),
     "F: objective.weights.force: expected a positive number, got '0'"),
    ("one pareto objective", _with("pareto", {"objectives": ["impedance"]}),
     "F: pareto.objectives: expected two or three different objectives, got ['impedance']"),
    ("unknown pareto objective", _with("pareto", {"objectives": ["impedance", "mass"]}),
     "F: pareto.objectives: unknown objective 'mass' (expected some of: large_force_bandwidth, impedance, "
     "hydraulic_power, force_bandwidth, duty_mean_power)"),
    ("bare-number angle", _with("requirements.phase_margin", 45),
     "F: requirements.phase_margin: expected an angle with units, e.g. '45 deg', got '45'"),
    ("bare-number frequency", _with("requirements.large_force_bandwidth", 20),
     "F: requirements.large_force_bandwidth: expected a frequency with units, e.g. '20 Hz' "
     "(Hz and rad/s differ by 2 pi), got '20'"),
    ("bare-number pressure", _with("design.supply_pressure", 20),
     "F: design.supply_pressure: expected a pressure with units, e.g. '20 MPa', got '20'"),
    ("bare-number stiffness bound", _with("design.spring_rate", {"min": 20, "max": "2 MN/m"}),
     "F: design.spring_rate.min: expected a stiffness with units, e.g. '20 kN/m', got '20'"),
]


@pytest.mark.parametrize("label,data,line", BAD, ids=[b[0] for b in BAD])
def test_bad_task_files_are_refused_with_one_line(label, data, line):
    with pytest.raises(SpecError) as info:
        parse_problem(data, source="F")
    assert info.value.lines() == [line]


def test_a_key_written_without_a_value_is_refused_not_dropped(tmp_path, monkeypatch, capsys):
    """``force:`` alone, ``speed: ~``, ``spring_rate: null`` and an empty list item read as YAML null:
    left to the schema's optional fields they would read as absent (a requirement dropped without a
    word).  Each is named in file order, deleting offered only where the key may be left out, beside
    every other error of the file (an unknown key written empty is an unknown key); exit 2, nothing
    written.  Deleting the optional ones and filling the others is accepted."""
    from codesign.cli import main

    text = ("requirements:\n  force:\n  speed: ~\n  impedance: {max: 30 kN/m, up_to: 3 Hz}\n"
            "  large_force_bandwidth: {min: 20 Hz, force_range: [0 N, ~]}\n  phase_margin: 45\n"
            "design:\n  supply_pressure: null\n  valve_rated_flow: 9.7 L/min\n  valve_bandwidth: 107 Hz\n"
            "  spring_rate: null\n  piston_area: {min: 0.5 cm^2, max: 5 cm^2}\n  kappa: {min: 0.1, max: 100}\n"
            "  I: {min: 0.01, max: 10}\n  extra:\n")
    (tmp_path / "P.yaml").write_text(text)
    monkeypatch.chdir(tmp_path)
    code = main(["solve", "P.yaml", "-o", "out"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and not (tmp_path / "out").exists()
    optional = "no value (empty, ~ or null): give one, or delete the key to leave it out"
    required = "no value (empty, ~ or null): give one"
    lines = err.splitlines()
    assert lines[:5] == ["P.yaml: requirements.force: " + optional, "P.yaml: requirements.speed: " + optional,
                         "P.yaml: requirements.large_force_bandwidth.force_range[1]: " + required,
                         "P.yaml: design.supply_pressure: " + required, "P.yaml: design.spring_rate: " + optional]
    assert lines[5] == "P.yaml: requirements.phase_margin: expected an angle with units, e.g. '45 deg', got '45'"
    assert lines[6].startswith("P.yaml: design.extra: unknown key (expected one of: supply_pressure, ")
    assert len(lines) == 7
    kept = "".join(line + "\n" for line in text.splitlines()
                   if not line.startswith(("  force:", "  speed:", "  extra:", "  phase_margin:")))
    kept = kept.replace("[0 N, ~]", "[0 N, 2000 N]").replace("supply_pressure: null", "supply_pressure: 20 MPa")
    (tmp_path / "P.yaml").write_text(kept.replace("spring_rate: null", "spring_rate: {min: 20 kN/m, max: 2 MN/m}"))
    assert main(["validate", "P.yaml"]) == 0, capsys.readouterr().err
    assert [r.name for r in load_problem(tmp_path / "P.yaml").requirements if r.name in ("force", "speed")] == []


@pytest.mark.parametrize("path,optional", [
    ("design.valve_bandwidth", False),  # one of two alternatives: deleting it leaves neither
    ("design.spring_rate", False),  # or a spring block instead
    ("design.sensor_resolution", False),  # requirements.force_resolution needs it
    ("design.kappa.min", False),  # a range needs both ends
    ("requirements.force", True),
    ("requirements.phase_margin", True),  # a default requirement: deleted, its default applies
])
def test_deleting_an_empty_key_is_offered_only_where_the_file_then_reads(path, optional):
    data = yaml.safe_load(Path("problems/mit_leglab_prototype.yaml").read_text(encoding="utf-8"))
    *parents, key = path.split(".")
    node = data
    for part in parents:
        node = node[part]
    node[key] = None
    with pytest.raises(SpecError) as info:
        parse_problem(data, source="F")
    hint = ", or delete the key to leave it out" if optional else ""
    assert info.value.lines() == [f"F: {path}: no value (empty, ~ or null): give one{hint}"]
    del node[key]  # what the hint offers, or not
    if optional:
        parse_problem(data, source="F")
    else:
        with pytest.raises(SpecError):
            parse_problem(data, source="F")


@pytest.mark.parametrize("section,key", [("pareto", "points"), ("robust", "samples"), ("robust", "seed"),
                                         ("robust", "target"), ("catalog", "max_in_parallel")])
def test_a_yaml_boolean_is_not_a_count(section, key):
    # pydantic would read true as 1 and false as 0: `max_in_parallel: true` passed as one spring.
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    data[section] = {key: False}
    with pytest.raises(SpecError) as info:
        parse_problem(data, source="F")
    what = "a number" if key == "target" else "a whole number"
    assert info.value.lines() == [f"F: {section}.{key}: expected {what}, got 'false'"]


def test_a_key_yaml_reads_as_null_or_a_number_is_named_by_its_section(tmp_path):
    path = tmp_path / "k.yaml"
    path.write_text(yaml.safe_dump(GOOD).replace("requirements:\n", "requirements:\n  ~: 5\n  1: 2\n"))
    with pytest.raises(SpecError) as info:
        load_problem(path)
    assert info.value.lines() == [f"{path}: requirements: a key written as 'null' (expected a name)",
                                  f"{path}: requirements: a key written as '1' (expected a name)"]


def test_a_yaml_boolean_is_echoed_as_written():
    # YAML 1.2 reads `true` as a boolean; the message quotes the file's spelling, not Python's.
    with pytest.raises(SpecError) as info:
        parse_problem(_with("requirements.force", True), source="F")
    assert info.value.lines() == ["F: requirements.force: expected a force (N), got 'true'"]


def test_the_schema_offers_no_null_the_reader_refuses():
    from codesign.spec import task_file_schema

    def walk(node):
        if isinstance(node, dict):
            assert node.get("type") != "null" and not ("default" in node and node["default"] is None), node
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    schema = task_file_schema()
    walk(schema)
    # The optional fields keep the types they had beside null: a requirement is still a string or a mapping.
    force = schema["$defs"][schema["properties"]["requirements"]["$ref"].split("/")[-1]]["properties"]["force"]
    assert "string" in json.dumps(force)


def test_every_error_of_a_file_is_reported():
    data = _with("requirements.force", "3 kg")
    data["design"]["spring_rate"] = "stiff"
    data["extra"] = 1
    with pytest.raises(SpecError) as info:
        parse_problem(data, source="F")
    assert len(info.value.lines()) == 3


FILE_CASES = [
    ("empty", "", "P.yaml: the file is empty (expected a mapping with requirements and design)"),
    ("comment only", "# nothing\n", "P.yaml: the file is empty (expected a mapping with requirements and design)"),
    ("a list", "- 1\n- 2\n", "P.yaml: expected a mapping at the top level, got a list"),
    ("a scalar", "hello\n", "P.yaml: expected a mapping at the top level, got a str"),
    ("malformed", "name: x\nrequirements: {force: 2000 N\n",
     # libyaml words it "did not find expected ',' or '}'", PyYAML "expected ',' or '}', but got ..."
     "P.yaml: line 3, column 1: malformed YAML (*expected ',' or '}'*)"),
]


@pytest.mark.parametrize("label,text,line", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_files_on_the_command_line(tmp_path, monkeypatch, capsys, label, text, line):
    # the command's entry point in-process (a Python start and the imports saved per case; the
    # real subprocess runs are the two tests below and tests/test_cli.py)
    from codesign.cli import main

    path = tmp_path / "P.yaml"
    path.write_text(text)
    monkeypatch.chdir(tmp_path)
    code = main(["validate", "P.yaml"])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    assert len(err.splitlines()) == 1
    assert fnmatch.fnmatchcase(err.splitlines()[0], line)


def test_missing_file(tmp_path):
    with pytest.raises(SpecError) as info:
        load_problem(tmp_path / "nope.yaml")
    assert info.value.lines() == [f"{tmp_path / 'nope.yaml'}: no such file"]


def test_cli_prints_each_error_and_no_traceback(tmp_path):
    data = _with("requirements.impedance.max", "30 MPa")
    data["design"]["kappa"] = -1
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, "-m", "codesign.cli", "analyze", str(path), "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [
        f"{path}: requirements.impedance.max: expected a stiffness (N/m), got '30 MPa'",
        f"{path}: design.kappa: expected a positive number, got '-1'",
    ]
    assert "Traceback" not in proc.stderr


def test_analyze_needs_a_value_for_each_free_parameter(tmp_path):
    path = tmp_path / "free.yaml"
    path.write_text(yaml.safe_dump(GOOD | {"baseline": {"spring_rate": "315 kN/m", "kappa": 2, "I": 0.3}}))
    proc = subprocess.run([sys.executable, "-m", "codesign.cli", "analyze", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"{path}: baseline.piston_area: missing (design.piston_area is a range, so analyze needs a value)"]


def test_shipped_problems_validate(capsys):
    from codesign.cli import main

    paths = sorted(Path("problems").glob("*.yaml"))
    assert paths
    for path in paths:
        code = main(["validate", str(path)])
        out, err = capsys.readouterr()
        assert (code, out) == (0, "ok\n"), err


def test_json_schema_knows_every_section():
    from codesign.spec import task_file_schema

    schema = task_file_schema()
    assert set(schema["properties"]) == {"name", "catalog", "requirements", "design", "objective", "pareto",
                                         "baseline", "tolerances", "robust"}
    assert schema["additionalProperties"] is False


# ---------------------------------------------------------------------------
# Reading (issue 11): YAML 1.2 scalars, units required, spans; default weights (issue 12).
# ---------------------------------------------------------------------------


def test_yaml_is_read_with_1_2_scalars(tmp_path):
    from codesign.spec import read_yaml

    path = tmp_path / "s.yaml"
    path.write_text("a: 017\nb: 1e3\nc: yes\nd: 0o17\ne: 190:20:30\nf: 2001-12-14\ng: -.inf\nh: ~\ni: true\n"
                    "j: off\nk: 0x1f\nl: 1_000\nm: .5\n")
    # Expected values from the YAML 1.2 core schema (decimal only), not from the reader.
    assert read_yaml(path) == {"a": 17, "b": 1000.0, "c": "yes", "d": "0o17", "e": "190:20:30", "f": "2001-12-14",
                               "g": -math.inf, "h": None, "i": True, "j": "off", "k": "0x1f", "l": "1_000",
                               "m": 0.5}


def test_merge_keys_are_not_yaml_1_2(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("base: &b {x: 1}\nother:\n  <<: *b\n")
    from codesign.spec import read_yaml

    # In YAML 1.2 "<<" is an ordinary key, so the alias is its value, not merged in.
    assert read_yaml(path) == {"base": {"x": 1}, "other": {"<<": {"x": 1}}}


@pytest.mark.parametrize("written,dimension,expected", [
    ("2 kN", "force", 2000.0),
    ("1.5e+3 N", "force", 1500.0),
    ("1.29 cm^2", "area", 1.29e-4),
    ("1.29 cm²", "area", 1.29e-4),
    ("1.29 cm**2", "area", 1.29e-4),
    ("9.7 L/min", "flow", 9.7e-3 / 60),
    ("35 N/mm", "stiffness", 35e3),
    ("1.6 um", "length", 1.6e-6),
    ("1.6 µm", "length", 1.6e-6),
    ("1200 rpm", "frequency", 1200 * 2 * math.pi / 60),
    ("10 1/s", "frequency", 2 * math.pi * 10),
    ("45 deg", "angle", 45.0),
    ("3 dB", "decibel", 3.0),
    (2, "dimensionless", 2.0),
    ("0.3", "dimensionless", 0.3),
])
def test_quantities_with_units(written, dimension, expected):
    from codesign.units import parse_quantity

    assert math.isclose(parse_quantity(written, dimension), expected, rel_tol=1e-12)


@pytest.mark.parametrize("written,dimension", [
    ("10**10**10 N", "force"), ("2*3 N", "force"), ("2000", "force"), (2000, "force"), ("3", "decibel"),
    ("(2000) N", "force"), ("2000 N; import os", "force"), ("2000 N/", "force"), ("1e1234 N", "force"),
    ("2,000 N", "force"), ("9" * 100_000 + " N", "force"), ("2 kN", "dimensionless"), ("3 rad", "dimensionless"),
    ("20 Hz", "angle"), (True, "dimensionless"), ("0x10", "dimensionless"),
])
def test_values_that_are_not_quantities(written, dimension):
    from codesign.units import QuantityError, parse_quantity

    with pytest.raises(QuantityError):
        parse_quantity(written, dimension)


@pytest.mark.parametrize("path,value,accepted", [
    ("requirements.force", "1 GN", True),
    ("requirements.force", "1.01 GN", False),
    ("requirements.force", "1 uN", True),
    ("requirements.force", "0.9 uN", False),
    ("design.spring_rate", "1 N/m", True),
    ("design.spring_rate", "0.5 N/m", False),
    ("design.spring_rate", "1e13 N/m", False),
    ("requirements.phase_margin", "179.9 deg", True),
    ("requirements.phase_margin", "180 deg", False),
    ("requirements.phase_margin", "0.01 deg", True),
    ("requirements.phase_margin", "0 deg", False),
    ("requirements.resonance_peak", "0 dB", True),
    ("requirements.resonance_peak", "-1 dB", False),
    ("requirements.resonance_peak", "101 dB", False),
    ("design.kappa", 1e6, True),
    ("design.kappa", 2e6, False),
    ("design.I", {"min": 1e-7, "max": 1}, False),
    ("design.supply_pressure", "20 GPa", False),
    ("design.piston_area", "5e-324 m^2", False),
    ("objective", {"weights": {"force": 1e3, "impedance": 1e-3}}, True),
    ("objective", {"weights": {"force": 1e4}}, False),
    ("objective", {"weights": {"force": 1e-308}}, False),
])
def test_every_value_is_held_to_its_span(path, value, accepted):
    data = _with(path, value)
    if accepted:
        parse_problem(data)
    else:
        with pytest.raises(SpecError) as info:
            parse_problem(data, source="F")
        (line,) = info.value.lines()
        assert line.startswith(f"F: {path}")


def test_the_schema_states_units_and_spans():
    from codesign.spec import task_file_schema

    text = json.dumps(task_file_schema())
    assert "from 1 N/m to 1e12 N/m" in text and "above 0 deg and below 180 deg" in text
    assert "a number in SI units" not in text


def test_default_weights_leave_out_the_loop_shape():
    data = _with("requirements.phase_margin", "50 deg")
    data["requirements"]["resonance_peak"] = "2 dB"
    p = parse_problem(data)
    # DESIGN.md: every stated requirement but phase_margin, resonance_peak, gain_margin, passive.
    assert dict(p.weights) == {"force": 1.0, "impedance": 1.0}
    only_loop = parse_problem(_with("requirements", {"phase_margin": "50 deg"}))
    assert set(dict(only_loop.weights)) == {"phase_margin", "resonance_peak"}


def test_one_line_per_error_whatever_the_value_holds():
    data = _with("requirements.force", "20\n00 \x1b[31mN")
    data["name"] = "a\u202eb"
    with pytest.raises(SpecError) as info:
        parse_problem(data, source="F\nG")
    lines = info.value.lines()
    assert len(lines) == 2 and len(str(info.value).splitlines()) == 2
    assert all(ch.isprintable() for line in lines for ch in line)
