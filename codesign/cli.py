"""The ``codesign`` command: parses arguments and calls the public API.

Exit codes: 0 success, 2 bad input (one line per error on stderr, never a
traceback; a bad ``-o`` is found before any work), 3 an infeasible task, 1 an
internal error (set ``CODESIGN_DEBUG=1`` for its traceback), 130 interrupted
(Ctrl-C: one line, nothing half-written), 141 stdout closed early (``| head``,
quietly).  ``sweep``: 1 when a point failed (its row says why; the others
finish), 3 when no point is feasible, else 0.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import unicodedata
from pathlib import Path
from typing import ClassVar

from . import sizing_child

__all__ = ["main"]

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3
EXIT_INTERRUPTED, EXIT_PIPE = 130, 141


def _clean(text: str) -> str:
    """``text`` with control characters escaped (``\\n``, ``\\x1b``): an error line stays one line
    and cannot recolour the terminal, whatever input it echoes."""
    out = []
    for ch in str(text):
        if ch in "\t" or unicodedata.category(ch) not in ("Cc", "Cf", "Zl", "Zp"):
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    return "".join(out)


def _err(line: str) -> None:
    print(_clean(line), file=sys.stderr)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as for a bad task file
        self.exit(EXIT_BAD_INPUT, _clean(f"{self.prog}: error: {message} (see '{self.prog} --help')") + "\n")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="codesign", description="Co-design of hydro-elastic actuators (Robinson & Pratt 2000).")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("validate", help="check a task file and print 'ok'")
    p.add_argument("problem", help="task file (YAML)")

    p = sub.add_parser("analyze", help="metrics and requirement margins of the baseline design")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = sub.add_parser("solve", help="recommend a design: spring rate, piston area and PI gains; front and report")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("-o", "--output", metavar="DIR", help="results folder (default: results/<task file stem>/)")
    p.add_argument("--json", action="store_true", help="print design.json on stdout instead of the summary")
    p.add_argument("--no-report", action="store_true", help="write design.json only: no front, no report")
    p.add_argument("--simulate", action="store_true",
                   help="add the nonlinear time-domain check of the recommendation to the report")

    p = sub.add_parser("simulate", help="nonlinear time-domain check of the baseline or a solved design")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("--design", metavar="design.json", help="a solve's design.json (default: the task's baseline)")
    p.add_argument("--json", action="store_true", help="print the experiments as one JSON object")
    p.add_argument("-o", "--output", metavar="DIR", help="results folder (default: results/<task file stem>/)")
    p.add_argument("--duty-cycle", action="store_true",
                   help="instead: drive the design through the task's duty cycle, against the linear prediction")

    p = sub.add_parser("sweep", help="re-solve over a grid of changes, on dask.distributed",
                       description="Re-solve the task at every point of a grid, on dask.distributed. Exit 0 when "
                                   "every point was solved (feasible or certified infeasible) and one is "
                                   "feasible; 3 when none is feasible; 1 when a point failed (its row in "
                                   "sweep.csv has status 'failed' and the reason; the other points finish); "
                                   "2 for bad input, before any work.")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("--vary", action="append", required=True, type=_vary, metavar="PATH=START:STOP:N",
                   help="a dotted path into the task file, two quantities with units, a count (repeatable)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_workers, metavar="N",
                       help="worker processes of a local dask cluster (default 2); 1 solves the points in this "
                            "process, without dask")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing dask scheduler, tcp://host:port (exit 2 if it does not answer in 3 s)")
    p.add_argument("-o", "--output", metavar="DIR", help="results folder (default: results/<task file stem>/sweep/)")

    p = sub.add_parser("pareto", help="the Pareto front alone: pareto.csv, pareto.png")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("--points", type=_points, metavar="N", help="points on the front (default: the task file's)")
    p.add_argument("--objectives", type=_objectives, metavar="a,b[,c]",
                   help="two or three of: large_force_bandwidth, impedance, hydraulic_power, force_bandwidth, "
                        "duty_mean_power (a task with a duty cycle)")
    p.add_argument("-o", "--output", metavar="DIR", help="results folder (default: results/<task file stem>/)")

    sub.add_parser("schema", help="print the JSON Schema of task files (for editors)")
    return parser


def _points(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of points, got '{text}'") from None
    if not 2 <= value <= 2000:
        raise argparse.ArgumentTypeError(f"expected 2 to 2000 points, got {value}")
    return value


def _vary(text: str):
    from .springs_front import (
        parse_spring_vary as parse_vary,  # issue 16: design.spring.* paths too
    )

    try:
        return parse_vary(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers, got '{text}'") from None
    if not 1 <= value <= 256:
        raise argparse.ArgumentTypeError(f"expected 1 to 256 workers, got {value}")
    return value


def _objectives(text: str) -> tuple[str, ...]:
    from .spec import PARETO_OBJECTIVES

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in PARETO_OBJECTIVES]
    if bad or not 2 <= len(names) <= 3 or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"expected two or three different objectives of {', '.join(PARETO_OBJECTIVES)}, got '{text}'")
    return names


class _Progress:
    """A tqdm bar on stderr, only when stderr is a terminal and the run lasts over a second.

    Called as ``progress(done, total)`` by the compute functions.
    """

    _open: ClassVar[list[_Progress]] = []  # the bars on screen, closed together on an interrupt

    def __init__(self, what: str):
        self.what = what
        self.bar = None
        self.shown = sys.stderr.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.shown or total <= 0:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.what, file=sys.stderr, delay=1.0, leave=False,
                            dynamic_ncols=True, unit="")
            _Progress._open.append(self)
        if self.bar.total != total:
            self.bar.total = total
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
            if self in _Progress._open:
                _Progress._open.remove(self)

    @classmethod
    def close_all(cls) -> None:
        for bar in list(cls._open):
            bar.close()


def _version() -> str:
    from . import __version__

    return f"codesign {__version__}"


def _cmd_validate(args) -> int:
    from . import load_problem

    problem = load_problem(args.problem)
    if problem.catalog:  # the catalog module brings the optimizer (CasADi, numpy): only for a task with one
        from .catalog import load_catalogs

        load_catalogs(problem)
    print("ok")
    return EXIT_OK


def _cmd_analyze(args) -> int:
    from . import analyze, load_problem
    from .report.text import analysis_table

    problem = load_problem(args.problem)
    if problem.spring is not None:  # a nonlinear spring: its operating forces (issue 16)
        from .springs_solve import cli_analyze

        return cli_analyze(args, problem)
    result = analyze(problem)
    robust = None
    if problem.tolerances:
        from .robust import report

        robust = report(problem, result.design.to_dict())
    if args.json:
        print(json.dumps(result.to_json() | ({"robust": robust.to_json()} if robust else {}), indent=2,
                         allow_nan=False))
    else:
        print(analysis_table(problem, result, title="baseline"))
        if robust:
            print("\n" + "\n".join(robust.lines()))
    return EXIT_OK


def _output_dir(args) -> Path:
    return Path(args.output) if args.output else Path("results") / Path(args.problem).stem


_FRONT_FILES = ("pareto.csv", "pareto.json", "pareto.png")


def _checked_output(args, names) -> Path:
    """The results folder, checked before any work (exit 2 in one line when it cannot be used)."""
    from .report.files import check_output_dir

    return check_output_dir(_output_dir(args), names)


def _report_files() -> list[str]:
    # the names alone: no matplotlib in this process
    from .report.captions import report_figure_names

    return (["design.json", *_FRONT_FILES, "report.md", "report.html", "simulation.json"]
            + [f"figures/{name}.svg" for name in report_figure_names()])


def _parts_lines(choice) -> list[str]:
    """The catalog parts a solve chose, for the terminal."""
    from .report.text import stack_text
    from .units import format_quantity

    if choice.best is None:
        return []
    c = choice.best.candidate
    lines = ["parts chosen from the catalogs:"]
    if c.spring is not None:
        s = c.spring
        each = f" (each {format_quantity(s.rate, 'stiffness')})" if c.count > 1 else ""
        lines.append(f"  spring: {stack_text(c.count, s.part)}, {format_quantity(c.rate, 'stiffness')}{each}, "
                     f"travel {format_quantity(s.max_travel, 'length')}" + (f", {s.standard}" if s.standard else ""))
    if c.valve is not None:
        v = c.valve
        lines.append(f"  valve: {v.part}, {format_quantity(v.rated_flow, 'flow')} at "
                     f"{format_quantity(v.rated_pressure_drop, 'pressure')}, bandwidth "
                     f"{v.bandwidth / (2 * math.pi):.4g} Hz")
    solved = sum(o.solution is not None for o in choice.outcomes)
    local = sum(o.screen is not None for o in choice.outcomes)
    lines.append(f"  ({len(choice.outcomes)} combinations: {solved} solved, {len(choice.outcomes) - solved - local} "
                 f"skipped for a certain reason, {local} by the local screen; design.json gives each reason)")
    return lines


def _cmd_solve(args) -> int:
    from . import load_problem

    problem = load_problem(args.problem)
    if problem.spring is not None:  # a nonlinear spring: its operating forces (issue 16); its own children
        from .report.spring_section import report_files
        from .springs_solve import cli_solve

        return cli_solve(args, problem, _checked_output(args, report_files()))
    sizing_child.start()  # the GPs' cvxpy in a child beside this process, where a core is free (issue 17)
    out = _checked_output(args, ["design.json"] if args.no_report else _report_files())
    painter = _report_painter(args, problem)  # the figures' child: matplotlib imported there while we solve
    try:
        return _solve_and_write(args, problem, out, painter)
    except BaseException:  # an error or Ctrl-C: the child is ended at once, not waited for
        painter.discard()
        raise
    finally:
        painter.close()


def _report_painter(args, problem):
    """Where the report's figures are drawn (:func:`codesign.report.report_painter.report_painter`)."""
    from .report.report_painter import InProcessReportPainter, report_painter

    return InProcessReportPainter() if args.no_report else report_painter(problem, simulate=args.simulate)


def _solve_and_write(args, problem, out, painter) -> int:
    from . import solve
    from .nlp_structure import report_builds
    from .parallel import meanwhile
    from .report import solution_summary, write_solution
    from .review_fork import early
    from .review_fork import review as report_review

    # The report's solves that read the task alone, beside the solve (a forked child where a core is free).
    ahead = None if args.no_report else early(problem)
    continuous = choice = None
    if problem.catalog and problem.tolerances:  # issue 14: parts ranked on the robust design's scenarios
        from .robust_front import choose_parts_robust

        choice, solution = choose_parts_robust(problem, progress=_Progress("catalog combinations"))
        continuous = choice.continuous if choice is not None else None
    elif problem.catalog:
        from .catalog import choose_parts

        choice = choose_parts(problem, progress=_Progress("catalog combinations"))
        solution, continuous = choice.solution(), choice.continuous
    elif problem.tolerances:
        from .robust import solve as solve_robust

        solution = solve_robust(problem, ahead=not args.no_report)
    else:
        # The report's solvers (without the report, the window's) built while the solve waits (parallel.meanwhile).
        with meanwhile(*report_builds(problem, report=not args.no_report)):
            solution = solve(problem)
    warnings = []
    if args.no_report:
        if solution.status == "optimal":
            from .review_fork import window

            window(solution)  # design.json's spring window, its two ends on both cores
        out = write_solution(solution, out)
        written = [out / "design.json"]
    else:
        from .report import write_report

        simulation = None
        if args.simulate and solution.status == "optimal":
            from .simulate import simulate

            def simulation():
                return simulate(solution.analysis.design, progress=_Progress("nonlinear check"))
        # With catalogs the front is the continuous one, the parts' design marked on it; the
        # report's independent parts shared with a forked child where a core is free.
        review = report_review(solution, continuous, progress=_Progress("Pareto front"), simulation=simulation,
                               early=ahead)
        out = write_report(review, out, painter=painter)
        written = _report_written(out)
        warnings = [c.text for c in review.checks if not c.passed]
    if args.json:
        print(json.dumps(solution.to_json(), indent=2, allow_nan=False))
    else:
        print(solution_summary(solution))
        if solution.robust is not None:
            print("\n" + "\n".join(solution.robust.lines()))
        if choice is not None and choice.best is not None:
            print("\n" + "\n".join(_parts_lines(choice)))
        if warnings:
            print("\ndesign-review warnings (rules of thumb, not requirements):")
            print("\n".join(f"  {w}" for w in warnings))
        print("\nwritten: " + ", ".join(str(w) for w in written))
    return EXIT_OK if solution.status == "optimal" else EXIT_INFEASIBLE


def _report_written(out: Path) -> list:
    """What a report run wrote, from its manifest (a report replaces the folder's earlier results, so the
    manifest holds this run's files only): the top-level files, then each subfolder with its count."""
    from collections import Counter

    from .report.files import read_manifest

    rels = sorted(read_manifest(out)["files"])
    folders = Counter(r.split("/", 1)[0] for r in rels if "/" in r)
    return [out / r for r in rels if "/" not in r] + [f"{out / d}/ ({n} file{'s' if n > 1 else ''})"
                                                      for d, n in sorted(folders.items())]


def _cmd_simulate(args) -> int:
    from . import analyze, load_problem
    from .design_file import read_design
    from .report import write_simulation
    from .simulate import simulate, summary

    problem = load_problem(args.problem)
    if problem.spring is not None:  # issue 16: the profile's spring in the time domain
        from .springs import refuse_profile
        from .springs_sim import cli_simulate

        if args.duty_cycle:
            refuse_profile(problem, "simulate --duty-cycle")
        return cli_simulate(args, problem, _checked_output(args, ["simulation.json", "simulation.png"]))
    design = read_design(args.design, problem, args.problem) if args.design else analyze(problem).design
    if args.duty_cycle:  # issue 15: the cycle's run, its files through the report writer
        return _simulate_duty_cycle(args, problem, design)
    out = _checked_output(args, ["simulation.json", "simulation.png"])
    sim = simulate(design, progress=_Progress("nonlinear check"))
    out = write_simulation(sim, out)
    if args.json:
        print(json.dumps(sim.to_json() | {"summary": summary(sim)}, indent=2, allow_nan=False))
        return EXIT_OK
    s = summary(sim)
    print(f"{problem.name} — nonlinear check of the {'design in ' + args.design if args.design else 'baseline'}")
    print(f"small signal: gain within {100 * s['gain_error']:.2f} %, phase within {s['phase_error_deg']:.2f} deg "
          "of eq 5 below the closed-loop bandwidth")
    print(f"large force: {100 * s['low_frequency_share_of_stall']:.0f} % of stall at low frequency; slope above "
          f"2 omega_o {s['slope_above_omega_o']:.2f} (slew limit -1)" if s["slope_above_omega_o"] is not None else "")
    print(f"backdriven: within {100 * s['backdrive_error']:.2f} % of eq 6")
    for st in s["step"]:
        print(f"step to {100 * st['level']:.0f} % of stall: rise {1e3 * st['rise_time']:.3g} ms, overshoot "
              f"{100 * st['overshoot']:.1f} %, settling {1e3 * st['settling_time']:.3g} ms")
    print(f"\nwritten: {out / 'simulation.json'}, {out / 'simulation.png'}")
    return EXIT_OK


def _simulate_duty_cycle(args, problem, design) -> int:
    from .duty_sim import simulate_cycle
    from .report.duty_section import CYCLE_FILES, write_cycle_run

    if problem.duty_cycle is None:
        print(f"{args.problem}: requirements.duty_cycle: missing (simulate --duty-cycle needs it)", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = _checked_output(args, CYCLE_FILES)
    run = simulate_cycle(design, problem.duty_cycle)
    out = write_cycle_run(run, problem.name, out)
    if args.json:
        print(json.dumps({"problem": problem.name, "duty_cycle": run.to_json()}, indent=2, allow_nan=False))
        return EXIT_OK
    lin = run.linear
    print(f"{problem.name} — the duty cycle, nonlinear (last of {run.periods} periods) against linear")
    print(f"tracking error {100 * run.tracking_error:.2f} % (linear {100 * lin['duty_tracking_error']:.2f} %)")
    print(f"peak flow {run.peak_flow * 6e4:.4g} L/min (linear {lin['duty_peak_flow'] * 6e4:.4g} L/min)")
    print(f"energy per cycle {run.energy_per_cycle:.4g} J, mean power {run.mean_power:.4g} W "
          f"(linear {lin['duty_energy_per_cycle']:.4g} J, {lin['duty_mean_power']:.4g} W)")
    print("\nwritten: " + ", ".join(str(out / name) for name in CYCLE_FILES))
    return EXIT_OK


def _cmd_sweep(args) -> int:
    from . import load_problem
    from .report import write_sweep
    from .report.files import check_output_dir
    from .sweep import MAX_POINTS, SWEEP_FILES, DaskMissing, run_sweep

    problem = load_problem(args.problem)
    paths = [a.path for a in args.vary]
    twice = sorted({p for p in paths if paths.count(p) > 1})
    if twice:
        _err(f"codesign sweep: error: --vary names {', '.join(twice)} twice (one --vary per path)")
        return EXIT_BAD_INPUT
    total = math.prod(len(a.values) for a in args.vary)
    if total > MAX_POINTS:
        sizes = " × ".join(str(len(a.values)) for a in args.vary)
        _err(f"codesign sweep: error: --vary: {total} points in all ({sizes}), at most {MAX_POINTS} "
             "(each point is a solve; sweep a coarser grid, or parts of it one after the other)")
        return EXIT_BAD_INPUT
    out = Path(args.output) if args.output else Path("results") / Path(args.problem).stem / "sweep"
    check_output_dir(out, [*SWEEP_FILES, "points/x"])
    if args.workers == 1 and not args.scheduler:  # in this process: its cold solves' GPs in a child (issue 17)
        sizing_child.start()
    if problem.spring is not None:  # issue 16: each point over the profile's parameters
        from .springs_front import cli_sweep

        return cli_sweep(args, problem, out)
    try:
        rows = run_sweep(args.problem, args.vary, out, workers=args.workers, scheduler=args.scheduler,
                         progress=_Progress("sweep points"))
    except DaskMissing as exc:
        _err(f"codesign: {exc}")
        return EXIT_INTERNAL
    write_sweep(rows, args.vary, problem, out)
    ok = sum(r["status"] == "optimal" for r in rows)
    failed = [r for r in rows if r["status"] == "failed"]
    print(f"{problem.name} — sweep of {len(rows)} point{'s' * (len(rows) != 1)}: {ok} feasible, "
          f"{len(rows) - ok - len(failed)} infeasible"
          + (f", {len(failed)} failed" if failed else ""))
    for r in failed:
        where = ", ".join(f"{a.path}={r[a.path]:.6g}" for a in args.vary)
        print(f"  failed at {where}: {r['diagnosis']}")
    print(f"\nwritten: {out / 'sweep.csv'}, {out / 'sweep.png'}, {out / 'sweep.md'}")
    if failed:
        return EXIT_INTERNAL
    return EXIT_OK if ok else EXIT_INFEASIBLE


def _cmd_pareto(args) -> int:
    from .pareto_ends import worth_forking
    from .report.painter import front_painter

    fork = worth_forking()  # children only with a core free (issue 17; the same files either way)
    # The figure's child first, as soon as this process holds what it inherits (numpy and the report's
    # modules): it imports matplotlib while this one imports the solver, reads the task and builds the NLP,
    # so that less of that import falls on the two cores the front's ends are then solved on.  A run that
    # draws no front (a bad task or folder, a spring's front, an error) ends it at once.
    painter = front_painter(fork)
    try:
        return _pareto(args, fork, painter)
    except BaseException:
        painter.discard()
        raise
    finally:
        painter.close()


def _pareto(args, fork: bool, painter) -> int:
    from . import load_problem, pareto_front
    from .report import front_summary, write_pareto
    from .spec import SpecError

    problem = load_problem(args.problem)
    if problem.spring is not None:  # issue 16: a front over the profile's parameters
        from .springs_front import cli_pareto

        painter.discard()  # that front draws its own figure
        _started()
        return cli_pareto(args, problem, _checked_output(args, _FRONT_FILES))
    out = _checked_output(args, _FRONT_FILES)
    forked = {"parallel_ends": fork}  # the ends after the first in a forked child (codesign.pareto_ends)
    if problem.tolerances:  # issue 14: a front of worst-case metrics
        from .robust_front import robust_front as pareto_front

        # Its scenarios come from the task's robust solve, whose GPs go to a sizing child as in
        # ``solve`` (a plain front needs no GP); each round's later ends and upper half still fork.
        sizing_child.start(fork)
    _started()  # the modules and the task are in: the collector resumes for the front's own garbage
    front = pareto_front(problem, objectives=args.objectives, points=args.points,
                         progress=_Progress("Pareto front"), **forked)
    try:
        from . import analyze

        baseline = analyze(problem)
    except SpecError:
        baseline = None
    out = write_pareto(front, problem, out, baseline=baseline, painter=painter)
    print(front_summary(front))
    print(f"\nwritten: {out / 'pareto.csv'}, {out / 'pareto.json'}, {out / 'pareto.png'}")
    return EXIT_OK if front.points else EXIT_INFEASIBLE


def _cmd_schema(args) -> int:
    from .spec import task_file_schema

    print(json.dumps(task_file_schema(), indent=2))
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    from . import interrupt

    interrupt.install()  # Ctrl-C sets a flag the solver calls check (see codesign.interrupt)
    try:
        return _main(argv)
    except KeyboardInterrupt as exc:  # also one that came during argument parsing or imports
        _Progress.close_all()
        from .report.files import InterruptedAfterWrite

        if isinstance(exc, InterruptedAfterWrite):
            _err(f"codesign: interrupted (the results in {exc.out_dir} had been written whole)")
        else:
            _err("codesign: interrupted")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return _broken_pipe()


def _broken_pipe() -> int:
    # The reader went away (``| head``): nothing more to say, and no error at exit either.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass
    return EXIT_PIPE


#: (module, class) of the solvers' own failures, exit 1 with "the solver failed".
_SOLVER_ERRORS = ((f"{__package__}.nlp", "SolveError"), (f"{__package__}.sizing", "SizingError"))


def _solver_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is a :class:`~codesign.nlp.SolveError` or :class:`~codesign.sizing.SizingError`.

    Looked up in ``sys.modules``, not imported: neither can have been raised unless its module
    was imported, and importing them here would make ``validate`` pay for the optimizer (CasADi).
    """
    for module, name in _SOLVER_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if cls is not None and isinstance(exc, cls):
            return True
    return False


def _environment_error() -> str | None:
    """The one line refusing a bad CODESIGN_FORK or CODESIGN_THREADS, or None."""
    from .parallel import threads_setting
    from .pareto_ends import fork_setting

    for read in (fork_setting, threads_setting):
        try:
            read()
        except ValueError as exc:
            return str(exc)
    return None


def _main(argv):
    from . import interrupt
    from .spec import SpecError

    args = _build_parser().parse_args(argv)
    bad = _environment_error()
    if bad:
        _err(f"codesign: {bad}")
        return EXIT_BAD_INPUT
    handler = {"validate": _cmd_validate, "analyze": _cmd_analyze, "solve": _cmd_solve,
               "pareto": _cmd_pareto, "simulate": _cmd_simulate, "sweep": _cmd_sweep,
               "schema": _cmd_schema}[args.command]
    if args.command != "pareto":  # it ends the pause itself, once its task is read (_pareto)
        _started()
    try:
        code = handler(args)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return code
    except SpecError as exc:
        _Progress.close_all()
        for line in exc.lines():
            _err(line)
        return EXIT_BAD_INPUT
    except (KeyboardInterrupt, BrokenPipeError):
        raise
    except Exception as exc:  # a solver's failure, or a bug of ours: say so in one line unless debugging
        _Progress.close_all()
        if interrupt.requested():  # an error that the interrupt itself caused on its way out
            raise KeyboardInterrupt from None
        if _solver_failure(exc):
            _err(f"codesign: the solver failed: {exc}")
            return EXIT_INTERNAL
        if os.environ.get("CODESIGN_DEBUG"):
            raise
        _err(f"codesign: internal error: {exc.__class__.__name__}: {exc} (set CODESIGN_DEBUG=1 for the traceback)")
        return EXIT_INTERNAL
    finally:
        sizing_child.stop()  # the command's sizing child, if it forked one, ends with it


#: The cyclic collector's thresholds for a command's process: a full collection after 100 collections of
#: the middle generation instead of 10.  A full collection walks every object alive — CasADi's, cvxpy's,
#: matplotlib's modules — and a solve made three, 0.15 s of CPU (a 16-point sweep 0.26 s); the young
#: generations still free the short-lived cycles, and a long run still collects in full now and then
#: (the peak memory of a solve, a front and a sweep was unchanged).
GC_THRESHOLDS = (700, 10, 100)

#: Whether the command's own process has its cyclic collector paused for its start (:func:`_entry`).
_START = {"paused": False}


def _started() -> None:
    """The command's imports (and, for ``pareto``, its task) are in: end the collector's start-up pause.

    While a command imports its modules (numpy, pydantic's models, CasADi, the report's modules) nearly
    every object it makes lives until the exit, and the collector's young generations, run every 700
    allocations, found nothing to free: in ``codesign pareto`` about 100 of them and 9 of the middle
    generation before the front, 0.03–0.05 s of CPU (on a busy machine).  So :func:`_entry` pauses the
    collector, and here what the start made is frozen (:func:`gc.freeze`: never scanned again; 500
    unreachable objects, tens of kB, stay with it) and the collector resumes for the run's own garbage,
    as before.  A no-op where nothing was paused (``main()`` called in-process, or a second call).
    """
    import gc

    if _START["paused"]:
        _START["paused"] = False
        gc.freeze()
        gc.enable()


def _entry() -> None:
    import atexit
    import gc
    import signal

    gc.set_threshold(*GC_THRESHOLDS)  # the process is the command's own (main() called in-process is not)
    if gc.isenabled():  # paused until the command's imports are in (_started)
        gc.disable()
        _START["paused"] = True
    try:
        code = main()
        # The run is over: a late Ctrl-C, or the KeyboardInterrupt CasADi left pending and
        # Python raises at the next chance, changes nothing.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        code = EXIT_INTERRUPTED
    if code != EXIT_INTERRUPTED and (sys.getprofile() is not None or sys.gettrace() is not None):
        sys.exit(code)  # under a profiler or a tracer (cProfile, coverage): its report is written at exit
    # Stop now, whatever the outcome: every file was written whole and closed by the command (and
    # on an interrupt, every results folder left whole by the finally blocks on the way here), while
    # tearing down CasADi's built solvers, matplotlib's and numpy's state at exit costs 0.5–0.7 s of
    # CPU after the last line is printed, seconds on a busy machine.  What is registered to run at
    # exit (the units memo's write, temporary folders' clean-up) runs first.
    if code != EXIT_INTERRUPTED:
        try:
            atexit._run_exitfuncs()
        except BaseException:  # noqa: BLE001 - as at a normal exit, a failing exit hook changes no result
            pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (BrokenPipeError) is an OSError
            pass
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    _entry()

