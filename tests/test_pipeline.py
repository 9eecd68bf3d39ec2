"""A whole scan on the virtual rig: render the folder, process it, compare with the exact mesh slices.

The accuracy test runs at a quarter of the rig's 24-MP resolution (1500 x 1000 px per camera, so that CI
stays fast) with the rig's full noise model and lens distortion k1 = -0.1; the 24-MP numbers are in
benchmarks/results/imaging_accuracy.md.
"""

from __future__ import annotations

import json
import os
import shutil

import cv2
import numpy as np
import pytest
import trimesh

from conftest import cusick_capture
from scanner_io import scanfolder as sf
from scanner_io.errors import InputError
from scanner_io.merge import distance_to_segments
from scanner_io.pipeline import process_scan, render_virtual_scan
from scanner_io.rig import load_rig

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def drape(shared_data):
    return cusick_capture(shared_data)


@pytest.fixture(scope="module")
def scan(drape, tmp_path_factory):
    out = tmp_path_factory.mktemp("scan") / "fabric01"
    render_virtual_scan(drape, out, load_rig().scaled(0.25), seed=0, checker_views=6, progress=lambda m: None)
    metrics = process_scan(out, progress=lambda m: None)
    return out, metrics


def test_scan_folder_outputs(scan):
    out, metrics = scan
    for name in (sf.CALIBRATION_JSON, sf.SECTIONS_NPZ, sf.SURFACE_PLY, sf.METRICS_JSON):
        assert (out / name).is_file(), name
    cal = json.loads((out / sf.CALIBRATION_JSON).read_text())
    assert cal["method"] == "improved" and len(cal["cameras"]) == 4
    for cam in cal["cameras"]:
        assert cam["checkerboard_rms_px"] < 0.5  # reprojection
        assert cam["edge_rms_px"] < 0.5
        assert cam["dist"][0] == pytest.approx(-0.1, abs=0.01)
        assert "homography_plane_to_image" in cam["paper"]
    on_disk = json.loads((out / sf.METRICS_JSON).read_text())
    cap = on_disk["captures"][0]
    for key in ("name", "dc_percent", "nodes", "drape_height_mm", "levels"):
        assert key in cap
    assert {"z_m", "a", "b"} <= set(cap["levels"][0])
    assert on_disk["scan"]["levels"][0]["coverage"] > 0.95
    surface = trimesh.load(out / sf.SURFACE_PLY)
    assert len(surface.faces) > 100


def test_sections_match_the_exact_mesh_slices(scan, drape):
    from scanner_io.sections import slice_mesh

    out, _ = scan
    sec = np.load(out / sf.SECTIONS_NPZ)
    rms = []
    for k, z in enumerate(sec["z_m"]):
        xy = sec[f"L{k:02d}_xy"]
        truth = slice_mesh(drape, float(z), curtain=False)
        if len(truth.segments) == 0:
            assert len(xy) == 0  # below the drape: nothing lit, nothing invented
            continue
        # coverage as the exact slice has it (open arcs below the hem's highest point)
        assert sec["coverage"][k] == pytest.approx(truth.coverage, abs=0.05)
        d = distance_to_segments(xy, truth.segments)
        rms.append(np.sqrt(np.mean(d ** 2)))
        assert np.percentile(d, 99) < 1.5e-3
    assert np.median(rms) <= 0.3e-3


def test_dc_and_nodes_match_the_mesh(scan, drape):
    from scanner_io.measure import analyse_mesh

    _, metrics = scan
    ref = analyse_mesh(drape)
    cap = metrics["captures"][0]
    assert abs(cap["dc_percent"] - ref.dc_mesh) <= 0.5
    assert cap["nodes"] == len(ref.nodes)


def test_surface_area_leaves_the_hem_curtain_out(scan, drape):
    """The section-only surface's area is the cloth's: the hem curtain that closes the levels below the hem is
    not counted (it put the README's demo scan 7.5 % over the sample and failed its own area check)."""
    from scanner_io.measure import analyse_mesh

    out, metrics = scan
    cap = metrics["captures"][0]
    curtain = np.load(out / sf.SECTIONS_NPZ)["profile_curtain"]
    assert curtain.any()  # the premise: this scan's lowest levels reach below the hem
    ref = analyse_mesh(drape)
    mesh_ratio = ref.mesh_area_m2 / ref.meta.sample_area_m2
    assert abs(cap["area_ratio_surface"] - mesh_ratio) < 0.03, (cap["area_ratio_surface"], mesh_ratio)
    assert cap["area_check_ok"] is True


def _variant(scan_dir, tmp_path):
    """A copy of the scan folder whose images are links, so that single files can be replaced cheaply."""
    new = tmp_path / "variant"
    (new / sf.IMAGES).mkdir(parents=True)
    shutil.copy(scan_dir / sf.SCAN_JSON, new / sf.SCAN_JSON)
    for p in (scan_dir / sf.IMAGES).iterdir():
        os.symlink(p, new / sf.IMAGES / p.name)
    return new


def _replace(path, image=None, data: bytes | None = None):
    """Put a new frame at ``path`` in place of the stored one (whatever its format)."""
    sf.find_frame(path).unlink()
    if data is not None:
        path.write_bytes(data)
    else:
        cv2.imwrite(str(path), image)


def test_corrupt_and_wrongly_sized_images_are_input_errors(scan, tmp_path):
    out, _ = scan
    v = _variant(out, tmp_path)
    _replace(sf.level_image(v, 3, 1, True), data=b"\x89PNG\r\n\x1a\nthis is not an image")
    with pytest.raises(InputError, match="corrupt"):
        process_scan(v, progress=lambda m: None)
    _replace(sf.level_image(v, 3, 1, True), np.zeros((100, 150), np.uint8))
    with pytest.raises(InputError, match="100x150|150x100"):
        process_scan(v, progress=lambda m: None)
    # a PGM cut short (a copy interrupted) is corrupt too, not a frame padded with garbage
    good = sf.encode_frame(np.zeros((1000, 1500), np.uint8), "pgm")
    _replace(sf.level_image(v, 3, 1, True, "pgm"), data=good[:-1500])
    with pytest.raises(InputError, match="corrupt"):
        process_scan(v, progress=lambda m: None)
    sf.find_frame(sf.level_image(v, 3, 1, True)).unlink()
    with pytest.raises(InputError, match="missing image .*L03_cam1_laser-on"):
        process_scan(v, progress=lambda m: None)


def test_frames_read_the_same_from_pgm_and_png(scan, tmp_path):
    """The virtual rig writes PGM (fast to read); folders that hold PNG frames (older scans, the runner)
    read to the same pixels."""
    from scanner_io.pipeline import read_image

    out, _ = scan
    stored = sf.find_frame(sf.level_image(out, 2, 0, True))
    assert stored.suffix == ".pgm"
    pgm = read_image(stored, (1500, 1000))
    png_path = tmp_path / "L02_cam0_laser-on.png"
    png_path.write_bytes(sf.encode_frame(pgm, "png"))
    assert np.array_equal(read_image(png_path, (1500, 1000)), pgm)
    assert np.array_equal(cv2.imread(str(stored), cv2.IMREAD_UNCHANGED), pgm)  # a standard PGM
    deep = (pgm.astype(np.uint16) * 257)  # 16-bit frames: big-endian in the file, native in memory
    (tmp_path / "deep.pgm").write_bytes(sf.encode_frame(deep, "pgm"))
    assert np.array_equal(read_image(tmp_path / "deep.pgm"), deep)


def test_missing_calibration_element_is_an_input_error(scan, tmp_path):
    out, _ = scan
    v = _variant(out, tmp_path)
    _replace(sf.calibration_image(v, 2), np.full((1000, 1500), 12, np.uint8))
    with pytest.raises(InputError, match="no calibration element"):
        process_scan(v, progress=lambda m: None)


def test_not_a_scan_folder(tmp_path):
    with pytest.raises(InputError, match="not a scan folder"):
        process_scan(tmp_path)


def test_lost_views_are_warnings_that_state_the_coverage(scan, tmp_path):
    out, full = scan
    v = _variant(out, tmp_path)
    levels = json.loads((v / sf.SCAN_JSON).read_text())["levels"]
    for lv in levels:  # camera 3 sees no laser at all (laser-on = its laser-off frame)
        k = lv["index"]
        _replace(sf.level_image(v, k, 3, True),
                 cv2.imread(str(sf.find_frame(sf.level_image(out, k, 3, False))), cv2.IMREAD_UNCHANGED))
    _replace(sf.level_image(v, 1, 0, True), np.full((1000, 1500), 255, np.uint8))  # blown out
    _replace(sf.level_image(v, 2, 1, True), np.zeros((1000, 1500), np.uint8))  # black
    metrics = process_scan(v, progress=lambda m: None)
    warnings = " | ".join(metrics["scan"]["warnings"])
    assert "camera 3: no laser stripe found" in warnings
    assert "level 1" in warnings and "saturated" in warnings
    assert "level 2" in warnings and "black" in warnings
    cov = {p["index"]: p["coverage"] for p in metrics["scan"]["levels"]}
    cov_full = {p["index"]: p["coverage"] for p in full["scan"]["levels"]}
    # the cameras' views overlap: one camera lost costs little, two neighbours lost at level 1 cost more
    assert cov[1] < cov_full[1] - 0.1
    assert f"level's coverage without it is {100 * cov[1]:.0f} %" in warnings
    assert all(p["points_per_camera"][3] == 0 for p in metrics["scan"]["levels"])


def test_a_camera_moved_after_calibration_is_reported(scan, tmp_path):
    out, full = scan
    assert not any("moved" in w for w in full["scan"]["warnings"])
    v = _variant(out, tmp_path)
    shift = np.float32([[1, 0, 0], [0, 1, 12]])  # camera 2 tilted by 12 px after calibration
    for p in (out / sf.IMAGES).glob("L*_cam2_laser-*.*"):
        im = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        _replace(v / sf.IMAGES / p.name, cv2.warpAffine(im, shift, (im.shape[1], im.shape[0])))
    metrics = process_scan(v, progress=lambda m: None)
    assert any("has a camera moved since calibration" in w for w in metrics["scan"]["warnings"])


def test_measuring_a_processed_scan_folder_gives_the_scan_s_own_result(scan, cli):
    """`workbench measure SCANDIR` reads the scan's closed profiles, not the open raw arcs below the hem."""
    out, metrics = scan
    proc = cli("measure", str(out), "--json", "-")
    assert proc.returncode == 0, proc.stderr
    again = json.loads(proc.stdout)["captures"][0]
    own = metrics["captures"][0]
    assert again["nodes"] == own["nodes"]
    assert abs(again["dc_percent"] - own["dc_percent"]) < 0.05
    assert len(again["levels"]) == len(own["levels"])
