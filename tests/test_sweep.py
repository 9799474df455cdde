"""Sweeps on dask.distributed: equal to plain solves, the same on an external scheduler, resumable."""

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("distributed")

from codesign import parse_problem, solve  # noqa: E402

PROTOTYPE = Path("problems/mit_leglab_prototype.yaml").resolve()
VARY = "requirements.impedance.max=5 kN/m:20 kN/m:4"


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _sweep(out, *extra):
    return subprocess.run([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary", VARY,
                           "-o", str(out), *extra], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    proc = _sweep(out, "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    return _rows(out / "sweep.csv")


@pytest.mark.xdist_group("test_sweep:local_sweep")  # one worker computes the shared result once
def test_local_cluster_sweep_equals_plain_solves(local):
    data = yaml.safe_load(PROTOTYPE.read_text())
    assert len(local) == 4
    for k, row in enumerate(local):
        z = 5e3 * 4 ** (k / 3)  # geometric from 5 to 20 kN/m, computed here
        assert math.isclose(float(row["requirements.impedance.max"]), z, rel_tol=1e-12)
        data["requirements"]["impedance"]["max"] = f"{z!r} N/m"  # units required (issue 11)
        sol = solve(parse_problem(data, base=PROTOTYPE.parent))
        assert row["status"] == sol.status
        for key, value in sol.analysis.design.to_dict().items():
            assert math.isclose(float(row[key]), value, rel_tol=1e-9), key
        assert math.isclose(float(row["impedance_peak"]), sol.analysis.metrics["impedance_peak"], rel_tol=1e-9)


@pytest.mark.xdist_group("test_sweep:local_sweep")  # one worker computes the shared result once
def test_external_scheduler_gives_the_same_rows(tmp_path, local):
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    worker = None
    try:
        for _ in range(200):
            if sched_file.exists() and sched_file.read_text().strip():
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
                                   "--nthreads", "1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, env=env)
        proc = _sweep(tmp_path / "out", "--scheduler", address)
        assert proc.returncode == 0, proc.stderr
        remote = _rows(tmp_path / "out" / "sweep.csv")
        assert remote == local
    finally:
        for p in (worker, scheduler):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)


@pytest.mark.xdist_group("test_sweep:local_sweep")  # one worker computes the shared result once
def test_in_process_sweep_gives_the_rows_of_the_cluster(tmp_path, local):
    # --workers 1 solves in this process, each point warm from its neighbour; the cluster's are cold solves
    proc = _sweep(tmp_path, "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    rows = _rows(tmp_path / "sweep.csv")
    assert [list(r) for r in rows] == [list(r) for r in local]  # the same columns, in the same order
    for mine, theirs in zip(rows, local):
        for key, value in theirs.items():
            try:
                want = float(value)
            except ValueError:  # status, stable, diagnosis; leximin as ';'-joined numbers
                if key == "leximin":
                    got = [float(v) for v in mine[key].split(";")]
                    assert all(math.isclose(g, float(w), rel_tol=1e-6)
                               for g, w in zip(got, value.split(";"), strict=True)), key
                else:
                    assert mine[key] == value, key
                continue
            assert math.isclose(float(mine[key]), want, rel_tol=1e-6), key


def test_interrupted_sweep_resumes_without_loss_or_repeat(tmp_path):
    # In this process (--workers 1) a warm point takes a fraction of a second: twelve points, so that
    # the kill after the first lands well before the last.
    out = tmp_path / "res"
    vary = ["--vary", VARY, "--vary", "design.valve_bandwidth=80 Hz:150 Hz:3"]
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), *vary,
                             "--workers", "1", "-o", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    points = out / "points"
    deadline = time.time() + 300
    while time.time() < deadline and not (points.exists() and list(points.glob("*.json"))):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in points.glob("*.json")}
    assert 1 <= len(before) < 12, "the sweep was not interrupted half-way"
    assert not (out / "sweep.csv").exists()
    done = _sweep(out, *vary[2:], "--workers", "1")
    assert done.returncode == 0, done.stderr
    after = {p.name: p.stat().st_mtime_ns for p in points.glob("*.json")}
    assert len(after) == 12
    assert all(after[name] == mtime for name, mtime in before.items())  # not recomputed
    rows = _rows(out / "sweep.csv")
    values = [(r["requirements.impedance.max"], r["design.valve_bandwidth"]) for r in rows]
    assert len(values) == 12 == len(set(values))


def test_a_point_file_that_is_not_a_whole_row_is_solved_again(tmp_path, capsys):
    """Point files edited into well-formed JSON that is not a row of ours (an empty design, an
    infeasible row without its diagnosis): the resumed sweep solves those points again and writes the
    table of an untouched run, instead of failing on the missing fields."""
    from codesign.cli import main

    out = tmp_path / "res"
    vary = ["--vary", "requirements.impedance.max=8 kN/m:16 kN/m:2"]
    assert main(["sweep", str(PROTOTYPE), *vary, "--workers", "1", "-o", str(out)]) == 0, capsys.readouterr().err
    expected = _rows(out / "sweep.csv")
    files = sorted((out / "points").glob("*.json"))
    assert len(files) == 2
    files[0].write_text(json.dumps({"status": "optimal", "design": {}}))
    files[1].write_text(json.dumps({"status": "infeasible"}))
    assert main(["sweep", str(PROTOTYPE), *vary, "--workers", "1", "-o", str(out)]) == 0, capsys.readouterr().err
    rows = _rows(out / "sweep.csv")
    assert [r["status"] for r in rows] == [r["status"] for r in expected] == ["optimal", "optimal"]
    for got, want in zip(rows, expected, strict=True):
        for key in ("spring_rate", "piston_area", "kappa", "I", "omega_o", "impedance_peak"):
            assert math.isclose(float(got[key]), float(want[key]), rel_tol=1e-6), key
    assert all(json.loads(f.read_text())["status"] == "optimal" for f in files)  # rewritten whole


def test_a_one_point_sweep_says_one_point_and_its_file_is_as_readable_as_the_csv(tmp_path, capsys):
    import stat

    from codesign.cli import main

    out = tmp_path / "res"
    assert main(["sweep", str(PROTOTYPE), "--vary", "requirements.impedance.max=8 kN/m:8 kN/m:1", "--workers", "1",
                 "-o", str(out)]) == 0
    assert "sweep of 1 point: 1 feasible" in capsys.readouterr().out
    (point,) = (out / "points").glob("*.json")
    mine = tmp_path / "mine.txt"
    mine.write_text("a file the user writes\n")  # open()'s mode under this process's umask
    assert stat.S_IMODE(point.stat().st_mode) == stat.S_IMODE(mine.stat().st_mode)
    assert stat.S_IMODE(point.stat().st_mode) == stat.S_IMODE((out / "sweep.csv").stat().st_mode)


def test_bad_vary_is_refused_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary",
                           "requirements.impedance.max=5 MPa:20 kN/m:4"], capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "expected a stiffness" in proc.stderr


# -- issue 11/12: staleness, failed points, units, a bad scheduler ------------------------
def test_an_edited_task_is_recomputed_not_resumed(tmp_path, capsys):
    from dask.distributed import LocalCluster

    from codesign.cli import main

    task = tmp_path / "task.yaml"
    task.write_text(PROTOTYPE.read_text())
    out = tmp_path / "res"
    vary = "requirements.impedance.max=12 kN/m:12 kN/m:1"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster:
        def sweep():
            assert main(["sweep", str(task), "--vary", vary, "--scheduler", cluster.scheduler_address,
                         "-o", str(out)]) == 0, capsys.readouterr().err
            return _rows(out / "sweep.csv")

        assert float(sweep()[0]["supply_pressure"]) == 20e6
        text = task.read_text()
        assert "supply_pressure: 20 MPa" in text
        task.write_text(text.replace("supply_pressure: 20 MPa", "supply_pressure: 28 MPa"))
        rows = sweep()
    assert float(rows[0]["supply_pressure"]) == 28e6
    assert math.isclose(float(rows[0]["max_force"]), 28e6 * float(rows[0]["piston_area"]), rel_tol=1e-9)
    assert len(list((out / "points").glob("*.json"))) == 2  # the old point is not reused


def test_the_point_key_covers_the_whole_task_and_the_files_it_names(tmp_path):
    from codesign.sweep import parse_vary, grid, point_key, resolved_task

    task = yaml.safe_load(PROTOTYPE.read_text())
    point = grid([parse_vary("requirements.impedance.max=12 kN/m:12 kN/m:1")])[0]
    base = point_key(resolved_task(task, point), tmp_path)
    other = json.loads(json.dumps(task))
    other["design"]["supply_pressure"] = "28 MPa"
    assert point_key(resolved_task(other, point), tmp_path) != base
    assert resolved_task(task, point) != task and task == yaml.safe_load(PROTOTYPE.read_text())  # input left alone
    cat = dict(task, catalog={"springs": "springs.yaml"})
    (tmp_path / "springs.yaml").write_text("springs: []\n")
    k1 = point_key(resolved_task(cat, point), tmp_path)
    (tmp_path / "springs.yaml").write_text("springs: [{part: a, rate: 1 N/m, max_travel: 1 m}]\n")
    assert point_key(resolved_task(cat, point), tmp_path) != k1


def test_a_failing_point_is_a_row_and_the_others_finish(tmp_path, monkeypatch, capsys):
    from dask.distributed import LocalCluster

    import codesign.optimize as optimize
    from codesign.cli import main

    real = optimize.solve

    def solve(problem, **kwargs):
        if problem.requirement("impedance").required > 15e3:
            raise optimize.SolveError("IPOPT said Restoration_Failed")
        return real(problem, **kwargs)

    monkeypatch.setattr(optimize, "solve", solve)
    # Threads, not processes: the workers see the patched solve.
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster:
        code = main(["sweep", str(PROTOTYPE), "--vary", "requirements.impedance.max=10 kN/m:20 kN/m:2",
                     "--scheduler", cluster.scheduler_address, "-o", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1
    rows = _rows(tmp_path / "sweep.csv")
    assert [r["status"] for r in rows] == ["optimal", "failed"]
    assert "Restoration_Failed" in rows[1]["diagnosis"] and "1 failed" in out
    assert len(list((tmp_path / "points").glob("*.json"))) == 1  # the failed point is tried again next time


def test_dimensional_vary_values_need_units():
    proc = subprocess.run([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary",
                           "requirements.impedance.max=5:20:3"], capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "N/m" in proc.stderr and "stiffness" in proc.stderr


def test_a_bad_scheduler_is_a_quick_exit_2(tmp_path):
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary", VARY,
                           "--scheduler", "tcp://127.0.0.1:9", "-o", str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "--scheduler" in proc.stderr
    assert time.monotonic() - start < 15


def test_ctrl_c_on_a_sweep_is_one_line(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary", VARY,
                             "--workers", "2", "-o", str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    # points/ appears once every point is checked, just before the cluster starts.
    deadline = time.monotonic() + 120
    while proc.poll() is None and not (tmp_path / "points").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.5)
    assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: to the workers too
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err == "codesign: interrupted\n"


def test_ctrl_c_on_an_in_process_sweep_is_one_line_and_keeps_the_points(tmp_path):
    # --workers 1: no cluster, the points solved here; the interrupt lands among the warm points
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary", VARY,
                             "--vary", "design.valve_bandwidth=80 Hz:150 Hz:4", "--workers", "1",
                             "-o", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    points = tmp_path / "points"
    deadline = time.monotonic() + 120
    while proc.poll() is None and not (points.exists() and list(points.glob("*.json"))) \
            and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the sweep ended before the interrupt"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err == "codesign: interrupted\n"
    kept = list(points.glob("*.json"))
    assert 1 <= len(kept) < 16 and not (tmp_path / "sweep.csv").exists()
    for f in kept:  # each kept point whole
        assert json.loads(f.read_text())["status"] == "optimal"
