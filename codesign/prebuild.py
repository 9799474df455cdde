"""Builds a command needs later, done while it waits for its sizing child's first answer (issue 17).

``codesign solve`` asks its sizing child (:mod:`codesign.sizing_child`) for the task's GP, builds the
solve's NLP meanwhile, then waits for the answer: the child imports cvxpy first (half a second of CPU,
on a core it shares with the figures' child and the report's early child), so the command's own
process idles there.  A build the command will need later whatever the solve finds — the report
front's NLP on the hopping leg, whose duty-cycle objective gives it a structure of its own
(:func:`codesign.duty_review.front_prebuild`), and its spring window's, which the report's child would
build again — is registered with :func:`later` and made in that wait by :func:`run`
(:func:`codesign.optimize.solve` calls it between its build and its read); a build after the first is
made only while the answer is still out.  The
build goes into :data:`codesign.nlp_structure.BUILT` like any other, so the NLP the report later
asks for is the one built here, as built (its initial refinement slots kept): the same solver, the
same numbers.  Without a sizing child there is no wait: :func:`run` then leaves them, and each is
built where it is needed, as before.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

__all__ = ["clear", "later", "pending", "run"]

#: (problem, build) in the order registered.
_PENDING: list[tuple[object, Callable[[], object]]] = []


def later(problem, build: Callable[[], object]) -> None:
    """Make ``build()`` in the wait of the solve of ``problem`` (that very object) for its GP (:func:`run`)."""
    _PENDING.append((problem, build))


def pending() -> int:
    """How many builds wait for :func:`run`."""
    return len(_PENDING)


def clear() -> None:
    """Drop the builds not made yet (they are made where needed instead)."""
    _PENDING.clear()


def run(problem) -> int:
    """Make the builds registered for ``problem`` now, where a sizing child serves this process (so that
    this process would otherwise wait for it); how many were made.  A build that raises is dropped: made
    again where it is needed, it raises there.  Without a sizing child they are left, and dropped."""
    from .sizing_child import active

    mine = [build for owner, build in _PENDING if owner is problem]
    if not mine:
        return 0
    _PENDING[:] = [item for item in _PENDING if item[0] is not problem]
    if not active():
        return 0
    made = 0
    for k, build in enumerate(mine):
        if k and _answered():  # the wait is over: the rest are built where needed, as without a wait
            break
        with contextlib.suppress(Exception):  # built again where needed, and raises there
            build()
            made += 1
    return made


def _answered() -> bool:
    """Whether the sizing child's answer is in already (this process would not wait for it)."""
    from . import sizing_child

    server = sizing_child._usable()
    if server is None:
        return True
    try:
        return bool(getattr(server, "_answers", None)) or server._conn.poll(0)
    except (AttributeError, OSError, EOFError, ValueError):
        return True
