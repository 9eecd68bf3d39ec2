"""Camera backends and matching cameras to rig positions by serial number."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

from scanner_io import scanfolder as sf
from scanner_io.cameras import (CameraError, FolderCamera, open_cameras, parse_camera_specs)
from scanner_io.errors import InputError
from scanner_io.frame import FrameGeometry, VirtualFrame
from scanner_io.meshio import load_mesh
from scanner_io.render import VirtualRig
from scanner_io.rig import load_rig

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small():
    rig = load_rig().scaled(0.05)
    vr = VirtualRig(rig, load_mesh(REPO / "assets" / "demo_drape.ply"), seed=3)
    return rig, vr


def test_parse_specs():
    assert parse_camera_specs("virtual") == [("virtual", "")]
    assert parse_camera_specs("folder:/a/b,opencv:2,gphoto2:0331") == [
        ("folder", "/a/b"), ("opencv", "2"), ("gphoto2", "0331")]
    for bad in ("webcam", "opencv:x", "folder:", "virtual:1", "", "virtual,,opencv:0"):
        with pytest.raises(InputError):
            parse_camera_specs(bad)


def test_virtual_camera_follows_the_frame(small):
    rig, vr = small
    frame = VirtualFrame(FrameGeometry.from_rig(rig))
    cams = open_cameras("virtual", rig, frame=frame, virtual_rig=vr)
    assert [c.serial for c in cams] == [c.serial for c in rig.cameras]
    with pytest.raises(CameraError, match="not confirmed a position"):
        cams[0].capture(level=0, laser_on=False)
    frame.home()
    frame.move_to(-0.02)
    frame.wait_idle()
    with pytest.raises(CameraError, match="laser off"):
        cams[1].capture(level=0, laser_on=True)           # the frame's laser is off: refuse, don't fake it
    frame.laser(True)
    got = cams[1].capture(level=0, laser_on=True)
    assert np.array_equal(got, vr.render_level(camera=1, frame_z=-0.02, laser_on=True))
    assert not np.array_equal(got, vr.render_level(camera=1, frame_z=-0.03, laser_on=True))


def store_folder(tmp_path, rig, vr, serial_order):
    """A playback folder: camera file index i holds what rig camera serial_order[i] saw."""
    folder = tmp_path / "play"
    index_of = {c.serial: c.index for c in rig.cameras}
    for i, serial in enumerate(serial_order):
        for on in (False, True):
            image = vr.render_level(camera=index_of.get(serial, 0), frame_z=-0.01, laser_on=on)
            path = sf.level_image(folder, 0, i, on)
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), image)
    sf.write_scan_json(folder, {"levels": [], "cameras": [{"index": i, "serial": s}
                                                           for i, s in enumerate(serial_order)]})
    return folder


def test_folder_playback_matched_by_serial(small, tmp_path):
    rig, vr = small
    serials = [c.serial for c in rig.cameras]
    shuffled = [serials[2], serials[0], serials[3], serials[1]]      # files in another order than the rig
    folder = store_folder(tmp_path, rig, vr, shuffled)
    cams = open_cameras(f"folder:{folder}", rig)
    assert [c.serial for c in cams] == serials
    assert all(isinstance(c, FolderCamera) for c in cams)
    for position, cam in enumerate(cams):
        assert np.array_equal(cam.capture(level=0, laser_on=True),
                              vr.render_level(camera=position, frame_z=-0.01, laser_on=True))
    with pytest.raises(InputError, match="has no images/L05"):
        cams[0].capture(level=5, laser_on=True)
    # the images/ folder itself is accepted too
    assert [c.serial for c in open_cameras(f"folder:{folder / 'images'}", rig)] == serials


def test_missing_or_duplicate_serial(small, tmp_path):
    rig, vr = small
    serials = [c.serial for c in rig.cameras]
    folder = store_folder(tmp_path, rig, vr, serials[:3] + ["SOMEONE-ELSES"])
    with pytest.raises(InputError, match=f"no camera with serial {serials[3]} for rig position 3.*SOMEONE-ELSES"):
        open_cameras(f"folder:{folder}", rig)
    with pytest.raises(InputError, match="two cameras report serial"):
        open_cameras(f"virtual,folder:{folder}", rig, frame=VirtualFrame(), virtual_rig=vr)
    with pytest.raises(InputError, match="no images/ folder"):
        open_cameras(f"folder:{tmp_path / 'nothing'}", rig)


def test_exposure(small):
    rig, vr = small
    cams = open_cameras("virtual", rig, frame=VirtualFrame(), virtual_rig=vr, exposure_s=0.02)
    assert all(c.exposure_s == 0.02 for c in cams)
    with pytest.raises(InputError):
        cams[0].set_exposure(0)


def test_opencv_missing_device_is_bad_input(small):
    rig, _ = small
    with pytest.raises(InputError, match="opencv:97"):
        open_cameras("opencv:97", rig)


@pytest.mark.skipif(importlib.util.find_spec("gphoto2") is not None, reason="gphoto2 is installed")
def test_gphoto2_without_extra_is_bad_input(small):
    rig, _ = small
    with pytest.raises(InputError, match=r"drape-workbench\[gphoto2\]"):
        open_cameras("gphoto2:123", rig)


def test_opencv_backend_on_a_real_capture_stream(tmp_path, monkeypatch):
    """OpenCVCamera through a real cv2.VideoCapture (a video file stands in for /dev/video0): queued
    frames are dropped before the shot, colour becomes grey, and the fallback serial names the index."""
    import scanner_io.cameras as cameras

    path = tmp_path / "stream.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    assert writer.isOpened()
    for i in range(12):
        writer.write(np.full((48, 64, 3), 20 * i, np.uint8))      # frame i has brightness 20 i
    writer.release()
    real = cv2.VideoCapture
    monkeypatch.setattr(cameras.cv2, "VideoCapture", lambda index: real(str(path)))
    cam = cameras.OpenCVCamera(0)
    assert cam.serial == (cameras.v4l2_serial(0) or "opencv:0")
    image = cam.capture(level=0, laser_on=False)
    assert image.shape == (48, 64) and image.dtype == np.uint8
    skipped = cameras.OpenCVCamera.FLUSH_FRAMES              # frames 0..3 dropped, frame 4 taken
    assert abs(float(image.mean()) - 20 * skipped) < 6
    cam.close()
