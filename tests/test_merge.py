"""Merging the four views, coverage, outer profiles and the hem curtain."""

from __future__ import annotations

import numpy as np
import pytest

from scanner_io.merge import (MergedSection, angular_coverage, curtain_profiles, distance_to_segments, merge_views,
                              outer_profile)

AZ = {0: 0.0, 1: np.pi / 2, 2: np.pi, 3: 1.5 * np.pi}


def _arc(r, a0, a1, n=400, noise=0.0, seed=0):
    t = np.linspace(a0, a1, n)
    rr = r(t) + np.random.default_rng(seed).normal(0, noise, n)
    return np.c_[rr * np.cos(t), rr * np.sin(t)]


def test_overlapping_views_that_agree_are_all_kept():
    r = lambda t: 0.12 + 0.01 * np.cos(8 * t)
    views = [(_arc(r, np.deg2rad(a - 55), np.deg2rad(a + 55), seed=c), c) for c, a in enumerate([0, 90, 180, 270])]
    m = merge_views(views, AZ)
    assert m.coverage == pytest.approx(1.0)
    assert len(m.xy) == 1600 and m.dropped_disagreeing == 0
    np.testing.assert_allclose(m.r, r(m.phi), atol=1e-9)


def test_a_disagreeing_view_loses_to_the_squarest_camera():
    r = lambda t: 0.12 + 0.0 * t
    good = _arc(r, np.deg2rad(-50), np.deg2rad(50))
    stray = _arc(lambda t: 0.14 + 0 * t, np.deg2rad(30), np.deg2rad(60))  # cam 1 sees something else here
    m = merge_views([(good, 0), (stray, 1)], AZ)
    # bins 30..45 deg are closer to camera 0's azimuth: its radius wins there; beyond 50 deg only cam 1
    sel = (np.rad2deg(m.phi) > 31) & (np.rad2deg(m.phi) < 44)
    np.testing.assert_allclose(m.r[sel], 0.12, atol=1e-9)
    assert m.dropped_disagreeing > 0


def test_points_beyond_the_sample_are_dropped_and_coverage_counts_bins():
    xy = _arc(lambda t: 0.12 + 0 * t, 0, np.pi)
    far = np.array([[0.5, 0.0]])
    m = merge_views([(np.r_[xy, far], 0)], AZ, r_max=0.16)
    assert len(m.xy) == len(xy)
    assert m.coverage == pytest.approx(0.5, abs=0.01)
    assert angular_coverage(np.array([]), 1.0) == 0.0


def test_outer_profile_takes_the_outermost_branch_at_bin_centres():
    phi = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    r_in, r_out = 0.10 + 0 * phi, 0.13 + 0.01 * np.sin(3 * phi)
    prof = outer_profile(np.r_[phi, phi], np.r_[r_in, r_out], 720)
    centres = (np.arange(720) + 0.5) * 2 * np.pi / 720
    np.testing.assert_allclose(prof, 0.13 + 0.01 * np.sin(3 * centres), atol=5e-6)  # a bin max: 1e-4


def test_distance_to_segments():
    seg = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    d = distance_to_segments(np.array([[0.5, 0.2], [2.0, 0.0], [-1.0, -1.0]]), seg)
    np.testing.assert_allclose(d, [0.2, 1.0, np.sqrt(2)])


def _level(z, r, a0, a1):
    xy = _arc(r, a0, a1, n=4000)
    return MergedSection(z, xy, np.zeros(len(xy), int), angular_coverage(np.arctan2(xy[:, 1], xy[:, 0])))


def test_curtain_closes_open_arcs_from_the_levels_above():
    # a skirt flaring at dR/d(-z) = 0.5 whose hem is a step: it ends at z = -20 mm on one half of the turn
    # and at -40 mm on the other; levels every 10 mm
    r = lambda z: (lambda t: 0.10 + 0.5 * (-z) + 0 * t)
    levels = []
    for z in (-0.005, -0.015, -0.025, -0.035, -0.045):
        if z > -0.02:
            levels.append(_level(z, r(z), 0, 2 * np.pi))
        elif z > -0.04:
            levels.append(_level(z, r(z), 0, np.pi))
        else:
            levels.append(MergedSection(z, np.zeros((0, 2)), np.zeros(0, int), 0.0))
    phi, rr, filled = curtain_profiles(levels)
    assert np.isfinite(rr).all()  # every level closed
    upper = (phi > 0.2) & (phi < np.pi - 0.2)
    lower = (phi > np.pi + 0.2) & (phi < 2 * np.pi - 0.2)
    # half-way between the last level that reaches a bin and the next, the flare measured at the ends
    assert not filled[0].any() and not filled[1].any()
    assert filled[2][lower].all() and not filled[2][upper].any()
    hem_upper_true, hem_lower_true = 0.10 + 0.5 * 0.04, 0.10 + 0.5 * 0.02
    # a step in the hem is the worst case for the model (it assumes a smooth hem between the arc ends):
    # right in the middle of each run, within 3 mm at its ends
    np.testing.assert_allclose(rr[4][upper], hem_upper_true, atol=3e-3)  # true hem at -40 mm
    np.testing.assert_allclose(rr[4][lower], hem_lower_true, atol=3e-3)  # true hem at -20 mm
    mid_u, mid_l = np.argmin(np.abs(phi - np.pi / 2)), np.argmin(np.abs(phi - 1.5 * np.pi))
    assert abs(rr[4][mid_u] - hem_upper_true) < 2e-4 and abs(rr[4][mid_l] - hem_lower_true) < 2e-4
    # the curtain hangs straight: all levels below the hem take the same radius
    np.testing.assert_allclose(rr[3][lower], rr[4][lower])


def test_blocked_views_are_interpolated_in_z():
    r = lambda z: (lambda t: 0.10 + 0.3 * (-z) + 0 * t)
    levels = [_level(z, r(z), 0, 2 * np.pi) for z in (-0.005, -0.015, -0.025)]
    # the middle level misses 20 deg (hidden from every camera), but the cloth is there above and below
    xy = levels[1].xy
    keep = ~((np.arctan2(xy[:, 1], xy[:, 0]) > 0.5) & (np.arctan2(xy[:, 1], xy[:, 0]) < 0.85))
    levels[1] = MergedSection(-0.015, xy[keep], np.zeros(keep.sum(), int), 0.9)
    phi, rr, filled, interp = curtain_profiles(levels, return_interpolated=True)
    gap = (phi > 0.52) & (phi < 0.83)
    assert interp[1][gap].all() and not filled[1].any()
    np.testing.assert_allclose(rr[1][gap], 0.10 + 0.3 * 0.015, atol=1e-6)


def test_resampled_fine_profiles_are_the_profile_at_the_coarse_bin_centres():
    from scanner_io.merge import resample_profiles

    fine = 2880
    phi_f = (np.arange(fine) + 0.5) * 2 * np.pi / fine
    r = np.vstack([0.12 + 0.01 * np.cos(8 * phi_f), 0.11 + 0.0 * phi_f])
    r[1, 100:140] = np.nan  # a stretch no level reached stays unreached
    filled = np.zeros_like(r, bool)
    filled[0, 5] = True
    phi, out, fill = resample_profiles(r, filled, fine // 720)
    np.testing.assert_allclose(phi, (np.arange(720) + 0.5) * 2 * np.pi / 720)
    np.testing.assert_allclose(out[0], 0.12 + 0.01 * np.cos(8 * phi), atol=2e-6)  # linear between neighbours
    assert np.isnan(out[1, 26:34]).all() and np.isfinite(out[1, :25]).all()
    assert fill[0, 1] and fill.sum() == 1
