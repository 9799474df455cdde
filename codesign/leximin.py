"""The lexicographic max–min of weighted log-margins, as a sequence of max–min stages.

Each stage maximises a level ``t`` with every still-free weighted requirement
held to ``ln(margin_r) ≥ w_r t`` and every requirement fixed by an earlier stage
held to its level.  The requirements whose constraints carry a positive
multiplier at the optimum cannot rise without another falling (for a convex
stage they are tight at every optimum), so they are fixed at ``t`` and the next
stage pushes the rest.  Used by the GP (:mod:`codesign.sizing`) and the NLP
(:mod:`codesign.optimize`) alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

__all__ = ["Stage", "LeximinResult", "leximin", "LEVEL_CAP"]

#: Largest level pursued: a log-margin of 10 (a factor of 22 000) is as good as
#: unbounded for a requirement, and stops a stage from running off to infinity.
LEVEL_CAP = 10.0

#: A weighted multiplier above this share of the stage's total blocks.
_BLOCKING_SHARE = 1e-4


@dataclass(frozen=True)
class Stage:
    """What one stage solve returns.

    Attributes
    ----------
    level : float
        The optimal ``t``.
    multipliers : Mapping[str, float]
        Non-negative multiplier of each active requirement's ``ln m ≥ w t``.
    solution : Any
        Whatever the solver wants to carry to the next stage (a warm start).
    """

    level: float
    multipliers: Mapping[str, float]
    solution: Any


@dataclass(frozen=True)
class LeximinResult:
    """Levels by requirement (``ln(margin)/weight`` at the optimum) and the last stage."""

    levels: Mapping[str, float]
    stages: tuple[Stage, ...]

    @property
    def solution(self) -> Any:
        return self.stages[-1].solution


def leximin(
    solve_stage: Callable[[Mapping[str, float], tuple[str, ...], Any], Stage],
    weights: Mapping[str, float],
) -> LeximinResult:
    """Run the stages until every weighted requirement has its level.

    Parameters
    ----------
    solve_stage : callable
        ``solve_stage(fixed, active, warm)``: maximise ``t`` with the
        requirements in ``active`` at ``ln m_r ≥ w_r t`` and those in ``fixed``
        (name → level) at ``ln m_r ≥ w_r · level``; ``warm`` is the previous
        stage's solution or ``None``.  Raises if a stage fails.
    weights : mapping
        Requirement name → positive weight.

    Returns
    -------
    LeximinResult
    """
    fixed: dict[str, float] = {}
    active = tuple(weights)
    stages: list[Stage] = []
    warm = None
    while active:
        stage = solve_stage(dict(fixed), active, warm)
        stages.append(stage)
        warm = stage.solution
        if stage.level >= LEVEL_CAP - 1e-6:
            for name in active:
                fixed[name] = LEVEL_CAP
            break
        shares = {r: max(stage.multipliers.get(r, 0.0), 0.0) * weights[r] for r in active}
        total = sum(shares.values())
        blocking = [r for r in active if total > 0 and shares[r] > _BLOCKING_SHARE * total]
        if not blocking:
            # Degenerate multipliers: fix the one with the largest share, so the loop ends.
            blocking = [max(active, key=lambda r: shares[r])]
        for name in blocking:
            fixed[name] = stage.level
        active = tuple(r for r in active if r not in blocking)
    return LeximinResult(levels=dict(fixed), stages=tuple(stages))
