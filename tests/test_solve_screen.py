"""The shared screen's choice on hand-made results, and why the solve's first stage does not use it:
a loosened requirement never lowers the leximin optimum (a design meeting the tighter task meets the
looser one at margins as large or larger), which a screened first stage broke on the completed plant."""

import numpy as np
import yaml

from codesign import load_problem, multistart, solve

FULL = "problems/mit_leglab_full.yaml"


def test_a_looser_impedance_ceiling_never_lowers_the_completed_plant_s_optimum(tmp_path):
    """With the valve at 619.8 rad/s, the first stage's screen dropped the start that leads to the
    optimum at a 20 kN/m ceiling (levels 0.1018 instead of 0.2019), below the 12.6 kN/m task's 0.1922."""
    levels = {}
    for ceiling in ("12.6 kN/m", "20 kN/m"):
        with open(FULL, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
        data["requirements"]["impedance"]["max"] = ceiling
        data["design"]["valve_bandwidth"] = "619.8266987928839 rad/s"
        path = tmp_path / f"full_{ceiling.split()[0]}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
        solution = solve(load_problem(path))
        assert solution.status == "optimal", ceiling
        levels[ceiling] = solution.leximin
    tight, loose = levels["12.6 kN/m"], levels["20 kN/m"]
    assert loose[0] >= tight[0] - 1e-7, (tight, loose)


def _fake(levels, screens):
    """``full``/``screen`` over start indices: the full solve's level (None: failed), the screen's."""
    solved = []

    def full(i):
        solved.append(i)
        return None if levels[i] is None else (i, levels[i])

    def screen(i):
        ok, level = screens[i]
        return ok, "Solve_Succeeded" if ok else "Infeasible_Problem_Detected", np.array([level])

    return full, screen, solved


def test_best_start_solves_in_full_only_where_the_screen_may_beat_the_best():
    levels = [1.0, 0.5, 2.0, 1.0 + 1e-12, None, 3.0]
    screens = [(True, 1.0), (True, 0.5), (True, 1.9), (True, 1.0 + 1e-5), (False, 9.0), (True, 2.0)]
    full, screen, solved = _fake(levels, screens)
    got = multistart.best_start(range(6), full, screen, lambda r: r[1], 0)
    assert got == (2, 2.0)
    assert solved == [0, 2]  # 1 lower, 3 a tie, 4 infeasible, 5 not above 2.0 by the margin
    # The first start failing: every start in full, as without the screen.
    levels[0] = None
    full, screen, solved = _fake(levels, screens)
    got = multistart.best_start(range(6), full, screen, lambda r: r[1], 0)
    assert got == (2, 2.0) and solved == [0, 1, 2]
