"""Rig description: the frame, its four cameras, the laser planes and the calibration element.

The lasers and the cameras ride on the same frame (paper §2), so each camera's pose is fixed *relative to
the laser plane*. A camera is therefore described in the frame's own coordinates: origin on the pedestal
axis in the laser plane, z up. At frame height ``z`` its pose in the pedestal frame is the frame pose
shifted by ``(0, 0, z)``, and one plane-to-image homography per camera serves every level.

Cameras follow the OpenCV pinhole model (x right, y down, z forward; distortion ``k1 k2 p1 p2 k3``).

    rig = load_rig()                 # assets/rig_virtual.json
    rig.cameras[0].serial, rig.cameras[0].resolution, rig.levels_z, rig.travel_z
    small = rig.scaled(0.25)         # same rig, a quarter of the pixels per side (tests)
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from scanner_io.errors import InputError

DEFAULT_RIG = Path(__file__).resolve().parents[1] / "assets" / "rig_virtual.json"


@dataclass
class Camera:
    """One camera: intrinsics (px), distortion, and its pose relative to the frame (laser plane)."""

    index: int
    serial: str
    resolution: tuple[int, int]  # (width, height) px
    K: np.ndarray  # 3x3
    dist: np.ndarray  # (5,) k1 k2 p1 p2 k3
    position: np.ndarray  # (3,) m, frame coordinates (z relative to the laser plane)
    look_at: np.ndarray  # (3,) m, frame coordinates
    bit_depth: int = 8

    @property
    def R(self) -> np.ndarray:
        """Rotation frame -> camera (rows: image right, image down, optical axis)."""
        forward = self.look_at - self.position
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return np.stack([right, down, forward])

    def world_to_camera(self, points: np.ndarray, frame_z: float = 0.0) -> np.ndarray:
        """Pedestal-frame points (N, 3) -> camera coordinates (N, 3) with the frame at height ``frame_z``."""
        centre = self.position + np.array([0.0, 0.0, frame_z])
        return (np.asarray(points, float) - centre) @ self.R.T

    def project(self, points: np.ndarray, frame_z: float = 0.0, distort: bool = True) -> np.ndarray:
        """Project pedestal-frame points (N, 3) to pixels (N, 2); points behind the camera give NaN."""
        pc = self.world_to_camera(points, frame_z)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = pc[:, :2] / pc[:, 2:3]
        xn[pc[:, 2] <= 0] = np.nan
        if distort:
            xn = distort_normalized(xn, self.dist)
        return xn @ self.K[:2, :2].T + self.K[:2, 2]

    def camera_centre(self, frame_z: float = 0.0) -> np.ndarray:
        return self.position + np.array([0.0, 0.0, frame_z])

    def to_dict(self) -> dict:
        return {
            "serial": self.serial,
            "resolution": list(self.resolution),
            "intrinsics": {"fx": self.K[0, 0], "fy": self.K[1, 1], "cx": self.K[0, 2], "cy": self.K[1, 2]},
            "distortion": self.dist.tolist(),
            "position_m": self.position.tolist(),
            "look_at_m": self.look_at.tolist(),
            "bit_depth": self.bit_depth,
        }


def distort_normalized(xn: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's radial-tangential distortion to normalised image coordinates (N, 2)."""
    k1, k2, p1, p2, k3 = (list(np.asarray(dist, float)) + [0.0] * 5)[:5]
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


@dataclass
class RigDescription:
    """The whole rig. Lengths in metres; ``levels_z`` are planned frame heights (negative = below the top)."""

    name: str
    cameras: list[Camera]
    levels_z: np.ndarray
    travel_z: tuple[float, float]
    laser: dict
    calibration_element: dict
    checkerboard: dict
    imaging: dict
    pedestal_diameter_m: float = 0.18
    sample_diameter_m: float = 0.30
    raw: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """The description as JSON-able data (what scan.json stores under ``rig``)."""
        out = copy.deepcopy(self.raw)
        out["cameras"] = [c.to_dict() for c in self.cameras]
        out["frame"] = dict(out.get("frame", {}), levels_z_m=[float(z) for z in self.levels_z],
                            travel_z_m=list(self.travel_z))
        return out

    def scaled(self, factor: float) -> "RigDescription":
        """The same rig with every camera's resolution scaled by ``factor`` (keeps the field of view)."""
        rig = copy.deepcopy(self)
        for cam in rig.cameras:
            w, h = cam.resolution
            nw, nh = int(round(w * factor)), int(round(h * factor))
            sx, sy = nw / w, nh / h
            # pixel centres sit at integer coordinates in OpenCV, so scale about the -0.5 corner
            cam.K = cam.K.copy()
            cam.K[0, 0] *= sx
            cam.K[1, 1] *= sy
            cam.K[0, 2] = (cam.K[0, 2] + 0.5) * sx - 0.5
            cam.K[1, 2] = (cam.K[1, 2] + 0.5) * sy - 0.5
            cam.resolution = (nw, nh)
        return rig

    def with_levels(self, levels_z) -> "RigDescription":
        rig = copy.deepcopy(self)
        rig.levels_z = _check_levels(np.asarray(levels_z, float), rig.travel_z)
        return rig


def _need(d: dict, key: str, where: str):
    if not isinstance(d, dict) or key not in d:
        raise InputError(f"rig description: missing '{key}' in {where}")
    return d[key]


def _vec(value, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        raise InputError(f"rig description: {where} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise InputError(f"rig description: {where} must be {n} finite numbers, got {value!r}")
    return arr


def _check_levels(levels: np.ndarray, travel: tuple[float, float]) -> np.ndarray:
    if levels.ndim != 1 or levels.size == 0 or not np.all(np.isfinite(levels)):
        raise InputError("rig description: frame.levels_z_m must be a non-empty list of heights in metres")
    lo, hi = travel
    if np.any(levels < lo - 1e-9) or np.any(levels > hi + 1e-9):
        raise InputError(f"rig description: levels {levels.min():.4f}..{levels.max():.4f} m lie outside the "
                         f"frame travel {lo:.4f}..{hi:.4f} m")
    return levels


def rig_from_dict(data: dict, source: str = "rig description") -> RigDescription:
    """Validate a rig description dict (the JSON file's content) and build a :class:`RigDescription`."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a JSON object")
    frame = _need(data, "frame", source)
    travel = tuple(float(v) for v in _vec(_need(frame, "travel_z_m", "frame"), 2, "frame.travel_z_m"))
    if travel[0] >= travel[1]:
        raise InputError(f"{source}: frame.travel_z_m must be [min, max] with min < max")
    levels = _check_levels(np.asarray(_need(frame, "levels_z_m", "frame"), float), travel)
    cams_raw = _need(data, "cameras", source)
    if not isinstance(cams_raw, list) or not cams_raw:
        raise InputError(f"{source}: 'cameras' must be a non-empty list")
    cameras = []
    for i, c in enumerate(cams_raw):
        where = f"cameras[{i}]"
        intr = _need(c, "intrinsics", where)
        res = _vec(_need(c, "resolution", where), 2, f"{where}.resolution")
        if np.any(res < 16) or np.any(res != np.round(res)):
            raise InputError(f"{source}: {where}.resolution must be two whole pixel counts >= 16")
        K = np.array([[float(_need(intr, "fx", where)), 0, float(_need(intr, "cx", where))],
                      [0, float(_need(intr, "fy", where)), float(_need(intr, "cy", where))], [0, 0, 1]])
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"{source}: {where} focal lengths must be positive")
        dist = np.asarray(c.get("distortion", [0, 0, 0, 0, 0]), float)
        if dist.ndim != 1 or dist.size > 5 or not np.all(np.isfinite(dist)):
            raise InputError(f"{source}: {where}.distortion must be up to 5 numbers (k1 k2 p1 p2 k3)")
        dist = np.concatenate([dist, np.zeros(5 - dist.size)])
        pos = _vec(_need(c, "position_m", where), 3, f"{where}.position_m")
        look = _vec(_need(c, "look_at_m", where), 3, f"{where}.look_at_m")
        if np.linalg.norm(look - pos) < 1e-6 or np.linalg.norm(np.cross(look - pos, [0, 0, 1])) < 1e-9:
            raise InputError(f"{source}: {where} must not look straight up or down (pose undefined)")
        if abs(pos[2]) < 1e-3:
            raise InputError(f"{source}: {where} sits in the laser plane; it must be above or below it")
        cameras.append(Camera(index=i, serial=str(c.get("serial", f"cam{i}")),
                              resolution=(int(res[0]), int(res[1])), K=K, dist=dist, position=pos,
                              look_at=look, bit_depth=int(c.get("bit_depth", 8))))
    serials = [c.serial for c in cameras]
    if len(set(serials)) != len(serials):
        raise InputError(f"{source}: camera serial numbers must be unique, got {serials}")
    element = _need(data, "calibration_element", source)
    if float(_need(element, "side_m", "calibration_element")) <= 0:
        raise InputError(f"{source}: calibration_element.side_m must be positive")
    return RigDescription(
        name=str(data.get("name", "rig")), cameras=cameras, levels_z=levels, travel_z=travel,
        laser=dict(data.get("laser", {})), calibration_element=dict(element),
        checkerboard=dict(data.get("checkerboard", {"inner_corners": [9, 6], "square_m": 0.02, "views": 10})),
        imaging=dict(data.get("imaging", {})),
        pedestal_diameter_m=float(data.get("pedestal", {}).get("diameter_m", 0.18)),
        sample_diameter_m=float(data.get("sample", {}).get("diameter_m", 0.30)),
        raw=copy.deepcopy(data),
    )


def load_rig(path: str | Path | None = None) -> RigDescription:
    """Load and validate a rig description (JSON). ``None`` loads the shipped virtual rig."""
    path = Path(path) if path is not None else DEFAULT_RIG
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"rig description {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read rig description {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"rig description {path} is not valid JSON: {exc}") from None
    return rig_from_dict(data, source=str(path))


def corners_of_element(element: dict) -> np.ndarray:
    """The calibration square's four corners (4, 2) in the laser plane, counter-clockwise from +x.

    The square is turned so that one corner points at each camera (cameras sit on the +-x and +-y axes);
    the paper's corner search (§3.1) starts at that near corner.
    """
    half_diag = float(element["side_m"]) / np.sqrt(2.0)
    rot = np.deg2rad(float(element.get("rotation_deg", 0.0)))
    ang = rot + np.arange(4) * np.pi / 2
    centre = np.asarray(element.get("centre_m", [0.0, 0.0]), float)
    return centre + half_diag * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def undistort_pixels(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) -> undistorted normalised coordinates (N, 2), iterated to 1e-12.

    OpenCV's default is five fixed-point iterations, which leaves ~0.05 px error at the image corners for
    k1 = -0.1; the criteria make it converge.
    """
    uv = np.ascontiguousarray(np.asarray(uv, np.float64).reshape(-1, 1, 2))
    if len(uv) == 0:
        return np.zeros((0, 2))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    return cv2.undistortPoints(uv, np.asarray(K, float), np.asarray(dist, float), criteria=crit).reshape(-1, 2)
