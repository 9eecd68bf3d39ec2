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
