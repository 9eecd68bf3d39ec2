"""The hem pre-pass and the refined level plan (scanner_io/levelplan.py)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import cusick_capture
from scanner_io import levelplan as lp
from scanner_io.errors import InputError
from scanner_io.rig import load_rig

RIG_LEVELS = np.array([-0.003, -0.00933, -0.01567, -0.022, -0.02833, -0.03467, -0.041, -0.04733, -0.05367, -0.06])


def _hem_band(top, bottom):
    """Coverage of a drape whose hem spans ``top``..``bottom`` (m): complete above, none below."""
    def coverage(z):
        return float(np.clip((z - bottom) / (top - bottom), 0.0, 1.0)) if z > bottom else 0.0
    return coverage


def test_prepass_finds_the_hem_band_and_stops_below_the_fabric():
    calls = []

    def coverage(z):
        calls.append(z)
        return _hem_band(-0.020, -0.0405)(z)

    pre = lp.prepass(coverage, -0.003, -0.08, step=0.002)
    assert pre.hem_low_z == pytest.approx(-0.039)  # the lowest step above -40.5 mm
    assert pre.full_z == pytest.approx(-0.019)  # the lowest step still fully covered
    # two dark heights in a row end it, far above the travel limit
    assert min(calls) == pytest.approx(-0.043) and np.all(pre.coverage[-2:] == 0)


def test_refined_levels_keep_the_plan_above_the_hem_and_densify_the_band():
    pre = lp.prepass(_hem_band(-0.020, -0.0405), -0.003, -0.08, step=0.002)
    z = lp.refine_levels(RIG_LEVELS, pre, extra=5)
    assert np.all(np.diff(z) < 0)  # top down, no repeats
    assert set(np.round(RIG_LEVELS[RIG_LEVELS >= pre.hem_low_z], 6)) <= set(np.round(z, 6))
    below = z[z < pre.hem_low_z]
    assert len(below) == 1 and below[0] == pytest.approx(-0.041)  # one empty level closes the curtain
    assert z.min() == pytest.approx(-0.041) and pre.hem_low_z in z  # the lowest section on the hem bottom
    band = z[(z <= pre.full_z + 1e-9) & (z >= pre.hem_low_z - 1e-9)]
    assert len(band) >= 5 + 2  # the extra levels plus the planned ones inside the band
    assert np.max(-np.diff(band)) < np.max(-np.diff(RIG_LEVELS))
    gaps = np.abs(z[:, None] - z[None, :]) + np.eye(len(z))
    assert gaps.min() >= lp.MIN_LEVEL_GAP_M - 1e-12


def test_no_fabric_in_the_prepass_leaves_the_plan_alone():
    pre = lp.prepass(lambda z: 0.0, -0.003, -0.02, step=0.002)
    assert pre.hem_low_z is None
    np.testing.assert_allclose(lp.refine_levels(RIG_LEVELS, pre), RIG_LEVELS)


def test_design_calibration_maps_the_plane_like_the_camera_model():
    cam = load_rig().scaled(0.1).cameras[1]
    cal = lp.design_calibration(cam)
    xy = np.array([[0.1, 0.05], [-0.12, 0.0], [0.0, 0.14], [0.05, -0.1]])
    uv = cam.project(np.c_[xy, np.zeros(len(xy))], 0.0)  # with lens distortion
    np.testing.assert_allclose(cal.image_to_plane(uv), xy, atol=1e-6)


def test_virtual_prepass_finds_the_hem_bottom_of_a_real_drape(shared_data):
    mesh = cusick_capture(shared_data, fabric=5, capture=0)
    z_min = float(mesh.vertices[:, 2].min())
    rig = load_rig().with_levels([-0.034, -0.06])  # start near the hem: a short pre-pass for the test
    pre = lp.virtual_prepass(mesh, rig)
    # the laser still hits fabric at the reported height and misses it one step lower
    assert z_min <= pre.hem_low_z <= z_min + 2 * lp.PREPASS_STEP_M
    assert pre.coverage[0] > 0.3 and pre.coverage[-1] == 0


def test_unknown_level_plan_is_an_input_error(tmp_path):
    from scanner_io.pipeline import render_virtual_scan

    with pytest.raises(InputError, match="level plan"):
        render_virtual_scan(None, tmp_path / "x", level_plan="densest")


def test_levels_to_hem_are_even_down_to_the_hem_bottom():
    pre = lp.prepass(_hem_band(-0.020, -0.0405), -0.003, -0.08, step=0.002)
    z = lp.levels_to_hem(RIG_LEVELS, pre, n=20)
    assert len(z) == 20 and z[0] == pytest.approx(-0.003) and z[-1] == pytest.approx(pre.hem_low_z)
    np.testing.assert_allclose(np.diff(z), np.diff(z)[0])
    empty = lp.prepass(lambda z: 0.0, -0.003, -0.02, step=0.002)
    np.testing.assert_allclose(lp.levels_to_hem(RIG_LEVELS, empty), RIG_LEVELS)


def _exact_scan(mesh, levels):
    """What a perfect scanner merges at ``levels``: the exact mesh slices, as points 0.1 mm apart."""
    from scanner_io.merge import MergedSection, angular_coverage
    from scanner_io.sections import slice_levels

    out = []
    for z, sec in zip(levels, slice_levels(mesh, levels, curtain=False)):
        segs = sec.segments if sec.segments is not None else np.zeros((0, 2, 2))
        a, b = segs[:, 0, :2], segs[:, 1, :2]
        n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / 1e-4).astype(int))
        xy = np.vstack([a] + [a[n > k] + (k / n[n > k])[:, None] * (b - a)[n > k] for k in range(1, n.max(initial=1))])
        phi = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2 * np.pi)
        out.append(MergedSection(float(z), xy, np.zeros(len(xy), int), angular_coverage(phi)))
    return out


def _dc_error(mesh, merged, bins):
    from scanner_io.measure import analyse_sections
    from scanner_io.merge import curtain_profiles, resample_profiles
    from scanner_io.metrics import drape_coefficient, shadow_area_mesh

    lit = [i for i, m in enumerate(merged) if len(m.xy)]
    usable = merged[: lit[-1] + 2]
    phi, r, filled = curtain_profiles(usable, bins=bins, max_gap_bins=3 if bins > 720 else 0)
    if bins > 720:
        phi, r, filled = resample_profiles(r, filled, bins // 720)
    dc = analyse_sections([m.z for m in usable], [(phi[np.isfinite(x)], x[np.isfinite(x)]) for x in r]).dc_surface
    return dc - drape_coefficient(shadow_area_mesh(mesh, pedestal_radius_m=0.09))


def test_the_hem_plan_gets_the_dc_where_the_rig_levels_miss_it(shared_data):
    """A perfect scanner on a real drape (fabric 8 capture 0): the rig's 10 levels on 0.5-degree bins miss
    its DC by 0.7 points; 20 levels down to the hem bottom with the curtain on 0.125-degree bins get it."""
    mesh = cusick_capture(shared_data, fabric=8, capture=0)
    rig_error = _dc_error(mesh, _exact_scan(mesh, RIG_LEVELS), 720)
    assert abs(rig_error) > 0.5
    pre = lp.prepass(lambda z: _exact_scan(mesh, [z])[0].coverage, -0.003, -0.08)
    hem_error = _dc_error(mesh, _exact_scan(mesh, lp.levels_to_hem(RIG_LEVELS, pre)), 2880)
    assert abs(hem_error) < 0.25
