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

from .metrics import Analysis, Design, Margin, analyze, evaluate
from .optimize import Solution, SolveError, solve
from .pareto import ParetoFront, pareto_front
from .report import write_report
from .review import Review, prepare
from .sizing import Sizing, size
from .spec import Problem, SpecError, load_problem, parse_problem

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
    "parse_problem",
    "pareto_front",
    "prepare",
    "size",
    "solve",
    "write_report",
]

__version__ = "0.1.0"
