"""Hostile and mistaken task files (issue 11, reading side): each refused in one line, fast.

Every case runs ``codesign validate`` under a timeout guard and checks what the user
sees: exit 2, nothing on stdout, exactly one stderr line per error, each naming the
file and the field, no traceback, no control character reaching the terminal.  The
cases that once hung, ran out of memory or blew the stack run ``python -m codesign
validate`` in a fresh subprocess, as a user would (``fresh=True``); the others call the
same entry point in-process (``codesign.cli.main``, which the command runs), with
stdout and stderr captured and any warning counted as a line, which checks the same
and saves a Python start and the imports per case.  The CPU time is measured (the
run's own work, not the machine's load) and printed with ``-s``; only a generous bound
is asserted.

The expected lines are written from the task file and DESIGN.md, not from the
code's output: the field's dotted path, the line the duplicate is on, the unit
the value needs.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import random
import resource
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import independent as ind
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PROTOTYPE = (ROOT / "problems" / "mit_leglab_prototype.yaml").read_text(encoding="utf-8")
WEIGHTS = "weights: {large_force_bandwidth: 1, impedance: 1, power: 1}"
BASELINE = "baseline: {spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}"

#: A timeout guard only: the old code ran past 90 s on several of these.
GUARD = 20.0
#: CPU seconds the child may use, importing Python and codesign included (~0.5 s).
CPU_BOUND = 5.0


def _replace(old: str, new: str, text: str = PROTOTYPE) -> str:
    assert old in text, old  # the fixture itself must still say what the case edits
    return text.replace(old, new, 1)


def _laughs(levels: int = 9) -> str:
    """A billion-laughs alias list: 9 levels of 9 aliases each stand for 9**9 ≈ 3.9e8 values."""
    rows = ["&l0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    rows += [f"&l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, levels)]
    return rows


def _in_process(args: list[str], cwd: Path) -> tuple[subprocess.CompletedProcess, float, float]:
    """``codesign ARGS`` through the command's entry point in this process, as ``_validate`` gives it."""
    import warnings

    from codesign.cli import main

    def hung(signum, frame):
        raise TimeoutError(f"codesign {' '.join(args)} ran past {GUARD} s")

    out, err = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, hung)
    here = os.getcwd()
    start, cpu0 = time.perf_counter(), time.process_time()
    signal.alarm(int(GUARD))
    try:
        os.chdir(cwd)
        with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            warnings.simplefilter("always")
            try:
                code = main(args)
            except SystemExit as exc:  # argparse's own exits
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(here)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    # a warning is one more line on a user's terminal
    stderr = err.getvalue() + "".join(f"warning: {w.message}\n" for w in caught)
    return subprocess.CompletedProcess(["codesign", *args], code, out.getvalue(), stderr), wall, cpu


def _validate(path: Path, cwd: Path, fresh: bool = False) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run validate on ``path`` (in a fresh ``python -m codesign`` if ``fresh``); the run, its wall
    time and its CPU time."""
    if not fresh:
        return _in_process(["validate", str(path)], cwd)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "codesign", "validate", str(path)], cwd=cwd,
                          capture_output=True, text=True, timeout=GUARD, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc, wall, cpu


def _refused(path: Path, cwd: Path, *fields: str, fresh: bool = False) -> list[str]:
    """Assert validate refuses ``path`` with one line per expected field; the lines."""
    proc, wall, cpu = _validate(path, cwd, fresh)
    print(f"{path.name}: exit {proc.returncode}, {wall:.2f} s wall, {cpu:.2f} s CPU")
    lines = proc.stderr.splitlines()
    assert "Traceback" not in proc.stderr
    assert "\x1b" not in proc.stderr and "\r" not in proc.stderr
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert len(lines) == len(fields), lines
    for line, field in zip(lines, fields, strict=True):
        assert line.startswith(f"{path}: "), line
        assert field in line, (field, line)
    assert cpu < CPU_BOUND
    return lines


def _task(tmp_path: Path, text: str, name: str = "task.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# Silent misreadings: each was accepted and read as something else.
# ---------------------------------------------------------------------------


def test_a_key_given_twice_is_named_with_both_lines(tmp_path):
    text = _replace("  spring_rate: {min: 20 kN/m, max: 2 MN/m}",
                    "  spring_rate: {min: 20 kN/m, max: 2 MN/m}\n  spring_rate: 1 MN/m")
    first = _line_of(text, "  spring_rate: {min")
    (line,) = _refused(_task(tmp_path, text), tmp_path, "design.spring_rate")
    assert f"line {first + 1}" in line and f"line {first}" in line


def _line_of(text: str, start: str) -> int:
    return next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith(start))


def test_duplicates_are_found_at_every_depth(tmp_path):
    text = _replace("  impedance: {max: 10 kN/m, up_to: 3 Hz}", "  impedance: {max: 10 kN/m, up_to: 3 Hz, max: 1 kN/m}")
    text = _replace("pareto: {", "name: again\npareto: {", text)
    lines = _refused(_task(tmp_path, text), tmp_path, "requirements.impedance.max", "name")
    assert f"line {_line_of(text, '  impedance:')}" in lines[0]
    assert f"line {_line_of(text, 'name: again')}" in lines[1]


def test_a_catalog_with_a_part_field_twice_is_refused(tmp_path):
    (tmp_path / "catalogs").mkdir()
    springs = (ROOT / "problems" / "catalogs" / "die_springs_iso10243.yaml").read_text(encoding="utf-8")
    springs = _replace("rate: 70 N/mm,", "rate: 70 N/mm, rate: 7 N/mm,", springs)
    (tmp_path / "catalogs" / "springs.yaml").write_text(springs, encoding="utf-8")
    task = (ROOT / "problems" / "mit_leglab_parts.yaml").read_text(encoding="utf-8")
    task = _replace("springs: catalogs/die_springs_iso10243.yaml", "springs: catalogs/springs.yaml", task)
    (tmp_path / "catalogs" / "servo_valves.yaml").write_text(
        (ROOT / "problems" / "catalogs" / "servo_valves.yaml").read_text(encoding="utf-8"), encoding="utf-8")
    path = _task(tmp_path, task)
    # validate reads the catalogs too, through the same reader; the line names the catalog.
    proc, _, _ = _validate(path, tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.splitlines()
    line_no = _line_of(springs, "  - {part: ISO10243-25x64-blue")
    assert line.startswith(f"{tmp_path / 'catalogs' / 'springs.yaml'}: springs[1].rate: duplicated key (line {line_no}")


def test_a_bare_number_for_a_frequency_is_refused_with_the_unit(tmp_path):
    text = _replace("large_force_bandwidth: 20 Hz", "large_force_bandwidth: 20")
    (line,) = _refused(_task(tmp_path, text), tmp_path, "requirements.large_force_bandwidth")
    assert "'20 Hz'" in line


def test_every_dimensional_value_needs_its_unit(tmp_path):
    text = PROTOTYPE
    for old, new in [("force: 2000 N ", "force: 2000 "), ("supply_pressure: 20 MPa", "supply_pressure: 20000000"),
                     ("up_to: 3 Hz", "up_to: 3"), ("min: 0.5 cm^2", "min: 0.00005"),
                     ("spring_rate: 315 kN/m,", "spring_rate: 315000,")]:
        text = _replace(old, new, text)
    # One line per error, in file order.
    _refused(_task(tmp_path, text), tmp_path, "requirements.force", "requirements.impedance.up_to",
             "design.supply_pressure", "design.piston_area.min", "baseline.spring_rate")


def test_yaml_1_1_base_60_is_not_a_number(tmp_path):
    # YAML 1.1 reads 190:20:30 as 190·3600 + 20·60 + 30 = 685230.
    text = _replace("force: 2000 N ", "force: 190:20:30 ")
    (line,) = _refused(_task(tmp_path, text), tmp_path, "requirements.force")
    assert "190:20:30" in line and "685230" not in line


@pytest.mark.parametrize("margin", ["1000 deg", "180 deg", "0 deg", "-5 deg", "4 rad"])
def test_a_phase_margin_outside_0_to_180_degrees_is_refused(tmp_path, margin):
    text = _replace("  force: 2000 N ", f"  phase_margin: {margin}\n  force: 2000 N ")
    _refused(_task(tmp_path, text), tmp_path, "requirements.phase_margin")


# ---------------------------------------------------------------------------
# Hangs and crashes: each took minutes, ran out of memory or ended in a traceback.
# ---------------------------------------------------------------------------


def test_billion_laughs_in_a_typed_field(tmp_path):
    text = _replace("  kappa: {min: 0.1, max: 100}", "  kappa: [" + ", ".join(_laughs()) + "]")
    _refused(_task(tmp_path, text), tmp_path, "design.kappa", fresh=True)


def test_billion_laughs_in_the_weights(tmp_path):
    text = _replace(WEIGHTS, "weights: {large_force_bandwidth: [" + ", ".join(_laughs()) + "], impedance: 1}")
    _refused(_task(tmp_path, text), tmp_path, "objective.weights.large_force_bandwidth", fresh=True)


def test_billion_laughs_in_the_name(tmp_path):
    text = _replace("name: MIT Leg Lab hydro-elastic prototype", "name: [" + ", ".join(_laughs()) + "]")
    _refused(_task(tmp_path, text), tmp_path, "name", fresh=True)


def test_an_alias_inside_its_own_anchor(tmp_path):
    text = _replace("name: MIT Leg Lab hydro-elastic prototype", "name: &n [1, *n]")
    _refused(_task(tmp_path, text), tmp_path, "name[1]", fresh=True)


def test_a_few_plain_aliases_still_work(tmp_path):
    text = _replace("  force: 2000 N ", "  force: &f 2000 N ")
    text = _replace("power: {force: 2000 N, speed: 0.5 m/s}", "power: {force: *f, speed: 0.5 m/s}", text)
    proc, _, _ = _validate(_task(tmp_path, text), tmp_path)
    assert (proc.returncode, proc.stdout) == (0, "ok\n"), proc.stderr


@pytest.mark.parametrize("value", ["'10**10**10 N'", "'2*3 N'", "'(2000) N'", "'2000 N**10**10'", "'1e99999 N'"])
def test_an_expression_is_not_evaluated(tmp_path, value):
    _refused(_task(tmp_path, _replace("force: 2000 N ", f"force: {value} ")), tmp_path, "requirements.force")


def test_a_hundred_thousand_nines(tmp_path):
    text = _replace("force: 2000 N ", "force: '" + "9" * 100_000 + " N' ")
    _refused(_task(tmp_path, text), tmp_path, "requirements.force")


def test_whole_numbers_beyond_any_float(tmp_path):
    # Bare whole numbers where a number is allowed; 10**309 is beyond any float.
    text = _replace("  kappa: {min: 0.1, max: 100}", "  kappa: 1" + "0" * 310)
    text = _replace("  I: {min: 0.01, max: 10}", "  I: {min: 1" + "0" * 400 + ", max: 1" + "0" * 5000 + "}", text)
    text = _replace("kappa: 2, I: 0.3}", "kappa: 2, I: 1" + "0" * 100_000 + "}", text)
    _refused(_task(tmp_path, text), tmp_path, "design.kappa", "design.I.min", "baseline.I")


def test_a_named_pipe_does_not_hang(tmp_path):
    fifo = tmp_path / "task.yaml"
    os.mkfifo(fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    _refused(fifo, tmp_path, "not a regular file", fresh=True)


def test_a_named_pipe_as_a_catalog_does_not_hang(tmp_path):
    os.mkfifo(tmp_path / "springs.yaml")
    text = _replace("name: MIT Leg Lab hydro-elastic prototype",
                    "name: MIT Leg Lab hydro-elastic prototype\ncatalog: {springs: springs.yaml}")
    _refused(_task(tmp_path, text), tmp_path, "catalog.springs", fresh=True)


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_dev_zero(tmp_path):
    _refused(Path("/dev/zero"), tmp_path, "not a regular file", fresh=True)


def test_a_folder(tmp_path):
    (tmp_path / "task.yaml").mkdir()
    _refused(tmp_path / "task.yaml", tmp_path, "not a regular file")


def test_a_50_mb_comment_file_is_refused_fast(tmp_path):
    path = tmp_path / "task.yaml"
    row = "# " + "x" * 98 + "\n"
    with path.open("w", encoding="utf-8") as f:
        f.write(PROTOTYPE)
        for _ in range(50):
            f.write(row * 10_000)
    assert path.stat().st_size > 50e6
    _refused(path, tmp_path, "bytes", fresh=True)


@pytest.mark.parametrize("depth", [400, 100_000])
def test_deep_nesting(tmp_path, depth):
    text = PROTOTYPE + "x: " + "[" * depth + "]" * depth + "\n"
    (line,) = _refused(_task(tmp_path, text), tmp_path, "line 29", fresh=True)
    assert "nest" in line  # ours, or libyaml's own limit of 1000 levels


def test_deep_nesting_of_mappings(tmp_path):
    text = PROTOTYPE + "".join("  " * i + f"k{i}:\n" for i in range(400)) + "  " * 400 + "v: 1\n"
    _refused(_task(tmp_path, text), tmp_path, "nested deeper", fresh=True)


def test_a_binary_file(tmp_path):
    path = tmp_path / "task.yaml"
    path.write_bytes(b"name: \xff\xfe\x00\x01\n")
    _refused(path, tmp_path, "UTF-8")


# ---------------------------------------------------------------------------
# Accepted by validate, then a crash in analyze or solve: now refused by validate.
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["1e-300", "1e300"])
def test_baseline_kappa_and_i_beyond_any_actuator(tmp_path, value):
    text = _replace(BASELINE, f"baseline: {{spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: {value}, "
                              f"I: {value}}}")
    path = _task(tmp_path, text)
    _refused(path, tmp_path, "baseline.kappa", "baseline.I")
    proc, _, _ = _in_process(["analyze", str(path)], tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "internal error" not in proc.stderr


def test_a_subnormal_piston_area(tmp_path):
    text = _replace("piston_area: 1.29 cm^2", "piston_area: 5e-324 m^2")  # the baseline's (Table I) area
    _refused(_task(tmp_path, text), tmp_path, "baseline.piston_area")


@pytest.mark.parametrize("weight", ["1e308", "1e-308", "1e-6"])  # 1e-6: ZeroDivisionError in the GP
def test_weights_beyond_any_preference(tmp_path, weight):
    text = _replace(WEIGHTS, f"weights: {{large_force_bandwidth: {weight}, impedance: 1, power: 1}}")
    _refused(_task(tmp_path, text), tmp_path, "objective.weights.large_force_bandwidth")


def test_a_baseline_whose_valve_ratio_breaks_the_model(tmp_path):
    # Each value alone is a real one; together V = 1/(τ_v ω_o) ≈ 7e12 (a 1 MHz valve on a
    # 0.9 rad/s actuator), where the unit-gain crossover cubic loses its positive root.
    text = _replace("valve_bandwidth: 107 Hz", "valve_bandwidth: 1 MHz")
    text = _replace(BASELINE, "baseline: {spring_rate: 1 N/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}", text)
    path = _task(tmp_path, text)
    _refused(path, tmp_path, "baseline")
    proc = subprocess.run([sys.executable, "-m", "codesign", "analyze", str(path)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=GUARD)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "internal error" not in proc.stderr


# ---------------------------------------------------------------------------
# Echoed input never breaks a line or reaches the terminal as a control sequence.
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("value,field", [
    ('"20\\n00 \\e[31mN"', "requirements.force"),
    ('"2000 N\\r\\e[2J"', "requirements.force"),
    ('"\\u202e2000 N"', "requirements.force"),
])
def test_control_characters_are_escaped(tmp_path, value, field):
    text = _replace("force: 2000 N ", f"force: {value} ")
    (line,) = _refused(_task(tmp_path, text), tmp_path, field)
    assert "\\x1b" in line or "\\u202e" in line or "\\n" in line


def test_control_characters_in_a_key_and_in_the_name(tmp_path):
    text = _replace("name: MIT Leg Lab hydro-elastic prototype", 'name: "MIT\\e[31m Leg Lab"\n"col\\nour": red')
    lines = _refused(_task(tmp_path, text), tmp_path, "name", "col\\nour")
    assert all("\x1b" not in line for line in lines)


def test_control_characters_in_the_file_name(tmp_path):
    path = tmp_path / "a\x1b[31mb\nc.yaml"
    path.write_text("force: [", encoding="utf-8")
    proc, _, _ = _validate(path, tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1
    assert "\x1b" not in proc.stderr and "\\x1b" in proc.stderr


# ---------------------------------------------------------------------------
# Whatever validate accepts, analyze evaluates: random tasks over the whole spans.
# ---------------------------------------------------------------------------

_UNIT = {"force": "N", "speed": "m/s", "length": "m", "area": "m^2", "stiffness": "N/m", "pressure": "Pa",
         "flow": "m^3/s", "frequency": "rad/s", "time": "s", "current": "A", "decibel": "dB", "angle": "deg"}


def _draw(rng: random.Random, dimension: str):
    from codesign.units import SPANS

    span = SPANS[dimension]
    if dimension in ("angle", "decibel"):
        value = rng.choice([span.lower + (1e-9 if span.open else 0.0), span.upper - (1e-6 if span.open else 0.0),
                            rng.uniform(span.lower, span.upper)])
    else:
        r = rng.random()
        value = (span.lower if r < 0.15 else span.upper if r < 0.3
                 else math.exp(rng.uniform(math.log(span.lower), math.log(span.upper))))
    return value if dimension == "dimensionless" else f"{value!r} {_UNIT[dimension]}"


def _random_task(rng: random.Random) -> dict:
    req = {}
    for name, dim in [("force", "force"), ("speed", "speed"), ("large_force_bandwidth", "frequency"),
                      ("force_bandwidth", "frequency"), ("force_resolution", "force"), ("spring_travel", "length"),
                      ("phase_margin", "angle"), ("resonance_peak", "decibel")]:
        if rng.random() < 0.5:
            req[name] = _draw(rng, dim)
    if rng.random() < 0.5:
        req["power"] = {"force": _draw(rng, "force"), "speed": _draw(rng, "speed")}
    if rng.random() < 0.5:
        req["impedance"] = {"max": _draw(rng, "stiffness"), "up_to": _draw(rng, "frequency")}
    design = {"supply_pressure": _draw(rng, "pressure"), "valve_rated_flow": _draw(rng, "flow"),
              "valve_time_constant": _draw(rng, "time"), "sensor_resolution": _draw(rng, "length"),
              "spring_rate": _draw(rng, "stiffness"), "piston_area": _draw(rng, "area"),
              "kappa": _draw(rng, "dimensionless"), "I": _draw(rng, "dimensionless")}
    return {"requirements": req, "design": design}


def test_everything_accepted_can_be_analyzed():
    import warnings

    from codesign import analyze, parse_problem
    from codesign.spec import SpecError

    rng = random.Random(11)
    accepted = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would be a second stderr line
        for _ in range(600):
            task = _random_task(rng)
            try:
                problem = parse_problem(task)
            except SpecError:
                continue
            accepted += 1
            out = analyze(problem).to_json()
            d, m = out["design"], out["metrics"]
            for key in ("omega_o", "V", "max_force", "hydraulic_power"):
                assert m[key] is not None and m[key] > 0, (key, task)
            # eq 11 and eq 12 in closed form, however extreme the values.
            w_o = ind.omega_o(d["spring_rate"], d["piston_area"], d["supply_pressure"], d["valve_rated_flow"])
            assert math.isclose(m["omega_o"], w_o, rel_tol=1e-9)
            assert math.isclose(m["V"], 1.0 / (d["valve_time_constant"] * w_o), rel_tol=1e-9)
    # Many draws are refused (V outside its span), but not so many that this checks nothing.
    assert accepted > 100


def test_yaml_round_trip_of_a_task_is_unchanged(tmp_path):
    """The shipped task read by the new reader equals PyYAML's reading where YAML 1.1 and 1.2 agree."""
    from codesign.spec import read_yaml

    path = _task(tmp_path, PROTOTYPE)
    assert read_yaml(path) == yaml.safe_load(PROTOTYPE)


def test_any_user_file_is_read_without_blocking(tmp_path):
    """read_text, for the other files a user points codesign at (design.json, a cycle CSV)."""
    from codesign.spec import SpecError
    from codesign.yamlfile import read_text

    os.mkfifo(tmp_path / "design.json")

    def hung(signum, frame):
        raise TimeoutError("read_text blocked on a named pipe")

    previous = signal.signal(signal.SIGALRM, hung)  # a guard: a blocking open would wait forever
    signal.alarm(int(GUARD))
    try:
        with pytest.raises(SpecError) as info:
            read_text(tmp_path / "design.json")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert info.value.lines() == [f"{tmp_path / 'design.json'}: not a regular file (a named pipe)"]
    (tmp_path / "ok.json").write_text('{"design": {}}')
    assert read_text(tmp_path / "ok.json") == '{"design": {}}'
