"""The completed plant's loop analysis, vectorised (issue 17), against the scalar route it replaced.

``tests/oracle_loopshape.py`` keeps the route as it stood: every bracket
polished on its own by scipy's ``brentq`` and ``minimize_scalar``, on the
real/imaginary-part response copied from ``codesign.plant``.  The vectorised
:func:`codesign.loopshape.loop_shape` must give every figure to 1e-9 relative
and the same number of crossovers and phase crossovers, on every combination
of the completed plant's terms (tests/test_full_plant.py's random designs) and
on lightly damped resonances that make several unit-gain crossovers.
"""

import math

import numpy as np
import oracle_loopshape as orc
import pytest
import test_full_plant as tf

from codesign import loopshape, plant, plant_polar, scenarios

REL = 1e-9


def _args(values):
    static = plant.static_expressions(values["spring_rate"], values["piston_area"], values["supply_pressure"],
                                      values["valve_rated_flow"], values["valve_time_constant"], 0.0, 1.0)
    omega_o, V = float(static["omega_o"]), float(static["V"])
    groups = plant.extended_groups(values, omega_o, values["spring_rate"], values.get("oil_stiffness"))
    return (values["kappa"], values["I"], V, groups, 2 * math.pi * tf.IMP_BAND_HZ / omega_o,
            2 * math.pi * tf.PASS_BAND_HZ / omega_o)


CASES = [(f"{combo}-{inst.name}", _args(inst.values)) for combo, d in tf.DESIGNS
         for inst in scenarios.instances(tf.PROBLEM, tf._codesign(d).to_dict())]

# Lightly damped resonances (oil column ζ 0.5–1 %): |L| rises above 1 again, three unit-gain
# crossovers; with a delay and a hold the phase also wraps a hundred times up the grid.
RESONANT = [
    ("oil", (1.0, 0.1, 5.0, {"r": 0.9, "Wh": 3.0, "zh": 0.01}, 0.5, 2.0)),
    ("oil+delay", (1.0, 0.1, 5.0, {"r": 0.9, "Wh": 3.0, "zh": 0.01, "td": 0.05}, 0.5, 2.0)),
    ("every term", (1.0, 0.1, 5.0, {"r": 0.95, "Wh": 4.0, "zh": 0.005, "Wv": 10.0, "zv": 0.05, "th": 0.1,
                                    "td": 0.05}, 0.5, 2.0)),
]


def _close(a, b):
    if isinstance(a, float) and not math.isfinite(a):
        return a == b
    return abs(a - b) <= REL * abs(a)


def _same_fast_cell(args, old, new):
    """Both phase crossovers lie in one grid cell over which the hold and delay turn the phase by
    more than a radian: the cell holds several sign changes of Im L (roots, and the hold's notches
    where L passes through 0), and each solver may settle on a different one.  Such cells lie
    decades above the crossover, where |L| ≪ 1; the gain margin (the smallest) is compared apart."""
    kappa, I, V, groups, *_ = args
    lo, hi = loopshape.frequency_span(kappa, I, V, groups)
    W = loopshape._grid(lo, hi)
    k_old, k_new = np.searchsorted(W, old), np.searchsorted(W, new)
    cell = math.log(W[k_old] / W[k_old - 1])
    lag = groups.get("td", 0.0) + 0.5 * groups.get("th", 0.0)
    return k_old == k_new and new * lag * cell > 1.0


@pytest.mark.parametrize("name, args", CASES + RESONANT, ids=[c[0] for c in CASES + RESONANT])
def test_vectorised_loop_shape_matches_the_scalar_route(name, args):
    new, old = loopshape.loop_shape(*args), orc.scalar_loop_shape(*args)
    for field in ("stable", "unstable_poles", "nyquist_unstable"):
        assert getattr(new, field) == getattr(old, field), field
    for field in ("bandwidth", "resonance_peak_db", "impedance_peak", "phase_margin_deg", "gain_margin_db"):
        assert _close(getattr(old, field), getattr(new, field)), (field, getattr(old, field), getattr(new, field))
    if old.passivity_index is None:
        assert new.passivity_index is None
    else:
        assert abs(new.passivity_index - old.passivity_index) <= REL * max(abs(old.passivity_index), 1.0)
    assert len(new.crossovers) == len(old.crossovers)
    assert all(_close(a, b) for a, b in zip(old.crossovers, new.crossovers))
    assert len(new.phase_crossovers) == len(old.phase_crossovers)
    for a, b in zip(old.phase_crossovers, new.phase_crossovers):
        assert _close(a, b) or _same_fast_cell(args, a, b), (a, b)


def test_resonances_make_several_crossovers():
    for _, args in RESONANT:
        shape = loopshape.loop_shape(*args)
        assert len(shape.crossovers) == 3
        assert math.isfinite(shape.gain_margin_db)
    assert len(loopshape.loop_shape(*RESONANT[-1][1]).phase_crossovers) > 50


@pytest.mark.parametrize("name, args", CASES[::7] + RESONANT, ids=[c[0] for c in CASES[::7] + RESONANT])
def test_complex_response_matches_the_real_and_imaginary_parts(name, args):
    kappa, I, V, groups, *_ = args
    lo, hi = loopshape.frequency_span(kappa, I, V, groups)
    W = np.geomspace(lo, hi, 3001)
    T, Z, L = plant.full_response_complex(kappa, I, V, groups, W)
    ref = orc._old_full_response(kappa, I, V, groups, W)
    for got, key in ((T, "T"), (Z, "Z"), (L, "L")):
        want = ref[f"{key}_re"] + 1j * ref[f"{key}_im"]
        assert np.all(np.abs(got - want) <= 1e-12 * np.abs(want) + 1e-300), key
    # and the CasADi form the NLP differentiates, at a few points
    import casadi as ca

    w = ca.SX.sym("w")
    fn = ca.Function("r", [w], [ca.vertcat(*plant.full_response_expressions(kappa, I, V, groups, w).values())])
    for wk in W[::500]:
        got = np.array(fn(wk)).ravel()
        t, z, l1 = plant.full_response_complex(kappa, I, V, groups, np.array([wk]))
        want = np.array([t[0].real, t[0].imag, z[0].real, z[0].imag, l1[0].real, l1[0].imag])
        assert np.allclose(got, want, rtol=1e-12, atol=1e-14 * np.max(np.abs(want)))


# -- the NLP's rows: the factors' log-magnitudes and the polar loop against the complex response -------

@pytest.mark.parametrize("name, args", CASES[::3] + RESONANT, ids=[c[0] for c in CASES[::3] + RESONANT])
def test_polar_rows_match_the_complex_response(name, args):
    import casadi as ca

    kappa, I, V, groups, *_ = args
    lo, hi = loopshape.frequency_span(kappa, I, V, groups)
    W = np.geomspace(lo, hi * 1e-2, 1500)  # the NLP's grids stay decades below the span's top
    ref = orc._old_full_response(kappa, I, V, groups, W)
    T, Z, L = (ref[f"{k}_re"] + 1j * ref[f"{k}_im"] for k in "TZL")
    want = {"lnL2": np.log(np.abs(L) ** 2), "lnT2": np.log(np.abs(T) ** 2), "lnZ2": np.log(np.abs(Z) ** 2),
            "index": -Z.imag / np.abs(Z)}
    got = plant_polar.polar_response(kappa, I, V, groups, W)
    w = ca.SX.sym("w")
    sym = plant_polar.polar_response(kappa, I, V, groups, w)
    fn = ca.Function("rows", [w], [sym[k] for k in want])
    at = [np.array(v).ravel() for v in fn.map(len(W))(W.reshape(1, -1))]
    for k, (key, ref_k) in enumerate(want.items()):
        scale = np.maximum(1.0, np.abs(ref_k))
        assert np.all(np.abs(got[key] - ref_k) <= 1e-9 * scale), key
        assert np.all(np.abs(at[k] - ref_k) <= 1e-9 * scale), key
    assert np.allclose(plant_polar.loop_gain_log2(kappa, I, V, groups, W), want["lnL2"], rtol=0, atol=1e-9)


def test_dense_check_on_the_design_s_numbers_matches_the_whole_row_mapped():
    """The dense check evaluates the NLP's rows in numpy on the design's numbers (nlp_full.dense_worst_full):
    against the row's CasADi Function mapped with the design as an input, as the refinement evaluated it
    before; and the values at the refinement slots against that Function's there."""
    from codesign import load_problem
    from codesign.nlp import CoDesignNLP
    from codesign.nlp_full import _DENSE, dense_worst_full

    nlp = CoDesignNLP(load_problem("problems/mit_leglab_full.yaml"))
    a, b = nlp.base_ab()
    params = nlp._params(a, b, np.zeros(nlp.n_req), 1.0)
    rng = np.random.default_rng(3)
    for name in nlp._grids:
        fn, (lo, hi) = nlp._dense[name]
        for _ in range(3):
            x = rng.uniform(0.2, 0.8, nlp.nx)
            ratios = np.geomspace(lo, hi, _DENSE)
            whole = np.array(fn.map(_DENSE)(x, params, ratios.reshape(1, -1))).reshape(-1, _DENSE).min(axis=0)
            ratio, worst = dense_worst_full(nlp, name, x, params)
            tol = 1e-9 * max(1.0, abs(whole.min()))
            assert abs(worst - whole.min()) <= tol, name
            k = int(np.nonzero(ratios == ratio)[0][0])  # a grid ratio, whose whole-row value is the minimum
            assert whole[k] <= whole.min() + tol, name
            slots = rng.uniform(lo, min(hi, 10.0), 4)
            at = np.array(fn.map(4)(x, params, slots.reshape(1, -1))).reshape(-1, 4).min(axis=0)
            got = dense_worst_full(nlp, name, x, params, slots)
            assert got[:2] == (ratio, worst), name
            assert np.all(np.abs(got[2] - at) <= 1e-9 * np.maximum(1.0, np.abs(at))), name
