"""Design-review warnings of a nonlinear-spring solve (issue 16): rules of thumb, not requirements.

Two things a leximin over the operating forces can leave unsaid:

* the small-force loop: ``ω_o = k Q_o/(P_s A²)`` (eq 12) at ``k(0)`` can lie far below the
  large-force bandwidth the task asks at its ``at_force`` — the soft stage that lowers the
  impedance also slows the force loop, and a force step inside it then takes seconds;
* PI gains on the bounds of their ranges: the optimum would lie outside the task's range, so the
  recommendation is the range's, not the trade's.
"""

from __future__ import annotations

import math

__all__ = ["SLOW_FACTOR", "warnings_of"]

#: ω_o at k(0) this many times below the large-force bandwidth required is worth a warning.
SLOW_FACTOR = 10.0

_ON_BOUND = 1e-3  # relative distance of a value to its bound that counts as on it (SLSQP stops on bounds)


def _hz(w: float) -> str:
    from .units import format_quantity

    return format_quantity(w, "frequency")


def warnings_of(sol) -> list[str]:
    """The warnings of one :class:`codesign.springs_solve.ProfileSolution`, one sentence each."""
    from . import springs
    from .metrics import Design, evaluate

    problem, a = sol.problem, sol.analysis
    out = []
    names = {r.name for r in problem.requirements}
    if "large_force_bandwidth" in names:
        req = problem.requirement("large_force_bandwidth")
        at0 = springs.design_at_force(a.values, a.profile, 0.0)
        w0 = evaluate(problem, Design.from_mapping(at0)).metrics["omega_o"]
        if w0 * SLOW_FACTOR < req.required:
            where = f" at {req.forces[0]:.4g} N" if getattr(req, "forces", None) else ""
            out.append(f"the small-force loop is slow: ω_o at k(0) ({a.profile.rate_at_zero / 1e3:.4g} kN/m) is "
                       f"{_hz(w0)} ({w0:.3g} rad/s), {req.required / w0:.3g}× below the large-force bandwidth "
                       f"required ({_hz(req.required)}{where}); a force step within the soft stage is slow "
                       f"(1/ω_o alone is {1.0 / w0:.3g} s; check with --simulate)")
    symbols = {"kappa": "κ", "I": "I"}
    for p in problem.parameters:
        if p.name in symbols and not p.fixed:
            v = a.values[p.name]
            for side, bound in (("lower", p.lower), ("upper", p.upper)):
                if math.isclose(v, bound, rel_tol=_ON_BOUND):
                    out.append(f"the PI gain {symbols[p.name]} = {v:.4g} sits on its {side} bound (design.{p.name} "
                               f"{p.text}): the trade would take it further, so widen the range or fix it")
    return out
