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

__all__ = ["BUILT", "BUILT_MAX", "SHARED", "cycle_fingerprint", "structure_key", "structure_values"]

#: Built solvers by structure key: the shared attributes, the grids' initial refinement slots
#: and the problem; the least recently used entry goes first beyond BUILT_MAX.
BUILT: dict[tuple, tuple] = {}
BUILT_MAX = 24

#: The attributes of a built CoDesignNLP that every NLP of its structure shares.
SHARED = ("solver", "_nlp", "_warm_solver", "_dg_dt", "_dg_ds", "_design_of", "rows", "lbg", "ubg",
          "crossover_row", "n_free", "n_req", "nx", "_grids", "_design_keys", "_n_extra", "_dense", "_has_w180")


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
