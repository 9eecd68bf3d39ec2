"""Detectability of the causes (sim.discovery.detectability): limits from case rows, the model-free off-centre
detection probability, and the reproduction of a committed table's placements from its seeds."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim.discovery import detectability as det

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "benchmarks" / "results" / "discover_confusion_2029.json"  # generator design v1


def _row(cause, magnitude, c_m, verdict, own_significant=False):
    params = {"bending_anisotropy": {"ratio": magnitude, "axis_deg": 0.0},
              "off_centre": {"dx_mm": magnitude, "dy_mm": 0.0},
              "bias_shear_softness": {"shear_ratio": magnitude},
              "nonlinear_bending": {"softening": magnitude}}[cause]
    return {"truth": {"cause": cause, "params": params, "bending_length_m": c_m}, "verdict": verdict,
            "candidates": [{"cause": cause, "params": params, "gain": 0.3, "signature_p": 0.001,
                            "significant": own_significant}]}


def test_limits_order_by_strength_and_separate_named_from_significant():
    rows = [_row("bias_shear_softness", 0.3, 0.025, "bias_shear_softness", True),   # strong, named
            _row("bias_shear_softness", 0.6, 0.025, "off_centre", True),           # significant, not named
            _row("bias_shear_softness", 0.8, 0.025, "none"),                       # weak, missed
            _row("bias_shear_softness", 0.2, 0.015, "none"),                       # soft bin: missed
            _row("bending_anisotropy", 1.3, 0.015, "none"),
            _row("bending_anisotropy", 1.6, 0.015, "bending_anisotropy", True),
            _row("bending_anisotropy", 2.0, 0.015, "none")]                        # a miss above a detection
    lim = det.detection_limits(rows)
    stiff = lim["bias_shear_softness"]["stiff"]
    # shear_ratio: smaller is stronger, so the weakest named is the LARGEST ratio named
    assert stiff["weakest_named"] == 0.3
    assert stiff["weakest_significant"] == 0.6
    assert stiff["strongest_missed"] == 0.8 and not stiff["overlap"]
    assert [x["magnitude"] for x in stiff["cases"]] == [0.8, 0.6, 0.3]  # weakest first
    soft = lim["bias_shear_softness"]["soft"]
    assert soft["weakest_named"] is None and soft["strongest_missed"] == 0.2
    an = lim["bending_anisotropy"]["soft"]
    assert an["weakest_named"] == 1.6 and an["strongest_missed"] == 2.0 and an["overlap"]


def test_offset_detection_probability_is_the_noncentral_f_power_of_the_placement_test():
    """With exact read-off the method's own decision (F test + penalised gain) on M = 6 re-laid captures must
    have the analytic power of the F test, noncentral F(2, 10, M d^2 / sd^2), and its size at d = 0."""
    from scipy.stats import f, ncf

    m, sd, alpha = 6, 0.001, 0.005
    crit = f.isf(alpha, 2, 2 * (m - 1))
    ds = [0.0, 0.0015, 0.0025]
    n = 600
    p = det.offset_detection_probability(ds, m, sd, 1.0, 0.0, n_draws=n, seed=3, alpha=alpha)
    for d, pp in zip(ds, p):
        expect = ncf.sf(crit, 2, 2 * (m - 1), m * d * d / sd ** 2) if d else alpha
        se = math.sqrt(max(expect * (1 - expect), 0.01) / n)
        assert abs(pp - expect) < 4 * se, (d, pp, expect)
    assert p[0] < p[1] < p[2]


def test_read_off_noise_lowers_the_detection_probability():
    clean, noisy = (det.offset_detection_probability([0.002], 6, 0.001, 1.0, s, n_draws=400, seed=5)[0]
                    for s in (0.0, 0.001))
    assert noisy < clean - 0.1


def test_crossing_interpolates_and_says_never():
    assert det.crossing([1, 2, 3], [0.1, 0.3, 0.7], 0.5) == pytest.approx(2.5)
    assert det.crossing([1, 2], [0.1, 0.2], 0.5) is None


def test_seeds_reproduce_the_committed_tables_placements():
    """Every row's true mean placement, reproduced from the generator's seeds alone, is what discovery read
    off the simulated meshes within the read-off's accuracy (0.2-0.3 mm measured in docs/discovery.md)."""
    table = json.loads(TABLE.read_text())
    seed, m = table["meta"]["seed"], table["meta"]["captures"]
    errors = []
    for r in table["rows"]:
        w = det.true_placements(seed, r["case"], m)
        assert len(w) == m
        oc = next(c for c in r["candidates"] if c["cause"] == "off_centre")["params"]
        read = complex(oc["dx_mm"], oc["dy_mm"]) / 1000
        errors.append(abs(read - w.mean()))
    assert max(errors) < 0.0005 and np.median(errors) < 0.00015, (max(errors), np.median(errors))
    cal = det.calibrate_placement_readoff([table])
    assert set(cal) == {"soft", "stiff"}
    for v in cal.values():
        assert 0.9 < v["gain"] < 1.05 and v["per_capture_sd_mm"] < 0.5


def test_calibration_refuses_a_table_whose_truths_its_seeds_do_not_give():
    table = json.loads(TABLE.read_text())
    table["meta"]["seed"] += 1
    with pytest.raises(ValueError, match="does not reproduce"):
        det.calibrate_placement_readoff([table])


def test_dev_truth_puts_the_chosen_magnitude_in_the_truth():
    t = det.dev_truth("off_centre", 2.5, 0.03, seed=4)
    assert math.hypot(t.params["dx_mm"], t.params["dy_mm"]) == pytest.approx(2.5)
    assert t.bending_length_m == 0.03 and len(t.seeds) == 8
    assert det.dev_truth("bias_shear_softness", 0.5, 0.02, seed=4).params == {"shear_ratio": 0.5}
    with pytest.raises(ValueError):
        det.dev_truth("gravity", 1.0, 0.02, seed=4)


def _curves(change_shape):
    """Profile curves whose isotropic profile is linear in ln c along a fixed shape, with 6 twins, and one
    cause whose change at magnitude 1 is ``change_shape`` (m)."""
    from sim.discovery.profile import ProfileCurves

    slope = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 1e-3  # m per unit ln c
    ln_c = np.log([0.016, 0.02, 0.025])
    g0 = math.log(0.02)
    x_c = np.array([[0.1 + slope * (g - g0)] * 6 for g in ln_c])  # (C, K, F)
    change = np.array([[[change_shape] * 6]])  # (G=1, R=1, K, F)
    return ProfileCurves(ln_c, x_c, g0, np.zeros(6), 3, {"bias_shear_softness": (np.array([1.0]), np.array([g0]), change)})


def test_profile_signal_is_what_no_bending_length_can_mimic():
    from sim.discovery.select import folds

    # captures scattered about their twins (0.1 m) by the same sd at every level: equal noise weights, so
    # orthogonal in metres is orthogonal in noise units
    feats = 0.1 + np.outer([1, -1, 1, -1, 2, -2], np.ones(6)) * 5e-4
    fs = folds(6, None)
    mimic = det.profile_signal(_curves(0.5 * np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 1e-3), feats, fs,
                               "bias_shear_softness", 1.0)
    assert mimic["change_noise_units"] > 1 and mimic["change_beyond_bending_length"] < 1e-9
    own = np.array([2.0, -1.0, 5.0, 0.0, -3.0, 0.0]) * 1e-3  # orthogonal to the bending length's shape
    sig = det.profile_signal(_curves(own), feats, fs, "bias_shear_softness", 1.0)
    assert sig["change_beyond_bending_length"] == pytest.approx(sig["change_noise_units"], rel=1e-9)
    # half the magnitude, half the signal (the change is linear in m from 0)
    half = det.profile_signal(_curves(own), feats, fs, "bias_shear_softness", 0.5)
    assert half["change_beyond_bending_length"] == pytest.approx(0.5 * sig["change_beyond_bending_length"])
    assert sig["ideal_z"] > half["ideal_z"] > 0


def test_false_causes_counts_none_cases_and_lists_what_was_named():
    rows = [{"truth": {"cause": "none", "params": {}, "bending_length_m": 0.015}, "verdict": "none", "candidates": []},
            {"truth": {"cause": "none", "params": {}, "bending_length_m": 0.015}, "verdict": "bending_anisotropy",
             "candidates": [{"cause": "bending_anisotropy", "signature_p": 0.0049, "significant": True}],
             "source": "dev seed 60"},
            {"truth": {"cause": "none", "params": {}, "bending_length_m": 0.03}, "verdict": "none", "candidates": []},
            _row("off_centre", 3.0, 0.03, "off_centre", True)]
    fc = det.false_causes(rows)
    assert fc["soft"]["cases"] == 2 and fc["stiff"] == {"cases": 1, "named": []}
    assert fc["soft"]["named"] == [{"verdict": "bending_anisotropy", "c_mm": 15.0, "signature_p": 0.0049,
                                    "source": "dev seed 60"}]


def test_record_returns_keeps_what_the_wrapped_function_returned_and_restores_it():
    import types

    from sim.discovery.detectability import RecordReturns

    module = types.SimpleNamespace(double=lambda x: 2 * x)
    original = module.double
    with RecordReturns(module, "double") as rec:
        assert module.double(2) == 4 and module.double(3) == 6  # the wrapper passes the result through
    assert rec.returned == [4, 6] and module.double is original


def test_mean_radius_only_cuts_free_rms_curves_to_the_committed_features():
    """A --free-rms record's curves carry L mean radii then L free-harmonic rms; cut to the first L they must
    give the committed (mean-radius) profile family exactly what curves simulated without the rms give."""
    from test_discover_profile import captures_with, twin_curves

    from sim.discovery.profile import ProfileCurves, profile_candidates
    from sim.discovery.select import ALPHA, MIN_GAIN, folds

    rng = np.random.default_rng(7)
    cur, _ = twin_curves(rng, 6)
    extra = lambda a: np.concatenate([a, rng.normal(0.01, 0.002, a.shape)], axis=-1)  # noqa: E731
    wide = ProfileCurves(cur.ln_c, extra(cur.x_c), cur.base_ln_c, extra(cur.seed_var), cur.n_seeds,
                         {k: (m, g, extra(d)) for k, (m, g, d) in cur.causes.items()})
    cut = det.mean_radius_only(wide)
    assert cut.x_c.shape == cur.x_c.shape and np.array_equal(cut.x_c, cur.x_c)
    caps = captures_with(cur.base(cur.base_ln_c) + rng.normal(0, 1e-4, cur.x_c.shape[1:]), rng)
    a = profile_candidates(caps, cur, folds(6), MIN_GAIN, ALPHA / 2)[1]
    b = profile_candidates(caps, cut, folds(6), MIN_GAIN, ALPHA / 2)[1]
    assert [(c["cause"], c["signature_p"], c["params"]) for c in a] == [(c["cause"], c["signature_p"], c["params"]) for c in b]


def test_the_misfit_diagnosis_turns_a_recorded_none_with_a_model_gap_into_unexplained():
    """--misfit --diagnose on a record: a `none` whose captures repeat a mean-radius shape no cause makes is
    `unexplained` under the base-misfit rule; a `none` within the noise stays `none`."""
    from test_discover_profile import L, _residual_no_cause_fits, captures_with, curves

    rng = np.random.default_rng(11)
    cur = curves()
    x = cur.base(cur.base_ln_c)[0]
    noise = rng.normal(0, 0.3e-3, (6, L))
    truth = {"cause": "none", "params": {}, "bending_length_m": float(np.exp(cur.base_ln_c))}
    gap = captures_with(x[None] + 1.5e-3 * math.sqrt(L) * _residual_no_cause_fits(rng)[None] + noise, rng)
    d = det.diagnose_misfit({"truth": truth, "verdict": "none", "curves": cur, "captures": gap})
    assert d["misfit_test"]["significant"] and d["verdict_with_rule"] == "unexplained"
    clean = captures_with(x[None] + noise, rng)
    d = det.diagnose_misfit({"truth": truth, "verdict": "none", "curves": cur, "captures": clean})
    assert not d["misfit_test"]["significant"] and d["verdict_with_rule"] == "none"
    assert "| none |" in det.misfit_markdown({"case": d})
