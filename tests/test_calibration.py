"""Calibration: the paper's corner regression and Eq. 3 homography, and the improved method."""

from __future__ import annotations

import numpy as np
import pytest

from scanner_io.calibration import (apply_h, calibrate_camera, calibrate_lens, homography_dlt, homography_eq3,
                                    two_segment_split)
from scanner_io.errors import InputError
from scanner_io.render import VirtualRig
from scanner_io.rig import load_rig, undistort_pixels


def test_two_segment_regression_finds_the_corner_of_a_v():
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0, 100, 300))
    corner = 37.3
    y = np.where(x < corner, 0.5 * (x - corner), -0.8 * (x - corner)) + 50 + rng.normal(0, 0.05, len(x))
    xs, left, right, _ = two_segment_split(x, y)
    xc = (right[1] - left[1]) / (left[0] - right[0])
    assert abs(xc - corner) < 0.1
    assert left[0] == pytest.approx(0.5, abs=0.01) and right[0] == pytest.approx(-0.8, abs=0.01)


def test_eq3_and_dlt_reproduce_a_known_homography():
    H = np.array([[900.0, 120.0, 3000.0], [-50.0, 400.0, 1800.0], [0.4, -1.1, 1.0]])
    plane = np.array([[0.18, 0.0], [0.0, 0.18], [-0.18, 0.0], [0.0, -0.18]])
    img = apply_h(H, plane)
    np.testing.assert_allclose(homography_eq3(plane, img), H, rtol=1e-9)
    np.testing.assert_allclose(homography_dlt(plane, img), H, rtol=1e-9)


def test_eq3_refuses_degenerate_corners():
    plane = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    with pytest.raises(InputError, match="degenerate"):
        homography_eq3(plane, plane * 100)


@pytest.fixture(scope="module")
def scene():
    rig = load_rig().scaled(0.25)
    vr = VirtualRig(rig, None, seed=0)
    cam = rig.cameras[1]
    boards = [vr.render_checkerboard(1, j) for j in range(6)]
    lens = calibrate_lens(boards, (9, 6), 0.02, cam.resolution)
    return rig, vr, cam, lens


def test_lens_calibration_recovers_the_distortion(scene):
    rig, vr, cam, (K, dist, rms, views) = scene
    assert views == 6
    assert rms < 0.5  # reprojection, px
    assert dist[0] == pytest.approx(-0.1, abs=0.01)
    np.testing.assert_allclose(K[:2, :2], cam.K[:2, :2], rtol=2e-3)


def test_improved_corners_within_0_2_px_and_plane_error_tiny(scene):
    rig, vr, cam, lens = scene
    cal = calibrate_camera(cam, rig.calibration_element, vr.render_calibration(1), "improved", lens=lens)
    order = cal.info["corner_order"]
    truth = vr.element_corners_px(1)[order]
    truth_w = undistort_pixels(truth, cal.K, cal.dist) @ cal.K[:2, :2].T + cal.K[:2, 2]
    assert np.abs(cal.corners_px - truth_w).max() < 0.2
    assert cal.info["edge_rms_px"] < 0.5
    xy = np.random.default_rng(2).uniform(-0.15, 0.15, (400, 2))
    uv = cam.project(np.c_[xy, np.zeros(len(xy))])
    err = np.linalg.norm(cal.image_to_plane(uv) - xy, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 1e-4  # 0.1 mm
    reproj = np.linalg.norm(cal.plane_to_image(xy) - uv, axis=1)
    assert np.sqrt(np.mean(reproj ** 2)) < 0.05 and reproj.max() < 0.5  # px


def test_paper_method_is_exact_without_distortion_and_off_with_it(scene):
    rig, vr, cam, _ = scene
    plain = load_rig().scaled(0.25)
    for c in plain.cameras:
        c.dist[:] = 0
    vr0 = VirtualRig(plain, None, seed=0)
    cal0 = calibrate_camera(plain.cameras[1], plain.calibration_element, vr0.render_calibration(1), "paper")
    truth0 = vr0.element_corners_px(1)[cal0.info["corner_order"]]
    assert np.abs(cal0.corners_px - truth0).max() < 0.2  # the paper's corner localisation, no distortion
    cal = calibrate_camera(cam, rig.calibration_element, vr.render_calibration(1), "paper")
    truth = vr.element_corners_px(1)[cal.info["corner_order"]]
    assert np.abs(cal.corners_px - truth).max() > 0.5  # straight-line regression on curved edges


def test_missing_element_and_wrong_size_are_input_errors(scene):
    rig, vr, cam, lens = scene
    black = np.full((1000, 1500), 10, np.uint8)
    with pytest.raises(InputError, match="no calibration element"):
        calibrate_camera(cam, rig.calibration_element, black, "paper")
    speck = black.copy()
    speck[500:505, 700:705] = 200
    with pytest.raises(InputError, match="no calibration element"):
        calibrate_camera(cam, rig.calibration_element, speck, "paper")
    with pytest.raises(InputError, match="rig says 1500x1000"):
        calibrate_camera(cam, rig.calibration_element, np.zeros((100, 100), np.uint8), "paper")


def test_too_few_checkerboards_is_an_input_error(scene):
    with pytest.raises(InputError, match="found in only 0"):
        calibrate_lens([np.zeros((1000, 1500), np.uint8)] * 3, (9, 6), 0.02, (1500, 1000))
