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

    p = sub.add_parser("solve", help="recommend a design: spring rate, piston area and PI gains")
    p.add_argument("problem", help="task file (YAML)")
    p.add_argument("-o", "--output", metavar="DIR", help="results folder (default: results/<task file stem>/)")
    p.add_argument("--json", action="store_true", help="print design.json on stdout instead of the summary")

    sub.add_parser("schema", help="print the JSON Schema of task files (for editors)")
    return parser


def _version() -> str:
    from . import __version__

    return f"codesign {__version__}"


def _cmd_validate(args) -> int:
    from . import load_problem

    load_problem(args.problem)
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
    solution = solve(problem)
    out = write_solution(solution, _output_dir(args))
    if args.json:
        print(json.dumps(solution.to_json(), indent=2, allow_nan=False))
    else:
        print(solution_summary(solution))
        print(f"\nwritten: {out / 'design.json'}")
    return EXIT_OK if solution.status == "optimal" else EXIT_INFEASIBLE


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

