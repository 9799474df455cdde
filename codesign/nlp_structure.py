"""Which problems share one built NLP, and the values each passes to it (issue 17).

The paper's NLP of :class:`codesign.nlp.CoDesignNLP` takes every fixed value,
every free parameter's bounds and every requirement's bound as CasADi
parameters, so problems that differ only in those values — sweep points,
catalog candidates, the variants of a relaxation — share one ``nlpsol``
(built once, by structure) and pass their own values to it.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

__all__ = ["BUILT", "BUILT_MAX", "SHARED", "SHARE_ROWS", "cycle_fingerprint", "front_refs", "front_rows", "prebuild_report",
           "report_builds", "report_rows", "shared_front_extra", "shared_window_rows", "structure_key", "structure_values", "window_refs",
           "window_rows"]

#: Built solvers by structure key: the shared attributes, the grids' initial refinement slots
#: and the problem; the least recently used entry goes first beyond BUILT_MAX.
BUILT: dict[tuple, tuple] = {}
BUILT_MAX = 24

#: The attributes of a built CoDesignNLP that every NLP of its structure shares.
SHARED = ("solver", "_nlp", "_warm_solver", "_dg_dt", "_dg_ds", "_design_of", "rows", "lbg", "ubg",
          "crossover_row", "n_free", "n_req", "nx", "_grids", "_design_keys", "_n_extra", "_dense", "_has_w180")


#: Whether the report's front and its spring window carry each other's virtual rows (inactive where
#: unused), so that the two share one built NLP.  False only to check against the separate structures
#: (tests/test_shared_structure.py): the answers agree to the solver's tolerance.  The solve's own NLP
#: carries none: with them (one build fewer) IPOPT's path changes enough that the catalog's screens
#: failed from two GP starts, and the leximin's later levels moved by up to 3e-7; no CPU was saved.
SHARE_ROWS = True


def front_rows(problem, objectives, refs=None) -> tuple:
    """The virtual rows of a front of ``objectives`` (:class:`codesign.pareto._FrontSolver`'s form).

    Each is a log-margin of the objective's metric against ``refs`` (a reference value per
    objective, 1.0 by default: inactive, a row's value only sets its zero).
    """
    from .pareto import OBJECTIVES
    from .spec import Requirement

    impedance = problem.requirement("impedance")
    refs = [1.0] * len(objectives) if refs is None else refs
    out = []
    for obj, ref in zip(objectives, refs):
        metric, sense, dimension = OBJECTIVES[obj]
        out.append(Requirement(f"objective.{obj}", metric, "min" if sense == "max" else "max", ref,
                               dimension, f"{ref}", band=impedance.band if impedance else None))
    return tuple(out)


def window_rows(problem, refs=(1.0, 1.0)) -> tuple:
    """The spring window's two virtual rows (push the spring rate down / up), or none when it is fixed."""
    from .spec import Requirement

    p = problem.parameter("spring_rate")
    if p is None or p.fixed:
        return ()
    return (Requirement("window.lower", "spring_rate", "max", refs[0], "stiffness", ""),
            Requirement("window.upper", "spring_rate", "min", refs[1], "stiffness", ""))


def _fronted(problem) -> bool:
    """The report's front and window share a structure (:func:`codesign.review.fronts`).

    Not with tolerances (their fronts are of worst-case metrics, on their own NLPs), nor with
    a duty-cycle objective: its row sums the cycle's samples, which every window solve would
    then evaluate, and on the hopping leg it moved IPOPT's path (the window's four solves took
    225 iterations instead of 129), costing more than the build it saves.
    """
    from .pareto import OBJECTIVES

    objectives = tuple(problem.pareto_objectives or ())
    return (len(objectives) >= 2 and all(o in OBJECTIVES for o in objectives) and not problem.tolerances
            and not any(OBJECTIVES[o][0].startswith("duty_") for o in objectives))


def front_refs(problem, sizing) -> list[float] | None:
    """The report front's reference values: its objectives' metrics at the GP's start, as
    :class:`codesign.pareto._FrontSolver` computes them from the same sizing (None without one)."""
    if sizing is None or not sizing.feasible:
        return None
    from .metrics import Design, evaluate
    from .pareto import OBJECTIVES

    start = evaluate(problem, Design.from_mapping(dict(sizing.start)))
    return [float(start.metrics[OBJECTIVES[o][0]]) for o in problem.pareto_objectives]


def window_refs(problem, sizing) -> tuple[float, float]:
    """The spring window's reference values: the GP's static window of the spring rate (see
    :func:`codesign.optimize.spring_window`), 1.0 without it."""
    static = tuple(sizing.windows["spring_rate"]) if sizing is not None else None
    return static if static else (1.0, 1.0)


def shared_front_extra(problem, objectives, sizing) -> tuple:
    """The rows the report's front adds after its objectives' own: the spring window's, inactive, so
    that the window's NLP (:func:`shared_window_rows`) is the front's built solver.

    Their values are those the window computes from ``sizing``: both NLPs take them as parameters
    (the completed plant's structure key holds only their sign, :func:`codesign.nlp_full.structure_key`).
    """
    if not SHARE_ROWS or tuple(objectives) != tuple(problem.pareto_objectives) or not _fronted(problem):
        return ()
    return window_rows(problem, window_refs(problem, sizing))


def shared_window_rows(problem, sizing, targets) -> tuple:
    """The spring window's NLP rows: the report front's (inactive, valued as the front values them
    from ``sizing``) then its own two ``targets`` (see :func:`shared_front_extra`)."""
    if not SHARE_ROWS or not _fronted(problem):
        return tuple(targets)
    return front_rows(problem, tuple(problem.pareto_objectives), front_refs(problem, sizing)) + tuple(targets)


def report_rows(problem, sizing=None) -> tuple:
    """The virtual rows of the report front's NLP (:func:`codesign.review.front_parts`): its objectives'
    then, where they share it, the spring window's (:func:`shared_front_extra`), valued from ``sizing``;
    without one, at the placeholder 1.0, which gives the same structure wherever the values from the
    sizing are positive (the values are the NLP's parameters, :func:`structure_key`)."""
    objectives = tuple(problem.pareto_objectives)
    refs = front_refs(problem, sizing) if sizing is not None else None
    return front_rows(problem, objectives, refs) + shared_front_extra(problem, objectives, sizing)


def report_builds(problem, report: bool = True) -> list:
    """The builds (callables, into :data:`BUILT`) of the solvers the report's front (with its
    warm-start variant) and the spring window will take for ``problem``, or without ``report`` the one
    ``design.json``'s window takes: work the command does after the solve, done ahead
    (:func:`codesign.parallel.meanwhile`), so that the report's child, forked later, inherits them too.
    A build reads the structure alone, so where it is made does not change a bit of it; a key the real
    values miss (a reference not positive) only leaves the later build to be made then, as before.
    """
    from .nlp import CoDesignNLP

    def front():
        nlp = CoDesignNLP(problem, report_rows(problem))
        if report:
            nlp.warm_solver()

    def window():  # the window's NLP of its own (codesign.window.window_end)
        CoDesignNLP(problem, shared_window_rows(problem, None, window_rows(problem)))

    shared = bool(shared_front_extra(problem, problem.pareto_objectives, None))  # the window on the front's NLP
    return ([front] if report or shared else []) + ([window] if window_rows(problem) and not shared else [])


def prebuild_report(problem, report: bool = True) -> None:
    """Every build of :func:`report_builds`, now."""
    for build in report_builds(problem, report):
        build()


def structure_key(nlp) -> tuple:
    """What the built solver of ``nlp`` (a CoDesignNLP) depends on, beyond the values it is passed.

    The paper's NLP takes every fixed value, every free parameter's bounds and
    every requirement's bound (and power point force, impedance band) as
    CasADi parameters, so problems differing only there — sweep points,
    catalog candidates, a front's or a window's virtual rows of the same
    kinds — share one ``nlpsol``.  The completed plant's NLP takes its values
    likewise (:func:`codesign.nlp_full.structure_key`; its key adds the
    tolerance scenarios, whose factors are constants).  A duty cycle's rows
    keep the cycle's samples as constants (their bound is a parameter like the
    others'): the key holds the cycle's content, so the points of a sweep over
    the same cycle, or over its bounds, share one
    solver too.  The thread is in the key: a CasADi Function is not to be
    called from two threads at once.
    """
    import threading

    thread = threading.get_ident()
    if nlp._full:  # its own values and structure (codesign.nlp_full)
        from .nlp_full import structure_key as full_key

        return (*full_key(nlp), thread)
    params = tuple((p.name, p.fixed) for p in nlp.problem.parameters)
    reqs = []
    for r in nlp.requirements:
        row = (r.name, r.metric, r.sense, r.dimension, r.band is None, r.point_force is None,
               getattr(r, "forces", None))
        if r.metric.startswith("duty_"):
            row += (cycle_fingerprint(nlp.problem.duty_cycle),)  # the bound is a parameter, as the others'
        reqs.append(row)
    return ("ideal", params, tuple(reqs), thread)


def cycle_fingerprint(cycle) -> str:
    """SHA-256 of what :func:`codesign.duty.nlp_rows` reads of a duty cycle: its samples (time, force,
    position), whether it is periodic and its duration — equal cycles read from one file twice agree."""
    h = hashlib.sha256()
    for a in (cycle.time, cycle.force, cycle.position):
        a = np.ascontiguousarray(a, dtype=float)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr((bool(cycle.periodic), float(cycle.duration))).encode())
    return h.hexdigest()


def structure_values(nlp) -> np.ndarray:
    """The values of the structure's parameters for this problem (see :func:`structure_key`)."""
    if nlp._full:
        from .nlp_full import structure_values as full_values

        return full_values(nlp)
    out = []
    for p in nlp.problem.parameters:
        out += [math.log(p.value)] if p.fixed else [math.log(p.lower), math.log(p.upper)]
    for r in nlp.requirements:
        aux = r.point_force if r.point_force is not None else r.band
        out += [r.required, 1.0 if aux is None else aux]
    return np.array(out, dtype=float)
