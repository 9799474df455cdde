"""The command line as a user runs it: JSON shape, table, exit codes; README and CI agree."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import independent as ind

PROTOTYPE = "problems/mit_leglab_prototype.yaml"


def run(*args):
    return subprocess.run([sys.executable, "-m", "codesign", *args], capture_output=True, text=True)


def test_analyze_json_reproduces_the_paper():
    proc = run("analyze", PROTOTYPE, "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == {"problem", "design", "metrics", "requirements"}
    assert set(out["design"]) >= {"spring_rate", "piston_area", "supply_pressure", "valve_rated_flow",
                                  "valve_time_constant", "kappa", "I"}
    d, m = out["design"], out["metrics"]
    w_o = ind.omega_o(d["spring_rate"], d["piston_area"], d["supply_pressure"], d["valve_rated_flow"])
    assert math.isclose(m["omega_o"], w_o, rel_tol=1e-12)
    assert math.isclose(m["omega_o"], 152, rel_tol=0.01)
    assert (m["kappa"], m["I"]) == (2.0, 0.3)
    assert math.isclose(m["V"], 4.4, rel_tol=0.01)
    assert math.isclose(m["phase_margin_deg"], ind.phase_margin_deg(2.0, 0.3, m["V"]), abs_tol=0.2)
    for name, row in out["requirements"].items():
        assert set(row) == {"required", "achieved", "margin", "met"}
        assert row["met"] == (row["margin"] >= 1)
    # Hz in the file, rad/s in the JSON.
    assert math.isclose(out["requirements"]["large_force_bandwidth"]["required"], 2 * math.pi * 20)


def test_analyze_table_lists_every_requirement():
    proc = run("analyze", PROTOTYPE)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(run("analyze", PROTOTYPE, "--json").stdout)
    lines = proc.stdout.splitlines()
    for name, row in out["requirements"].items():
        line = next(l for l in lines if l.startswith(name + " "))
        assert line.rstrip().endswith("yes" if row["met"] else "NO")
        assert f"{row['margin']:.3f}" in line


def test_validate_prints_ok():
    proc = run("validate", PROTOTYPE)
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "ok\n", "")


def test_bad_arguments_exit_2_in_one_line():
    proc = run("analyse", PROTOTYPE)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1


def test_readme_commands_and_ci_agree():
    readme = Path("README.md").read_text()
    commands = re.search(r"```bash\n(.*?)\n```", readme, re.S).group(1).splitlines()
    assert len(commands) == 2
    ci = Path(".ci/run").read_text()
    assert commands[1] in ci.splitlines()
    assert "pytest" in commands[1] and "codesign" in commands[0]


# -- signals, pipes, echoed input (issue 11) -----------------------------------------------
import hashlib  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.fixture(scope="module")
def whole_solve_cpu(tmp_path_factory):
    """The CPU seconds of one whole uninterrupted ``solve`` with its report, on this machine (the
    interrupts below land at shares of it: fixed seconds went stale as the solve got faster)."""
    out = tmp_path_factory.mktemp("whole") / "out"
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "solve", PROTOTYPE, "-o", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    _, status, usage = os.wait4(proc.pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    return usage.ru_utime + usage.ru_stime


def _tree_cpu_seconds(pid: int) -> float:
    """The CPU seconds of ``pid``, of the children it reaped and of its live descendants: what
    ``wait4`` will count of the run up to now (a forked child's CPU before the signal, the sizing
    child's import of cvxpy say, is not spent after it)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    total = sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")  # utime, stime, cutime, cstime
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        kids = []
    for kid in kids:
        try:
            total += _tree_cpu_seconds(int(kid))
        except OSError:  # ended meanwhile: its CPU, once reaped, counts as after the signal (the stricter side)
            pass
    return total


def _interrupted_solve(out, cpu_share: float):
    """A ``solve`` sent SIGINT once it has spent ``cpu_share`` CPU seconds: ``(exit code, stderr,
    seconds and own CPU seconds it took after the signal)``, or None when it ended before."""
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "solve", PROTOTYPE, "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    while proc.poll() is None and _cpu_seconds(proc.pid) < cpu_share:
        time.sleep(0.02)
    if proc.poll() is not None:
        proc.communicate()
        return None
    sent, cpu_at_signal = time.monotonic(), _tree_cpu_seconds(proc.pid)
    proc.send_signal(signal.SIGINT)
    guard = threading.Timer(30.0, proc.kill)  # a run that ignores the interrupt is killed, and fails
    guard.start()
    try:
        proc.stdout.read()
        err = proc.stderr.read()
        # reaped here, with its resource usage: the CPU it spent in all, so after the signal too
        _, status, usage = os.wait4(proc.pid, 0)
    finally:
        guard.cancel()
    return (os.waitstatus_to_exitcode(status), err, time.monotonic() - sent,
            usage.ru_utime + usage.ru_stime - cpu_at_signal)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to see how far the run is")
@pytest.mark.xdist_group("whole_solve_cpu")
@pytest.mark.parametrize("share", [0.45, 0.6, 0.75])
def test_ctrl_c_during_the_solve_is_exit_130_at_once_and_writes_nothing(tmp_path, share, whole_solve_cpu):
    # Wait by the run's own CPU time, not the clock (the machine may be busy): past the imports
    # and the GP, in the solve, the fronts and the report.  The same run's CPU varies by a tenth or
    # more with what else the cores do: a run that finished before its share, or took the signal
    # only after its results were whole (exit 0: nothing left to interrupt), is run again with a
    # smaller share (at most twice), so that the interrupt lands in a solve that is running.
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        got = _interrupted_solve(out, share * 0.85 ** attempt * whole_solve_cpu)
        if got is not None and got[0] != 0:
            break
    assert got is not None and got[0] != 0, "the interrupt came too late three times"
    code, err, took, after = got
    assert code == 130, err
    assert err == "codesign: interrupted\n"
    # "At once" by the run's own CPU time after the signal (letting the solve and the fronts run
    # on costs seconds of it), not by the clock alone: parallel tests share the cores.
    assert after < 1.0, after
    assert took < 10.0, took
    assert not out.exists() or [p.name for p in out.iterdir()] == []  # nothing half-written


def test_ctrl_c_inside_ipopt_is_not_swallowed():
    """CasADi turns a SIGINT that lands inside IPOPT into a return status; a run must stop anyway.

    Solves back to back for up to 3 s with SIGINT sent after 0.5 s: nearly all of that time is
    inside IPOPT, where the swallowed interrupt used to let the loop run on to the end.
    """
    from codesign import load_problem
    from codesign.nlp import CoDesignNLP

    problem = load_problem(PROTOTYPE)
    nlp = CoDesignNLP(problem)
    values = {p.name: (p.value if p.fixed else (p.lower * p.upper) ** 0.5) for p in problem.parameters}
    x0 = nlp.x0(values)
    a, b = nlp.base_ab()
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in any Python program
    try:
        for _ in range(3):
            timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
            start = time.monotonic()
            timer.start()
            with pytest.raises(KeyboardInterrupt):
                while time.monotonic() - start < 3.0:
                    nlp.run(x0, a, b, c_t=1.0)
            assert time.monotonic() - start < 1.5
            timer.join()
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_closed_stdout_ends_quietly():
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "analyze", PROTOTYPE], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)
    proc.stdout.close()  # the reader is gone before anything is written
    err = proc.stderr.read()
    proc.wait(timeout=60)
    assert err == ""
    assert proc.returncode in (0, 141)
    piped = subprocess.run(f"'{sys.executable}' -m codesign analyze {PROTOTYPE} | head -1", shell=True,
                           capture_output=True, text=True, env=ENV)
    assert piped.stderr == "" and len(piped.stdout.splitlines()) == 1


def test_error_lines_escape_control_characters(tmp_path):
    bad = tmp_path / "a\nb\x1b[31mred.txt"
    bad.write_text("a file, not a folder\n")
    for args in (["solve", PROTOTYPE, "-o", str(bad)], ["pareto", PROTOTYPE, "--points", "4\n\x1b[31m"],
                 ["sweep", PROTOTYPE, "--vary", "requirements.force=1 N:\x1b[2J2 N:2"]):
        proc = run(*args)
        assert proc.returncode == 2
        assert len(proc.stderr.splitlines()) == 1, proc.stderr
        assert "\x1b" not in proc.stderr and "\\x1b" in proc.stderr


def _design_of(problem_path, tmp_path, **extra):
    """A design.json of the task's baseline (``analyze --json`` has the same shape)."""
    data = json.loads(run("analyze", str(problem_path), "--json").stdout) | extra
    f = tmp_path / "design.json"
    f.write_text(json.dumps(data))
    return f


def test_simulate_refuses_the_design_of_another_task(tmp_path):
    design = _design_of(PROTOTYPE, tmp_path)
    proc = run("simulate", "problems/quadruped_knee.yaml", "--design", str(design), "-o", str(tmp_path / "o"))
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert str(design) in proc.stderr and "another task" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_a_broken_design_json_names_where_it_breaks(tmp_path, capsys):
    from codesign.cli import main

    design = tmp_path / "design.json"
    design.write_text('{"design": {\n  "spring_rate": 1e5,\n}}')  # a trailing comma on line 2
    assert main(["simulate", PROTOTYPE, "--design", str(design), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "line 3, column 1" in err and "Error" not in err, err
    assert not (tmp_path / "o").exists()


def test_simulate_refuses_a_design_of_another_version_of_the_task(tmp_path, monkeypatch, capsys):
    from codesign.cli import main
    import codesign.simulate as simulate_module

    edited = tmp_path / "task.yaml"
    edited.write_text(Path(PROTOTYPE).read_text().replace("2000 N", "2100 N", 1))  # same name, other task
    sha = hashlib.sha256(Path(PROTOTYPE).read_bytes()).hexdigest()
    design = _design_of(PROTOTYPE, tmp_path, task_sha256=sha)
    assert main(["simulate", str(edited), "--design", str(design), "-o", str(tmp_path / "o")]) == 2
    assert "task_sha256" in capsys.readouterr().err

    class Ran(BaseException):  # not caught as an internal error
        pass

    def stop(*a, **k):
        raise Ran

    monkeypatch.setattr(simulate_module, "simulate", stop)
    with pytest.raises(Ran):  # its own task passes the check and goes on to simulate
        main(["simulate", PROTOTYPE, "--design", str(design), "-o", str(tmp_path / "o")])


def test_a_catalog_solve_prints_the_parts_it_chose():
    from types import SimpleNamespace

    from codesign.catalog import Candidate, SpringPart, ValvePart
    from codesign.cli import _parts_lines

    spring = SpringPart("DS-32-blue", 110e3, 0.019, standard="ISO 10243")
    valve = ValvePart("SV-9", 9.5 / 60e3, 7e6, 2 * math.pi * 90)
    best = SimpleNamespace(candidate=Candidate(spring, 4, valve), screen=None)
    outcomes = (best, SimpleNamespace(solution=None, screen=None), SimpleNamespace(solution=None, screen=0.5),
                SimpleNamespace(solution=object(), screen=None))
    best.solution = object()
    lines = _parts_lines(SimpleNamespace(best=best, outcomes=outcomes))
    text = "\n".join(lines)
    assert "4 × DS-32-blue" in text and "440 kN/m" in text and "each 110 kN/m" in text  # 4 × 110 kN/m in parallel
    assert "SV-9" in text and "9.5 L/min" in text and "90 Hz" in text
    assert "4 combinations: 2 solved, 1 skipped for a certain reason, 1 by the local screen" in text


def test_progress_shows_only_on_a_terminal_and_on_long_runs(monkeypatch):
    import io

    from codesign.cli import _Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for stream, long_run, shown in ((io.StringIO(), True, False), (Terminal(), False, False), (Terminal(), True, True)):
        monkeypatch.setattr(sys, "stderr", stream)
        bar = _Progress("points")
        bar(0, 3)
        if long_run:
            time.sleep(1.2)
        bar(1, 3)
        bar.close()
        assert ("1/3" in stream.getvalue()) == shown, stream.getvalue()


def test_the_written_line_of_a_report_names_every_file_the_run_left(tmp_path):
    # Against the folder itself (walked here), not the manifest the line is read from; a user's file beside
    # the results is not ours and is not named.
    from codesign.cli import _report_written
    from codesign.report.files import write_atomically

    def fill(tmp):
        (tmp / "figures").mkdir()
        for rel in ("design.json", "report.md", "figures/a.svg", "figures/b.svg"):
            (tmp / rel).write_text(rel)

    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    write_atomically(out, fill)
    names = [str(p) for p in _report_written(out)]
    top = sorted(str(p) for p in out.iterdir() if p.is_file() and not p.name.startswith(".") and p.name != "notes.txt")
    figures = [p for p in (out / "figures").iterdir()]
    assert names == top + [f"{out / 'figures'}/ ({len(figures)} files)"]


def test_the_command_under_cprofile_still_writes_its_profile(tmp_path):
    """The command leaves by os._exit (no interpreter teardown) except under a profiler or a tracer,
    whose report is written at exit: the profile is there and pstats reads the command's calls."""
    import pstats

    prof = tmp_path / "validate.prof"
    proc = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "codesign", "validate", PROTOTYPE],
                          capture_output=True, text=True, env=ENV, timeout=300)
    assert proc.returncode == 0, proc.stderr
    stats = pstats.Stats(str(prof))
    assert any(name == "_cmd_validate" for (_, _, name) in stats.stats), "the command's own function profiled"


def test_an_interrupt_raised_inside_a_solver_call_is_not_raised_again_later():
    """The SIGINT handler's own KeyboardInterrupt surfacing inside the watched call (in Python code
    around CasADi's) is the interrupt: the next solver call must not raise it a second time
    (a stale flag did, and once crashed an xdist worker after the test's own interrupt)."""
    from codesign import interrupt

    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), interrupt.watch():
            os.kill(os.getpid(), signal.SIGINT)  # the handler runs here, in Python code of the call
            time.sleep(1.0)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert not interrupt.requested()
        interrupt.check()  # would raise KeyboardInterrupt with the flag left over
    finally:
        signal.signal(signal.SIGINT, previous)
        interrupt.reset()
