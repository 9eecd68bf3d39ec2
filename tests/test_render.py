"""The virtual rig renderer: laser curve, occlusion, stripe images, calibration and checkerboard frames."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import cusick_capture
from scanner_io.render import VirtualRig, laser_curve, visible
from scanner_io.rig import load_rig


@pytest.fixture(scope="module")
def drape(shared_data):
    return cusick_capture(shared_data)


@pytest.fixture(scope="module")
def small_rig():
    return load_rig().scaled(0.25)


def test_laser_curve_lies_in_the_plane(drape):
    segs = laser_curve(drape, -0.02)
    assert len(segs) > 50
    np.testing.assert_allclose(segs[..., 2], -0.02, atol=1e-9)


def test_visibility_agrees_with_trimesh_ray_casting(drape, small_rig):
    cam = small_rig.cameras[0]
    z = -0.03
    segs = laser_curve(drape, z)
    pts = segs.mean(axis=1)[::3][:150]
    ours = visible(drape, cam, z, pts)
    origin = cam.camera_centre(z)
    d = pts - origin
    dist = np.linalg.norm(d, axis=1)
    locs, ray, _ = drape.ray.intersects_location(np.tile(origin, (len(pts), 1)), d / dist[:, None],
                                                 multiple_hits=False)
    first = np.full(len(pts), np.inf)
    first[ray] = np.linalg.norm(locs - origin, axis=1)
    theirs = first >= dist - 3e-4
    assert 0 < ours.sum() < len(pts)  # some of the curve is hidden from this camera, some is not
    assert np.mean(ours == theirs) > 0.97


def test_stripe_is_drawn_where_the_curve_projects(drape, small_rig):
    vr = VirtualRig(small_rig, drape, seed=3)
    on = vr.render_level(1, -0.02, True).astype(float)
    off = vr.render_level(1, -0.02, False).astype(float)
    _, uv, _ = vr.stripe_truth(1, -0.02)
    iu, iv = np.rint(uv).astype(int).T
    lit = (on - off)[iv, iu]
    assert np.median(lit) > 60  # the stripe is bright at its projected centre line
    far = (on - off)[np.clip(iv + 25, 0, 999), iu]
    assert np.median(np.abs(far)) < 8  # and only there


def test_rendering_is_seeded(drape, small_rig):
    a = VirtualRig(small_rig, drape, seed=1).render_level(0, -0.01, True)
    b = VirtualRig(small_rig, drape, seed=1).render_level(0, -0.01, True)
    c = VirtualRig(small_rig, drape, seed=2).render_level(0, -0.01, True)
    assert a.dtype == np.uint8 and a.shape == (1000, 1500)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_saturation_option_clips_the_stripe(drape):
    rig = load_rig().scaled(0.25)
    rig.imaging["saturate"] = True
    img = VirtualRig(rig, drape, seed=0).render_level(0, -0.02, True)
    assert (img == 255).sum() > 200


def test_calibration_element_corners_are_where_the_camera_model_puts_them(small_rig):
    vr = VirtualRig(small_rig, None, seed=0)
    img = vr.render_calibration(2).astype(float)
    corners = vr.element_corners_px(2)
    centre = corners.mean(axis=0)
    # just inside each corner it is bright, just outside dark
    for c in corners:
        inward = c + 6 * (centre - c) / np.linalg.norm(centre - c)
        outward = c - 6 * (centre - c) / np.linalg.norm(centre - c)
        assert img[int(inward[1]), int(inward[0])] > 150
        assert img[int(outward[1]), int(outward[0])] < 40


def test_checkerboard_views_fit_in_the_frame_and_differ(small_rig):
    vr = VirtualRig(small_rig, None, seed=0)
    a, b = vr.checkerboard_corners_px(0, 0), vr.checkerboard_corners_px(0, 1)
    assert a.shape == (54, 2)
    assert np.all((a > 0) & (a < [1500, 1000]))
    assert np.abs(a - b).max() > 20
