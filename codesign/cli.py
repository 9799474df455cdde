"""The ``codesign`` command: parses arguments and calls the public API.

Exit codes: 0 success, 2 bad input (one line per error on stderr, never a
traceback), 3 an infeasible task, 1 an internal error (set ``CODESIGN_DEBUG=1``
for its traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["main"]

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as for a bad task file
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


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

    p = sub.add_parser("sweep", help="re-solve over a grid of changes, on dask.distributed")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("--vary", action="append", required=True, type=_vary, metavar="PATH=START:STOP:N",
                   help="a dotted path into the task file, two quantities with units, a count (repeatable)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_workers, metavar="N", help="worker processes of a local cluster (default 2)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask scheduler, tcp://host:port")
    p.add_argument("-o", "--output", metavar="DIR", help="results folder (default: results/<task file stem>/sweep/)")

    p = sub.add_parser("pareto", help="the Pareto front alone: pareto.csv, pareto.png")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("--points", type=_points, metavar="N", help="points on the front (default: the task file's)")
    p.add_argument("--objectives", type=_objectives, metavar="a,b[,c]",
                   help="two or three of: large_force_bandwidth, impedance, hydraulic_power, force_bandwidth")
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
    from .sweep import parse_vary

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
    """A one-line progress bar on stderr, shown only when stderr is a terminal."""

    def __init__(self, what: str):
        self.what = what
        self.shown = sys.stderr.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.shown or total <= 0:
            return
        width = 30
        full = int(width * done / total)
        sys.stderr.write(f"\r{self.what} [{'#' * full}{'.' * (width - full)}] {done}/{total}")
        if done >= total:
            sys.stderr.write("\r" + " " * (len(self.what) + width + 16) + "\r")
        sys.stderr.flush()


def _version() -> str:
    from . import __version__

    return f"codesign {__version__}"


def _cmd_validate(args) -> int:
    from . import load_problem
    from .catalog import load_catalogs

    problem = load_problem(args.problem)
    load_catalogs(problem)
    print("ok")
    return EXIT_OK


def _cmd_analyze(args) -> int:
    from . import analyze, load_problem
    from .report.text import analysis_table

    problem = load_problem(args.problem)
    result = analyze(problem)
    if args.json:
        print(json.dumps(result.to_json(), indent=2, allow_nan=False))
    else:
        print(analysis_table(problem, result, title="baseline"))
    return EXIT_OK


def _output_dir(args) -> Path:
    return Path(args.output) if args.output else Path("results") / Path(args.problem).stem


def _cmd_solve(args) -> int:
    from . import load_problem, solve
    from .report import solution_summary, write_solution

    problem = load_problem(args.problem)
    continuous = None
    if problem.catalog:
        from .catalog import choose_parts

        choice = choose_parts(problem, progress=_Progress("catalog combinations"))
        solution, continuous = choice.solution(), choice.continuous
    else:
        solution = solve(problem)
    warnings = []
    if args.no_report:
        out = write_solution(solution, _output_dir(args))
        written = [out / "design.json"]
    else:
        from .report import write_report
        from .review import fronts, prepare

        # With catalogs the front is the continuous one, the parts' design marked on it.
        front, context = fronts(continuous or solution, progress=_Progress("Pareto front"))
        simulation = None
        if args.simulate and solution.status == "optimal":
            from .simulate import simulate

            simulation = simulate(solution.analysis.design, progress=_Progress("nonlinear check"))
        review = prepare(solution, front, context, simulation)
        out = write_report(review, _output_dir(args))
        written = [out / "design.json", out / "report.html", out / "report.md"]
        warnings = [c.text for c in review.checks if not c.passed]
    if args.json:
        print(json.dumps(solution.to_json(), indent=2, allow_nan=False))
    else:
        print(solution_summary(solution))
        if warnings:
            print("\ndesign-review warnings (rules of thumb, not requirements):")
            print("\n".join(f"  {w}" for w in warnings))
        print("\nwritten: " + ", ".join(str(w) for w in written))
    return EXIT_OK if solution.status == "optimal" else EXIT_INFEASIBLE


def _design_file(path: str):
    """The design of a solve's design.json; SpecError naming the field when it is not one."""
    from .metrics import Design
    from .spec import DESIGN_KEYS, SpecError

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(path, [("", "no such file")]) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SpecError(path, [("", f"not a JSON file ({exc.__class__.__name__})")]) from None
    design = data.get("design") if isinstance(data, dict) else None
    if not isinstance(design, dict):
        raise SpecError(path, [("design", "missing (expected the design object of a solve's design.json)")])
    errors = []
    for key in DESIGN_KEYS:
        value = design.get(key)
        if key == "sensor_resolution" and value is None:
            continue
        if value is None:
            errors.append((f"design.{key}", "missing (expected a positive number in SI units)"))
        elif not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
            errors.append((f"design.{key}", f"expected a positive number in SI units, got '{value}'"))
    if errors:
        raise SpecError(path, errors)
    return Design.from_mapping(design)


def _cmd_simulate(args) -> int:
    from . import analyze, load_problem
    from .report import write_simulation
    from .simulate import simulate, summary

    problem = load_problem(args.problem)
    design = _design_file(args.design) if args.design else analyze(problem).design
    if args.duty_cycle:  # issue 15
        return _simulate_duty_cycle(args, problem, design)
    sim = simulate(design, progress=_Progress("nonlinear check"))
    out = write_simulation(sim, _output_dir(args))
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

    if problem.duty_cycle is None:
        print(f"{args.problem}: requirements.duty_cycle: missing (simulate --duty-cycle needs it)", file=sys.stderr)
        return EXIT_BAD_INPUT
    run = simulate_cycle(design, problem.duty_cycle)
    if args.json:
        print(json.dumps({"problem": problem.name, "duty_cycle": run.to_json()}, indent=2, allow_nan=False))
        return EXIT_OK
    lin = run.linear
    print(f"{problem.name} — the duty cycle, nonlinear (last of {run.periods} periods) against linear")
    print(f"tracking error {100 * run.tracking_error:.2f} % (linear {100 * lin['duty_tracking_error']:.2f} %)")
    print(f"peak flow {run.peak_flow * 6e4:.4g} L/min (linear {lin['duty_peak_flow'] * 6e4:.4g} L/min)")
    print(f"energy per cycle {run.energy_per_cycle:.4g} J, mean power {run.mean_power:.4g} W "
          f"(linear {lin['duty_energy_per_cycle']:.4g} J, {lin['duty_mean_power']:.4g} W)")
    return EXIT_OK


def _cmd_sweep(args) -> int:
    from . import load_problem
    from .report import write_sweep
    from .sweep import DaskMissing, run_sweep

    problem = load_problem(args.problem)
    paths = [a.path for a in args.vary]
    if len(set(paths)) != len(paths):
        print(f"codesign sweep: error: --vary names a path twice", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.output) if args.output else Path("results") / Path(args.problem).stem / "sweep"
    try:
        rows = run_sweep(args.problem, args.vary, out, workers=args.workers, scheduler=args.scheduler,
                         progress=_Progress("sweep points"))
    except DaskMissing as exc:
        print(f"codesign: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    write_sweep(rows, args.vary, problem.name, out)
    ok = sum(r["status"] == "optimal" for r in rows)
    print(f"{problem.name} — sweep of {len(rows)} points: {ok} feasible, {len(rows) - ok} infeasible")
    print(f"\nwritten: {out / 'sweep.csv'}, {out / 'sweep.png'}, {out / 'sweep.md'}")
    return EXIT_OK


def _cmd_pareto(args) -> int:
    from . import load_problem, pareto_front
    from .report import front_summary, write_pareto
    from .spec import SpecError

    problem = load_problem(args.problem)
    front = pareto_front(problem, objectives=args.objectives, points=args.points, progress=_Progress("Pareto front"))
    try:
        from . import analyze

        baseline = analyze(problem)
    except SpecError:
        baseline = None
    out = write_pareto(front, problem, _output_dir(args), baseline=baseline)
    print(front_summary(front))
    print(f"\nwritten: {out / 'pareto.csv'}, {out / 'pareto.png'}")
    return EXIT_OK if front.points else EXIT_INFEASIBLE


def _cmd_schema(args) -> int:
    from .spec import task_file_schema

    print(json.dumps(task_file_schema(), indent=2))
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    # cvxpy is imported only inside sizing's functions, so these imports stay light.
    from .optimize import SolveError
    from .sizing import SizingError
    from .spec import SpecError

    args = _build_parser().parse_args(argv)
    handler = {"validate": _cmd_validate, "analyze": _cmd_analyze, "solve": _cmd_solve,
               "pareto": _cmd_pareto, "simulate": _cmd_simulate, "sweep": _cmd_sweep,
               "schema": _cmd_schema}[args.command]
    try:
        return handler(args)
    except SpecError as exc:
        for line in exc.lines():
            print(line, file=sys.stderr)
        return EXIT_BAD_INPUT
    except (SolveError, SizingError) as exc:
        print(f"codesign: the solver failed: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print("codesign: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug of ours: say so in one line unless debugging
        if os.environ.get("CODESIGN_DEBUG"):
            raise
        print(f"codesign: internal error: {exc.__class__.__name__}: {exc} "
              "(set CODESIGN_DEBUG=1 for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


def _entry() -> None:
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    _entry()

