"""Rig description: loading, validation, camera model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanner_io.errors import InputError
from scanner_io.rig import DEFAULT_RIG, corners_of_element, load_rig, rig_from_dict, undistort_pixels


def test_default_rig_has_four_cameras_levels_and_travel():
    rig = load_rig()
    assert len(rig.cameras) == 4
    assert len({c.serial for c in rig.cameras}) == 4
    for cam in rig.cameras:
        assert cam.resolution == (6000, 4000)
        assert cam.dist[0] == pytest.approx(-0.1)
    assert np.all(rig.levels_z < 0)
    lo, hi = rig.travel_z
    assert lo < rig.levels_z.min() and rig.levels_z.max() < hi


def test_every_camera_sees_the_whole_element_and_the_sample_disc():
    rig = load_rig()
    xy = corners_of_element(rig.calibration_element)
    t = np.linspace(0, 2 * np.pi, 64)
    disc = np.c_[0.15 * np.cos(t), 0.15 * np.sin(t), np.zeros(64)]
    for cam in rig.cameras:
        w, h = cam.resolution
        for pts in (np.c_[xy, np.zeros(4)], disc):
            uv = cam.project(pts)
            assert np.all((uv > 0) & (uv < [w, h])), cam.serial


def test_projection_and_undistortion_are_inverse():
    cam = load_rig().cameras[2]
    rng = np.random.default_rng(1)
    P = np.c_[rng.uniform(-0.15, 0.15, (200, 2)), rng.uniform(-0.06, 0, 200)]
    uv = cam.project(P, frame_z=-0.02)
    xn = undistort_pixels(uv, cam.K, cam.dist)
    pc = cam.world_to_camera(P, -0.02)
    np.testing.assert_allclose(xn, pc[:, :2] / pc[:, 2:3], atol=1e-10)


def test_scaled_rig_keeps_the_field_of_view():
    rig = load_rig()
    small = rig.scaled(0.25)
    P = np.array([[0.1, 0.05, -0.01], [-0.02, 0.12, -0.03]])
    for big, sm in zip(rig.cameras, small.cameras):
        assert sm.resolution == (1500, 1000)
        # pixel-centre convention: a point maps to the same place on the sensor
        np.testing.assert_allclose((sm.project(P) + 0.5) * 4 - 0.5, big.project(P), atol=1e-9)


def test_round_trip_through_dict():
    rig = load_rig()
    again = rig_from_dict(json.loads(json.dumps(rig.to_dict())))
    np.testing.assert_allclose(again.levels_z, rig.levels_z)
    for a, b in zip(rig.cameras, again.cameras):
        np.testing.assert_allclose(a.K, b.K)
        assert a.serial == b.serial


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("cameras"), "missing 'cameras'"),
    (lambda d: d["cameras"][1].update(serial=d["cameras"][0]["serial"]), "unique"),
    (lambda d: d["frame"].update(levels_z_m=[-0.5]), "outside the frame travel"),
    (lambda d: d["cameras"][0].update(resolution=[6000]), "resolution"),
    (lambda d: d["cameras"][0]["intrinsics"].update(fx=-1), "focal"),
    (lambda d: d["cameras"][0].update(look_at_m=d["cameras"][0]["position_m"]), "look"),
    (lambda d: d["calibration_element"].update(side_m=0), "side_m"),
])
def test_bad_descriptions_are_input_errors(mutate, message):
    data = json.loads(DEFAULT_RIG.read_text())
    mutate(data)
    with pytest.raises(InputError, match=message):
        rig_from_dict(data)


def test_bad_files_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_rig(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_rig(bad)
