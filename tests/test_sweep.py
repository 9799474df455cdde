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


def test_interrupted_sweep_resumes_without_loss_or_repeat(tmp_path):
    out = tmp_path / "res"
    proc = subprocess.Popen([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary", VARY,
                             "--workers", "1", "-o", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    points = out / "points"
    deadline = time.time() + 300
    while time.time() < deadline and not (points.exists() and list(points.glob("*.json"))):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in points.glob("*.json")}
    assert 1 <= len(before) < 4, "the sweep was not interrupted half-way"
    assert not (out / "sweep.csv").exists()
    done = _sweep(out, "--workers", "1")
    assert done.returncode == 0, done.stderr
    after = {p.name: p.stat().st_mtime_ns for p in points.glob("*.json")}
    assert len(after) == 4
    assert all(after[name] == mtime for name, mtime in before.items())  # not recomputed
    rows = _rows(out / "sweep.csv")
    values = [r["requirements.impedance.max"] for r in rows]
    assert len(values) == 4 == len(set(values))


def test_bad_vary_is_refused_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "codesign", "sweep", str(PROTOTYPE), "--vary",
                           "requirements.impedance.max=5 MPa:20 kN/m:4"], capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "expected a stiffness" in proc.stderr
