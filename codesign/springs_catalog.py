"""A dual-rate spring built from catalog parts (issue 16): the soft stage ``n`` soft parts in
parallel, the stiff stage ``m`` stiff parts in parallel, the stages in series.

A stage of ``n`` parts of rate ``k`` and usable travel ``s`` has rate ``n k``; the soft stage
goes solid (onto its stop) at its usable travel, so the transition force is ``n k s``.  Every
combination with the stiff stage stiffer than the soft one and its values inside the task's
ranges is solved in full by :func:`codesign.springs_solve.solve_profile` (the profile fixed,
the rest of the design free), then held to the stiff stage's usable travel at the stall force;
the best by leximin is chosen, as :func:`codesign.catalog.choose_parts` does for a linear
spring.  Compute only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["Stage", "StageOutcome", "choose_stages", "stage_options"]


@dataclass(frozen=True)
class Stage:
    """``count`` catalog parts in parallel."""

    part: object  # codesign.catalog.SpringPart
    count: int

    @property
    def rate(self) -> float:
        return self.count * self.part.rate

    @property
    def travel(self) -> float:
        return self.part.max_travel

    @property
    def solid_force(self) -> float:
        """The force at which the stage reaches its usable travel, N."""
        return self.rate * self.travel

    def label(self) -> str:
        return f"{self.count} × {self.part.part}"


@dataclass(frozen=True)
class StageOutcome:
    """One combination: its solution (None when skipped) and why it does not serve, if it does not."""

    soft: Stage
    stiff: Stage
    solution: object | None
    reason: str | None = None

    @property
    def feasible(self) -> bool:
        return self.reason is None and self.solution is not None and self.solution.status == "optimal"


def stage_options(parts, max_in_parallel: int) -> list[Stage]:
    """Every stage of 1 … ``max_in_parallel`` parts of one kind."""
    return [Stage(p, n) for p in parts for n in range(1, max_in_parallel + 1)]


def _inside(value, span) -> bool:
    lo, hi, _ = span
    return lo * (1 - 1e-9) <= value <= hi * (1 + 1e-9)


def _certain_miss(problem, soft: Stage, stiff: Stage) -> str | None:
    """A reason the stack cannot serve whatever the rest of the design: the stall force is at least the
    force requirement's, so the stiff stage carries at least that much (and the soft stage is solid)."""
    force = problem.requirement("force")
    if force is None or force.required <= soft.solid_force:
        return None
    if force.required / stiff.rate > stiff.travel * (1 + 1e-9):
        return (f"the stiff stage would travel at least {1e3 * force.required / stiff.rate:.3g} mm at the required "
                f"force, beyond its parts' usable {1e3 * stiff.travel:.3g} mm")
    travel = problem.requirement("spring_travel")
    least = soft.travel + force.required / stiff.rate  # the soft stage solid, the stiff one at the force
    if travel is not None and least > travel.required * (1 + 1e-9):
        return f"the stack would travel at least {1e3 * least:.3g} mm at the required force (spring_travel)"
    return None


def choose_stages(problem, parts=None, max_in_parallel: int | None = None, starts: int = 1):
    """The best dual-rate stack of catalog parts: ``(best StageOutcome or None, all outcomes)``."""
    from .springs_solve import solve_profile

    if parts is None:
        from .catalog import load_catalogs

        parts = load_catalogs(problem)[0] or ()
    n_max = max_in_parallel or (problem.catalog or {}).get("max_in_parallel", 1)
    spring = problem.spring
    outcomes = []
    for soft in stage_options(parts, n_max):
        for stiff in stage_options(parts, n_max):
            if stiff.rate <= soft.rate:
                continue  # not a soft and a stiff stage
            values = {"soft_rate": soft.rate, "stiff_rate": stiff.rate, "transition_force": soft.solid_force}
            outside = [k for k, v in values.items() if not _inside(v, spring[k])]
            if outside:
                outcomes.append(StageOutcome(soft, stiff, None, f"{', '.join(outside)} outside the task's range"))
                continue
            reason = _certain_miss(problem, soft, stiff)
            if reason:
                outcomes.append(StageOutcome(soft, stiff, None, reason))
                continue
            fixed = {k: (v, v, f"{v!r} (catalog)") for k, v in values.items()}
            variant = dataclasses.replace(problem, spring={**spring, **fixed})
            sol = solve_profile(variant, starts=starts, rounds=1, compare=False)
            a = sol.analysis
            stall = a.values["supply_pressure"] * a.values["piston_area"]
            reason = None
            if stall / stiff.rate > stiff.travel * (1 + 1e-9):
                reason = (f"the stiff stage would travel {1e3 * stall / stiff.rate:.3g} mm at the stall force, "
                          f"beyond its parts' usable {1e3 * stiff.travel:.3g} mm")
            elif sol.status != "optimal":
                short = sorted((m.margin if m.margin is not None else 0.0, n) for n, m in a.margins.items()
                               if not m.met)
                reason = "no design meets every requirement with this stack" + (
                    f" (closest: {short[0][1]} margin {short[0][0]:.3g} at {a.worst_force[short[0][1]]:.4g} N)"
                    if short else "")
            outcomes.append(StageOutcome(soft, stiff, sol, reason))
    feasible = [o for o in outcomes if o.feasible]
    best = max(feasible, key=lambda o: o.solution.leximin) if feasible else None
    return best, tuple(outcomes)
