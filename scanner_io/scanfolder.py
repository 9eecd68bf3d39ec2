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


# ----------------------------------------------------------------------------------------------------
# scan.json: what the runner writes and the pipeline reads.
#
#   {"format": "drape-scan/1", "id", "created", "updated", "status", "seed",
#    "sample": {"name", "sample_diameter_m", "pedestal_diameter_m", "areal_density_kg_m2", "warp_angle_deg"},
#    "rig": {...},                       the rig description (scanner_io.rig.RigDescription.to_dict())
#    "frame": {"kind": "virtual"|"serial", "port", "firmware", "geometry": {...}},
#    "cameras": [{"index", "serial", "backend", "spec", "exposure_s"}],
#    "levels": [{"index", "z_m", "z_confirmed_m", "status", "captured_at"}],
#    "calibration_images": bool, "checkerboard_views": int,
#    "drape_mesh": path or null, "last_error": null or {"message", "frame_state", "level"}}
#
# ``status`` of the scan: planned -> scanning -> captured -> processed, or interrupted / failed.
# ``status`` of a level: pending -> captured (every camera's laser-off and laser-on frame stored).

import json as _json
import os as _os

from scanner_io.atomic import atomic_write_json as _atomic_write_json
from scanner_io.errors import InputError as _InputError

SCAN_FORMAT = "drape-scan/1"
LEVEL_PENDING = "pending"
LEVEL_CAPTURED = "captured"
SCAN_PLANNED, SCAN_SCANNING, SCAN_CAPTURED, SCAN_PROCESSED = "planned", "scanning", "captured", "processed"
SCAN_INTERRUPTED, SCAN_FAILED = "interrupted", "failed"


def read_scan_json(scan_dir: str | Path) -> dict:
    """Load DIR/scan.json; InputError if it is missing or not a scan record."""
    path = Path(scan_dir) / SCAN_JSON
    try:
        record = _json.loads(path.read_text())
    except FileNotFoundError:
        raise _InputError(f"{scan_dir} is not a scan folder (no {SCAN_JSON})") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise _InputError(f"cannot read {path}: {exc}") from None
    if not isinstance(record, dict) or not isinstance(record.get("levels"), list):
        raise _InputError(f"{path} is not a scan record (no 'levels' list)")
    return record


def write_scan_json(scan_dir: str | Path, record: dict) -> Path:
    """Write DIR/scan.json atomically (a reader sees the old record or the new one, never half)."""
    return _atomic_write_json(Path(scan_dir) / SCAN_JSON, record)


def pending_levels(record: dict) -> list[dict]:
    return [lv for lv in record["levels"] if lv.get("status") != LEVEL_CAPTURED]


def level_images(scan_dir: str | Path, level: int, cameras: int) -> list[Path]:
    """Every frame a captured level must have: laser-off and laser-on from each camera."""
    return [level_image(scan_dir, level, c, on) for c in range(cameras) for on in (False, True)]


def remove_temporaries(scan_dir: str | Path) -> int:
    """Delete the temporary files an interrupted atomic write left behind (``.NAME.*.tmp``)."""
    count = 0
    for folder in (Path(scan_dir), Path(scan_dir) / IMAGES):
        if folder.is_dir():
            for tmp in folder.glob(".*.tmp"):
                try:
                    _os.unlink(tmp)
                    count += 1
                except OSError:
                    pass
    return count
