"""Camera images for the GUI: the four live frames with the detected stripe drawn over them, and the
calibration view (quadrilateral, corners, regression lines, reprojection error), each as one 2x2 mosaic.

One mosaic per update keeps the message count per frame at one, which is what sets the frame rate a
browser sees. Pure functions on numpy arrays (uint8), drawn with OpenCV.
"""

from __future__ import annotations

import cv2
import numpy as np

from workbench.app.adapters import CAMERA_COLOURS

TILE_WIDTH = 480  # px per camera tile in the mosaic; the browser scales it to the panel


def to_rgb(image: np.ndarray) -> np.ndarray:
    """uint8 RGB from a grey (8- or 16-bit) or colour frame, stretched to the full 8-bit range if dim."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        top = float(np.percentile(img, 99.9)) or 1.0
        img = np.clip(img.astype(np.float32) * (255.0 / top), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    return np.ascontiguousarray(img[:, :, :3])


def _scaled(image: np.ndarray, width: int) -> tuple[np.ndarray, float]:
    scale = width / image.shape[1]
    if abs(scale - 1.0) < 1e-6:
        return image.copy(), 1.0
    height = max(1, int(round(image.shape[0] * scale)))
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA), scale


def draw_stripe(tile: np.ndarray, points_px, scale: float, colour) -> None:
    """Draw the detected stripe points (N, 2) image px (x, y) on ``tile`` in place."""
    if points_px is None or len(points_px) == 0:
        return
    pts = np.round(np.asarray(points_px, float) * scale).astype(np.int32)
    h, w = tile.shape[:2]
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    pts = pts[ok]
    # points, not a polyline: detections come in no particular order along the stripe
    mask = np.zeros(tile.shape[:2], np.uint8)
    mask[pts[:, 1], pts[:, 0]] = 255
    mask = cv2.dilate(mask, np.ones((2, 2), np.uint8))
    tile[mask > 0] = colour


def draw_calibration(tile: np.ndarray, camera: dict, scale: float) -> None:
    """Draw the detected quad, its corners and the fitted regression lines, plus the error, in place."""
    quad = camera.get("quad")
    if quad is not None and len(quad):
        q = np.round(np.asarray(quad, float) * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(tile, [q], True, (0, 255, 0), 2, cv2.LINE_AA)
    for corner in np.asarray(camera.get("corners") if camera.get("corners") is not None else [], float):
        cv2.circle(tile, tuple(int(v) for v in np.round(corner * scale)), 5, (255, 0, 255), 2, cv2.LINE_AA)
    for line in camera.get("lines") or ():
        (x0, y0), (x1, y1) = np.asarray(line, float) * scale
        cv2.line(tile, (int(x0), int(y0)), (int(x1), int(y1)), (0, 200, 255), 1, cv2.LINE_AA)
    error = camera.get("error_px")
    if error is not None:
        _caption(tile, f"reprojection {error:.2f} px", row=1)


def _caption(tile: np.ndarray, text: str, row: int = 0) -> None:
    y = 22 + 22 * row
    cv2.putText(tile, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(tile, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)


def mosaic(images, overlays=None, draw=None, width: int = TILE_WIDTH, captions=None) -> np.ndarray:
    """2x2 mosaic (RGB uint8) of up to four camera images with ``draw(tile, overlay, scale, k)`` over each."""
    tiles = []
    for k, image in enumerate(images):
        tile, scale = _scaled(to_rgb(image), width)
        if draw is not None and overlays is not None:
            draw(tile, overlays[k], scale, k)
        _caption(tile, captions[k] if captions else f"camera {k}")
        tiles.append(tile)
    if not tiles:
        raise ValueError("no camera images to show")
    h = max(t.shape[0] for t in tiles)
    blank = np.zeros((h, width, 3), np.uint8)
    tiles = [np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in tiles] + [blank] * (4 - len(tiles))
    return np.vstack([np.hstack(tiles[0:2]), np.hstack(tiles[2:4])])


def frames_mosaic(frames: dict) -> np.ndarray:
    """The live view: each camera frame with its detected stripe in the camera's colour."""
    stripes = frames.get("stripes") or [None] * len(frames["images"])
    z = frames.get("z_m")
    captions = [f"camera {k}" + (f"  z = {z * 1000:.1f} mm" if z is not None else "") for k in range(len(frames["images"]))]
    return mosaic(frames["images"], stripes, lambda t, s, sc, k: draw_stripe(t, s, sc, CAMERA_COLOURS[k % 4]),
                  captions=captions)


def calibration_mosaic(calibration: dict) -> np.ndarray:
    """The calibration view: every camera's calibration image with what was detected on it."""
    cams = calibration["cameras"]
    return mosaic([c["image"] for c in cams], cams, lambda t, c, sc, k: draw_calibration(t, c, sc))
