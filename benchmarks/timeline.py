"""A wall-clock timeline of one ``codesign`` command and every child it forks (prints it; asserts nothing).

Usage: ``python benchmarks/timeline.py [--log FILE] solve problems/mit_leglab_full.yaml -o DIR``
(the log, ``timeline.log`` by default, is written as the processes go)
(``CODESIGN_FORK=1 CODESIGN_THREADS=2`` to take the forked route on a busy machine).  The command runs
in this process with a few of codesign's functions wrapped: each entry and exit, each IPOPT run (its
status, wall and CPU), each fork and each child's end is one line ``seconds pid event`` (seconds since
the command started, all processes on one clock), with the process's CPU so far at the exits.  What
starts, waits and ends where — the parent, the sizing child, the report's early child, a multi-start's
children, the report's child, the figures' child and grandchild — is read off it.
"""

from __future__ import annotations

import functools
import importlib
import os
import sys
import time
import traceback

__all__ = ["main"]

#: (module, function or Class.method) wrapped to log their entry and exit.
TARGETS = [
    ("codesign.optimize", "solve"), ("codesign.optimize", "_optimise"), ("codesign.optimize", "_feasibility"),
    ("codesign.parallel", "run_all"), ("codesign.nlp", "CoDesignNLP._build"),
    ("codesign.window", "window_end"), ("codesign.plant_review", "ideal_of"),
    ("codesign.review_fork", "review"), ("codesign.review_fork", "early"), ("codesign.review_fork", "Beside.results"),
    ("codesign.review", "prepare"), ("codesign.pareto", "pareto_front"), ("codesign.pareto", "front_solver"),
    ("codesign.sizing", "size"), ("codesign.report", "write_report"),
    ("codesign.report.report_painter", "draw_figure"),
]

_T0 = time.time()
_FD = None


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _log(event: str) -> None:
    os.write(_FD, f"{time.time() - _T0:8.3f} {os.getpid():7d} {event}\n".encode())


def _wrap(modname: str, qual: str) -> None:
    owner = importlib.import_module(modname)
    name = qual
    if "." in qual:
        cls, name = qual.split(".")
        owner = getattr(owner, cls)
    real = getattr(owner, name)

    @functools.wraps(real)
    def logged(*args, **kwargs):
        _log(f"> {modname}.{qual}")
        try:
            return real(*args, **kwargs)
        finally:
            _log(f"< {modname}.{qual} cpu={_cpu():.2f}")

    setattr(owner, name, logged)


def _patch() -> None:
    real_fork, real_exit = os.fork, os._exit

    def fork():
        where = "/".join(f.name for f in traceback.extract_stack()[-6:-1])
        pid = real_fork()
        _log(f"child of {os.getppid()} born at {where}" if pid == 0 else f"forked {pid}")
        return pid

    def exit_(code):
        _log(f"_exit cpu={_cpu():.2f}")
        real_exit(code)

    os.fork, os._exit = fork, exit_
    for modname, qual in TARGETS:
        _wrap(modname, qual)
    from codesign import nlp

    real_run = nlp.CoDesignNLP.run

    def run(self, *args, **kwargs):
        t, c = time.time(), _cpu()
        out = real_run(self, *args, **kwargs)
        _log(f"  run {out[1]} {time.time() - t:.3f}s cpu={_cpu() - c:.2f}")
        return out

    nlp.CoDesignNLP.run = run


def main(argv: list[str]) -> int:
    global _FD
    log = "timeline.log"
    if argv[:1] == ["--log"]:
        log, argv = argv[1], argv[2:]
    _FD = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    _log("start")
    _patch()
    from codesign.cli import main as cli

    try:
        return cli(argv)
    finally:
        _log(f"exit cpu={_cpu():.2f} children={sum(os.times()[2:4]):.2f}")
        print(f"timeline: {log}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
