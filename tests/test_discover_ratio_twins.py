"""The anisotropy ratio re-fitted on twins at the units' placements (sim.discovery.anisotropy_twins)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from sim.discovery.anisotropy_twins import fit_ln_ratio, reestimate_ratio, twin_ratio_estimate, unit_responses


def _profile(t):  # a response that bends with ln r, as the simulated ones do (L = 4 levels), metres
    shape = np.array([1.0, 2.0, 1.6, 0.9]) * 1e-3
    return shape * (5.0 * t - 1.2 * t * t) * np.exp(0.3j * t)


def test_fit_ln_ratio_recovers_the_ratio_between_and_beyond_the_references_with_the_axis_fixed():
    t_ref = np.array([0.5, 0.9])
    p2 = np.array([_profile(t) for t in t_ref])
    axis = 37.0
    for t_true in (0.6, 0.5, 1.0):
        # a target that IS the piecewise-linear curve at t_true, turned to the axis: recovered exactly
        from sim.discovery.response import interpolate_curve

        target = interpolate_curve(t_ref, p2, t_true) * np.exp(-2j * math.radians(axis))
        assert fit_ln_ratio(t_ref, p2, target, axis) == pytest.approx(t_true, abs=1e-4)
    # the wrong axis' frame is a different (worse) target: the axis is not refitted
    target = interpolate_curve(t_ref, p2, 0.7) * np.exp(-2j * math.radians(axis))
    assert abs(fit_ln_ratio(t_ref, p2, target, axis + 40.0) - 0.7) > 0.05


def test_twin_ratio_estimate_weights_units_by_their_captures_and_drops_failed_twins():
    t_ref = np.array([0.5, 0.9])
    axis = 100.0
    # 4 specimens (3, 1, 1, 1 captures): specimen 0's twins respond twice as strongly as the others'
    scale = np.array([2.0, 1.0, 1.0, 1.0])
    responses = np.array([[s * _profile(t) for t in t_ref] for s in scale])
    fold_sets = [np.array([0, 1, 2]), np.array([3]), np.array([4]), np.array([5])]
    t_true = 0.7
    from sim.discovery.response import interpolate_curve

    caps = np.concatenate([[interpolate_curve(t_ref, responses[u], t_true)] * len(f) for u, f in enumerate(fold_sets)])
    material = caps * np.exp(-2j * math.radians(axis))
    est = twin_ratio_estimate(material, fold_sets, responses, t_ref, axis)
    assert est["ratio"] == pytest.approx(math.exp(t_true), rel=1e-3)
    assert est["units"] == 4 and not est["extrapolated"]
    # a failed twin (NaN) leaves its unit out; 3 units are the least that still give an estimate
    bad = responses.copy()
    bad[1, 0, 0] = np.nan
    est = twin_ratio_estimate(material, fold_sets, bad, t_ref, axis)
    assert est["units"] == 3 and est["ratio"] == pytest.approx(math.exp(t_true), rel=1e-3)
    bad[2, 1, 2] = np.nan
    assert twin_ratio_estimate(material, fold_sets, bad, t_ref, axis)["ratio"] is None


def test_unit_responses_turn_the_pairs_difference_to_the_axis_frame():
    axis = 30.0
    iso = np.array([1e-4, 2e-4])
    an = iso + np.array([3e-3, 5e-3]) * np.exp(-2j * math.radians(axis))
    out = unit_responses(np.array([[iso, an]]), axis)
    np.testing.assert_allclose(out[0, 0], [3e-3, 5e-3], atol=1e-12)


@pytest.fixture(scope="module")
def off_centre_anisotropic_case():
    """Simulated: a stiff anisotropic fabric (c 35 mm, ratio 2.2 at 30 deg) laid 1.5 mm off centre in four
    directions, with the material's c_2 known exactly (the captures' minus their isotropic pairs')."""
    import dataclasses

    from scanner_io.meshio import SampleMeta
    from sim.discovery.response import SimSettings, at_placements, base_params, simulate_captures
    from sim.discovery.select import locked_coefficients
    from sim.fitting.capture import FIT_LEVELS_Z_M

    meta = SampleMeta(warp_angle_deg=30.0)
    c, ratio, axis = 0.035, 2.2, 30.0
    placements = [0.0015 * np.exp(1j * a) for a in (0.3, 1.9, 3.5, 5.1)]
    seeds = [11, 12, 13, 14]
    settings = SimSettings(spacing=0.01)
    base = base_params(c, meta)
    truth = dataclasses.replace(base, bending_ratio=ratio, bending_axis_deg=axis)
    iso = dataclasses.replace(base, grid_angle_deg=axis)  # the pair's grid, so that the seed's own c_2 cancels
    levels = list(FIT_LEVELS_Z_M)
    caps = simulate_captures(at_placements(truth, placements) + at_placements(iso, placements), seeds + seeds,
                             levels, meta, settings)
    assert all(x is not None for x in caps)
    for k, w in enumerate(placements):
        caps[k]["placement_offset_m"] = [w.real, w.imag]
    c2 = locked_coefficients(caps)[:, :, 1]
    material = np.stack([np.zeros((4, len(levels))), c2[:4] - c2[4:]], axis=2)
    return SimpleNamespace(caps=caps[:4], placements=np.array(placements), c=c, ratio=ratio, axis=axis, meta=meta,
                           levels=levels, seeds=seeds, settings=settings, material=material)


def _reestimate(case, first_ratio):
    sel = SimpleNamespace(verdict={"params": {"ratio": first_ratio, "axis_deg": case.axis}}, material=case.material)
    return reestimate_ratio(sel, case.caps, None, case.placements, case.c, case.meta, case.levels, case.seeds,
                            case.settings)


def test_reestimate_on_off_centre_anisotropic_captures_recovers_the_ratio_from_a_low_first_estimate(
        off_centre_anisotropic_case):
    """The first estimate is 1.9 (low, as the centred curve reads it); the twins at the captures' placements,
    with the captures' seeds, bring it back within the interpolation error in one pass."""
    case = off_centre_anisotropic_case
    est = _reestimate(case, 1.9)
    assert est["simulations"] == 12 and est["units"] == 4 and len(est["passes"]) == 1
    assert est["reference_ratios"][0] < case.ratio < est["reference_ratios"][1]
    assert est["ratio"] == pytest.approx(case.ratio, rel=0.04), est["ratio"]
    assert est["ratio"] > 2.05  # it moved off the low first estimate


def test_reestimate_simulates_a_second_bracket_when_the_first_fit_is_extrapolated(off_centre_anisotropic_case):
    """A first estimate far below the truth (1.4 against 2.2) puts the fit beyond the larger reference (1.6): the
    second pass's references bracket the truth and its fit is within the interpolation error."""
    case = off_centre_anisotropic_case
    est = _reestimate(case, 1.4)
    first, second = est["passes"]
    assert first["extrapolated"] and first["ratio"] > first["reference_ratios"][1]
    assert est["simulations"] == 24 and est["reference_ratios"] == second["reference_ratios"]
    assert second["reference_ratios"][0] < case.ratio < second["reference_ratios"][1]
    assert not est["extrapolated"]
    assert est["ratio"] == pytest.approx(case.ratio, rel=0.04), (first, second)
