"""codesign — optimization-based co-design of hydro-elastic actuators.

The model is Robinson & Pratt, "Force Controllable Hydro-Elastic Actuator"
(ICRA 2000).  Public API:

* :func:`load_problem` — a YAML task file into a frozen :class:`Problem`.
* :func:`analyze` — metrics and requirement margins of one design.
* :func:`solve` — the recommended design (GP sizing, then the leximin NLP).
* :func:`size` — the static sizing alone: parameter windows, a global certificate.
* :func:`pareto_front` — ε-constraint fronts of two or three objectives.
* :func:`prepare` and :func:`write_report` — the design-review report of a solve.
"""

from importlib import import_module

# Each name is imported on first use (PEP 562), so that a command pays only for the modules it
# runs: `validate` needs no CasADi, `analyze` no optimizer, and nothing here pulls in cvxpy or
# matplotlib (those stay inside the GP and the figures).
_WHERE = {
    "Analysis": "metrics", "Design": "metrics", "Margin": "metrics", "analyze": "metrics", "evaluate": "metrics",
    "Solution": "optimize", "SolveError": "optimize", "solve": "optimize",
    "ParetoFront": "pareto", "pareto_front": "pareto",
    "write_report": "report",
    "Review": "review", "prepare": "review",
    "Sizing": "sizing", "size": "sizing",
    "Problem": "spec", "SpecError": "spec", "load_problem": "spec", "parse_problem": "spec",
}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    "Analysis",
    "Design",
    "Margin",
    "ParetoFront",
    "Problem",
    "Review",
    "Sizing",
    "Solution",
    "SolveError",
    "SpecError",
    "analyze",
    "evaluate",
    "load_problem",
    "pareto_front",
    "parse_problem",
    "prepare",
    "size",
    "solve",
    "write_report",
]

__version__ = "0.1.0"
