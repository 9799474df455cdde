"""A catalog combination's full solve seeded by its screen (issue 17), against the cold solve.

:func:`codesign.optimize_warm.solve_seeded` takes the screen's first stage from the GP's start
as the cold solve's first run and checks it against the hypercube's first point only.  Each
answer is compared with an independent cold :func:`codesign.optimize.solve` of the same
combination on a freshly built NLP (the structure cache emptied first).
"""

import math
from pathlib import Path

import pytest

from codesign import load_problem, nlp_structure, optimize
from codesign.catalog import Candidate, _variant, load_catalogs
from codesign.catalog_screen import first_stage, screen_level
from codesign.optimize_warm import solve_seeded
from codesign.sizing import size

PARTS = Path("problems/mit_leglab_parts.yaml").resolve()


def _combinations():
    problem = load_problem(PARTS)
    springs, valves = load_catalogs(problem)
    # A spread of the shipped catalog: soft to stiff springs, one to four in parallel, each valve.
    picks = [Candidate(s, n, v) for s in springs[::2] for n in (1, 4) for v in valves]
    out = []
    for c in picks:
        variant = _variant(problem, c)
        vs = size(variant, windows=False)
        if vs.feasible:
            out.append((c.label(), variant, vs))
    return out


COMBINATIONS = _combinations()


def test_some_combinations_are_checked():
    assert len(COMBINATIONS) >= 4


@pytest.mark.parametrize("label,variant,vs", COMBINATIONS, ids=[c[0] for c in COMBINATIONS])
def test_seeded_solve_is_the_cold_solve(label, variant, vs):
    found = first_stage(variant, vs)
    if found is None:
        return  # no seed: the catalog solves it cold
    assert found[0] == screen_level(variant, vs)  # the screen's level is this stage's
    seeded = solve_seeded(variant, vs, found[1])
    nlp_structure.BUILT.clear()  # the cold reference builds its own NLP
    cold = optimize.solve(variant, diagnose=False, sizing=vs)
    if seeded is None:
        return  # refused by its guard: the catalog solves it cold, which is the reference itself
    assert cold.status == seeded.status == "optimal"
    assert seeded.sizing is vs
    assert len(seeded.leximin) == len(cold.leximin)
    assert all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(seeded.leximin, cold.leximin))
    for key, value in cold.analysis.design.to_dict().items():
        assert math.isclose(seeded.analysis.design.to_dict()[key], value, rel_tol=1e-7), key
    assert set(seeded.sensitivities) == set(cold.sensitivities)


def test_the_guard_refuses_a_seed_the_probe_beats():
    """A first stage far below what the hypercube's first point reaches is refused (None)."""
    _label, variant, vs = next(c for c in COMBINATIONS if first_stage(c[1], c[2]) is not None)
    x, lam_g, params = first_stage(variant, vs)[1]
    worse = x.copy()
    nlp = optimize.CoDesignNLP(variant)
    worse[nlp.n_free] -= 10.0  # the same point, claiming a level 10 below its own
    assert solve_seeded(variant, vs, (worse, lam_g, params)) is None


def test_a_screen_without_a_level_is_screened_from_the_chosen_design(monkeypatch):
    """Where the screen from a combination's GP start finds no level (IPOPT's first stage failing
    there), the combination waits behind the screened ones and is screened from the chosen design
    before a full solve: the choice is unchanged, and a combination skipped so has a full first
    level no higher than the level shown (against its cold full solve)."""
    import codesign.catalog as catalog

    problem = load_problem(PARTS)
    reference = catalog.choose_parts(problem)
    chosen = reference.best.candidate.label()
    real = catalog.first_stage

    def failing(variant, sizing, also=None):
        # every GP-start screen but the reference choice's finds nothing
        is_chosen = any(o.candidate.label() == chosen and o.solution is not None
                        and variant.parameter("spring_rate").value == o.candidate.rate
                        for o in reference.outcomes)
        return real(variant, sizing, also) if is_chosen or also is not None else None

    monkeypatch.setattr(catalog, "first_stage", failing)
    choice = catalog.choose_parts(problem)
    assert choice.best.candidate.label() == chosen
    assert choice.best.solution.leximin == reference.best.solution.leximin
    screened = [o for o in choice.outcomes if o.reason and "local NLP stage" in o.reason]
    assert screened  # screened from the chosen design alone
    for o in screened[:3]:
        cold = optimize.solve(_variant(problem, o.candidate), diagnose=False)
        if cold.status == "optimal":
            assert cold.leximin[0] <= o.screen + 1e-6
