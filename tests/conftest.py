"""Suite-wide settings: one BLAS thread per test process, and the order in which pytest-xdist
hands the tests out.

The suite runs in parallel (``-n auto --dist loadgroup`` in ``pyproject.toml``).  Tests
marked ``xdist_group`` share one worker, so a solve, report or front cached for several
tests is computed once; those groups go out first (xdist orders groups by size).  The
rest go out in collection order, changed here only by file: the files whose tests are
long (sweeps on dask, catalog searches, whole solve-report-simulate runs in a subprocess)
first, the files of many short tests (the 200 random tasks and the scans, the model and
task-file checks) last, so both workers finish together instead of one running a
minute-long test alone at the end.  Within a file the order is the file's own, but for the
random catalog searches (several seconds each), which go before the random tasks of their
file rather than after its scans, the last tests handed out; no test depends on another's
having run.
"""

import os

import pytest

__all__: list[str] = []

# Each xdist worker is one process per core: a BLAS that also starts a thread per core in
# each (numpy's OpenBLAS does) oversubscribes the cores, and its spinning threads then cost
# several times the work (a 15 s test took 298 s in a parallel run on a loaded machine).  The matrices here are
# small: even alone, one thread is faster (that test: 14.7 s wall and 18 s CPU with one, 16.5 s
# and 31.5 s with two).  So one BLAS thread per test process, set before any test imports numpy;
# the CLI subprocesses the tests start inherit it.  A value the user set wins.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
# For the same reason a multi-start's runs are solved in turn here, not shared with forked children
# (codesign.parallel): the workers already hold every core, and a load average that lags lets
# the first minute's solves fork on top of them.  tests/test_parallel.py asks for the forked
# route itself and checks it against this one, to the bit.  A value the user set wins.
os.environ.setdefault("CODESIGN_THREADS", "1")

# The package's modules compiled once, as ``pip install`` does for an installed package: where
# PYTHONDONTWRITEBYTECODE is set (this machine's shell sets it) and the checkout is
# editable, every command a test starts in a subprocess would otherwise compile them again
# (about 0.3 s of CPU each time, a hundred times).  ``compileall`` writes only what is stale,
# atomically, into the package's own ``__pycache__`` folders; it never fails a run.
def _compile_package() -> None:
    import compileall
    from pathlib import Path

    try:
        compileall.compile_dir(str(Path(__file__).resolve().parents[1] / "codesign"), quiet=2)
    except OSError:  # a read-only checkout: the commands compile as they go
        pass


_compile_package()

_FIRST = ("test_sweep.py", "test_catalog.py", "test_springs.py", "test_folder_safety.py", "test_simulate.py",
          "test_full_plant.py", "test_duty.py", "test_robust.py")
_LAST = ("test_hostile.py", "test_spec.py", "test_model.py", "test_random_tasks.py")


# Long tests of a _LAST file, moved to its front (the file's short tests then fill the tail).
_LONG_IN_LAST = ("test_random_catalog_tasks",)


def _rank(item) -> tuple[int, int, int]:
    name = item.path.name
    if name in _FIRST:
        return 0, _FIRST.index(name), 0
    if name in _LAST:
        return 2, _LAST.index(name), int(item.originalname not in _LONG_IN_LAST)
    return 1, 0, 0


def _group_name(item) -> str | None:
    """A test's xdist group as pytest-xdist names it: its ``xdist_group`` marks' names, joined."""
    names = {str(m.args[0] if m.args else m.kwargs.get("name", "default")) for m in item.iter_markers("xdist_group")}
    return "_".join(sorted(names)) if names else None


def _group_on_worker(config, items) -> None:
    """Give each grouped test the ``@group`` suffix of its node id, which ``--dist loadgroup`` groups by.

    pytest-xdist (3.8) writes the suffix into ``item._nodeid``, which pytest 9.2 no longer reads (a node's
    id is ``item._id``): every group was then split over the workers, and each worker recomputed what the
    group's tests share (pytest-dev/pytest-xdist#1386, its fix #1388 not released).  Done here as xdist
    means it, on a worker of a loadgroup run only, and never twice (an xdist that sets it itself).
    """
    if getattr(config, "workerinput", None) is None or not getattr(config.option, "loadgroup", False):
        return
    from _pytest.nodeid import NodeId

    for item in items:
        name = _group_name(item)
        if name is None or item.nodeid.endswith(f"@{name}"):
            continue
        item._id = NodeId.parse(f"{item.nodeid}@{name}")


@pytest.hookimpl(trylast=True)  # after pytest-xdist's own renaming, which may one day work
def pytest_collection_modifyitems(config, items):
    items.sort(key=_rank)  # stable: each file keeps its order
    _group_on_worker(config, items)
