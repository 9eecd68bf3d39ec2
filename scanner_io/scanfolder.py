"""The scan folder layout (DESIGN §4). One place names every file, so writers and readers agree.

::

    DIR/scan.json            metadata, rig, levels and the status of each level
    DIR/images/              raw frames (PNG, 8- or 16-bit grey)
        L{k:02d}_cam{c}_laser-on.png / L{k:02d}_cam{c}_laser-off.png   level k, camera c
        calib_cam{c}.png     the calibration element in the laser plane, seen by camera c
        checker_cam{c}_{j:02d}.png   checkerboard views for lens calibration
    DIR/calibration.json     per-camera calibration (homography, intrinsics, distortion, errors)
    DIR/sections.npz         per-level points and Fourier coefficients
    DIR/surface.ply          reconstructed surface
    DIR/metrics.json         drape metrics (same fields as ``workbench measure``)
"""

from __future__ import annotations

from pathlib import Path

SCAN_JSON = "scan.json"
IMAGES = "images"
CALIBRATION_JSON = "calibration.json"
SECTIONS_NPZ = "sections.npz"
SURFACE_PLY = "surface.ply"
METRICS_JSON = "metrics.json"


def level_image(scan_dir: str | Path, level: int, camera: int, laser_on: bool) -> Path:
    state = "on" if laser_on else "off"
    return Path(scan_dir) / IMAGES / f"L{level:02d}_cam{camera}_laser-{state}.png"


def calibration_image(scan_dir: str | Path, camera: int) -> Path:
    return Path(scan_dir) / IMAGES / f"calib_cam{camera}.png"


def checkerboard_image(scan_dir: str | Path, camera: int, view: int) -> Path:
    return Path(scan_dir) / IMAGES / f"checker_cam{camera}_{view:02d}.png"


def is_scan_folder(path: str | Path) -> bool:
    return (Path(path) / SCAN_JSON).is_file()
