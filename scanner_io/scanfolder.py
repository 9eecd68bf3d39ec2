"""The scan folder layout (DESIGN §4). One place names every file, so writers and readers agree.

::

    DIR/scan.json            metadata, rig, levels and the status of each level
    DIR/images/              raw frames, 8- or 16-bit grey, binary PGM (.pgm) or PNG (.png)
        L{k:02d}_cam{c}_laser-on.EXT / L{k:02d}_cam{c}_laser-off.EXT   level k, camera c
        calib_cam{c}.EXT     the calibration element in the laser plane, seen by camera c
        checker_cam{c}_{j:02d}.EXT   checkerboard views for lens calibration
    DIR/calibration.json     per-camera calibration (homography, intrinsics, distortion, errors)
    DIR/sections.npz         per-level points and Fourier coefficients
    DIR/surface.ply          reconstructed surface
    DIR/metrics.json         drape metrics (same fields as ``workbench measure``)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SCAN_JSON = "scan.json"
IMAGES = "images"
CALIBRATION_JSON = "calibration.json"
SECTIONS_NPZ = "sections.npz"
SURFACE_PLY = "surface.ply"
METRICS_JSON = "metrics.json"


# Frame formats. A frame is stored under its name with one of these extensions; readers take whichever is
# there (PGM first). PGM (binary P5, lossless, 16-bit big-endian) is a header and the raw pixels: a 24-MP
# frame reads in ~10 ms of CPU, where PNG (zlib, even at compression level 1) takes ~0.3 s, which for the
# 80 frames of a 4-camera, 10-level scan is the difference between 1 s and 25 s. PNG is half the size on
# disk and is what older scan folders (and the scan runner, so far) hold.
FRAME_FORMATS = ("pgm", "png")


def level_image(scan_dir: str | Path, level: int, camera: int, laser_on: bool, fmt: str = "png") -> Path:
    """The path of a level frame in format ``fmt`` (to write; readers use :func:`find_frame`)."""
    state = "on" if laser_on else "off"
    return Path(scan_dir) / IMAGES / f"L{level:02d}_cam{camera}_laser-{state}.{fmt}"


def calibration_image(scan_dir: str | Path, camera: int, fmt: str = "png") -> Path:
    return Path(scan_dir) / IMAGES / f"calib_cam{camera}.{fmt}"


def checkerboard_image(scan_dir: str | Path, camera: int, view: int, fmt: str = "png") -> Path:
    return Path(scan_dir) / IMAGES / f"checker_cam{camera}_{view:02d}.{fmt}"


def find_frame(path: str | Path) -> Path:
    """The stored file of the frame named by ``path`` (any of :data:`FRAME_FORMATS`): the first of its
    .pgm / .png variants that exists, else ``path`` itself (whose absence the reader reports)."""
    path = Path(path)
    for fmt in FRAME_FORMATS:
        candidate = path.with_suffix("." + fmt)
        if candidate.is_file():
            return candidate
    return path


def count_frames(images_dir: str | Path, pattern: str) -> int:
    """How many distinct frames match ``pattern`` (a glob without extension) in any stored format."""
    names = {p.stem for fmt in FRAME_FORMATS for p in Path(images_dir).glob(f"{pattern}.{fmt}")}
    return len(names)


def encode_frame(image: np.ndarray, fmt: str) -> bytes:
    """A grey frame (uint8 or uint16, 2-D) as the bytes of a ``fmt`` file ('pgm' or 'png', lossless)."""
    import cv2

    if fmt == "pgm":
        ok, data = cv2.imencode(".pgm", image, [cv2.IMWRITE_PXM_BINARY, 1])
    elif fmt == "png":
        ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise ValueError(f"unknown frame format '{fmt}' (use one of {', '.join(FRAME_FORMATS)})")
    if not ok:
        raise ValueError(f"could not encode a {image.shape} {image.dtype} frame as {fmt}")
    return data.tobytes()


def read_pgm(path: str | Path) -> np.ndarray | None:
    """Decode a binary (P5) PGM straight into an array: one read, no copy of the pixels beyond it.

    Returns None if the file is not a well-formed P5 PGM (header or pixel count wrong; the caller reports
    it as corrupt). 16-bit PGM stores big-endian samples; they come back as native uint16.
    """
    with open(path, "rb") as handle:
        head = handle.read(256)
        fields, pos = [], 0
        # header: magic, width, height, maxval, separated by whitespace (and '#' comments), then one
        # whitespace byte, then the pixels
        while len(fields) < 4 and pos < len(head):
            while pos < len(head) and head[pos:pos + 1].isspace():
                pos += 1
            if head[pos:pos + 1] == b"#":
                while pos < len(head) and head[pos:pos + 1] not in (b"\n", b"\r"):
                    pos += 1
                continue
            start = pos
            while pos < len(head) and not head[pos:pos + 1].isspace():
                pos += 1
            fields.append(head[start:pos])
        if len(fields) < 4 or fields[0] != b"P5" or pos >= len(head):
            return None
        try:
            width, height, maxval = (int(f) for f in fields[1:])
        except ValueError:
            return None
        if width <= 0 or height <= 0 or not 0 < maxval < 65536:
            return None
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        handle.seek(pos + 1)
        data = np.fromfile(handle, dtype=dtype, count=width * height)
    if data.size != width * height:
        return None  # truncated
    image = data.reshape(height, width)
    return image.astype(np.uint16) if dtype.itemsize == 2 else image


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
#    "frame_format": "pgm"|"png" (optional; readers take whichever file is there),
#    "level_plan": "rig"|"hem", "prepass": {...} (optional; scanner_io/levelplan.py PrePass.to_dict()),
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
