"""Camera calibration: image of the laser plane -> laser-plane coordinates (metres).

Two methods, kept side by side so that they can be compared:

* ``paper`` (§3.1, Eq. 1-4): edge points of the square calibration element; the corner nearest the camera
  is the minimum of the two-segment regression error H(x_s) (Eq. 4) on the element's near edge profile,
  the far corner likewise on its far profile, and the left and right corners are intersections of the
  regression lines. The four corners give the plane-to-image homography with p8 = 1 from the 8x8 linear
  system of Eq. 3, in raw (distorted) pixels.
* ``improved``: lens distortion calibrated from checkerboard views (OpenCV ``calibrateCamera``) and removed
  from the edge points first; then a Hartley-normalised DLT on the four corners, refined by least
  squares over *all* edge points (their distance to the projected element edges). ``improved_nodist`` is
  the same without the distortion step (for the ablation).

The image y axis points down here (the paper uses the bottom-left corner of the photo; the near corner is
then the lowest one, here the one with the largest y).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from scanner_io.errors import InputError
from scanner_io.rig import Camera, corners_of_element, undistort_pixels

METHODS = ("paper", "improved", "improved_nodist")


# --------------------------------------------------------------------------------------------------
# edge points of the element


def element_edge_points(img: np.ndarray, min_area_frac: float = 0.01, name: str = "calibration image"):
    """Sub-pixel edge points of the bright element: (columns x, y_top, y_bottom), 1-D arrays.

    The element is the largest bright blob (Otsu threshold). In every column that crosses it, the top and
    bottom edges are where the lightly smoothed profile crosses half-way between the plate and the
    background level, interpolated linearly: unbiased for a blurred straight edge.
    """
    img = np.asarray(img)
    if img.ndim != 2:
        raise InputError(f"{name}: expected a grey image, got shape {img.shape}")
    f = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0)
    if float(f.max() - f.min()) < 20 * (256 if img.dtype == np.uint16 else 1) / 8:
        raise InputError(f"{name}: no calibration element found (image has no contrast)")
    f8 = cv2.normalize(f, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    _, mask = cv2.threshold(f8, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n < 2:
        raise InputError(f"{name}: no calibration element found")
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = stats[k, cv2.CC_STAT_AREA]
    h, w = img.shape
    if area < min_area_frac * h * w:
        raise InputError(f"{name}: no calibration element found (largest bright region is only "
                         f"{100 * area / (h * w):.2f} % of the image)")
    x0, y0, bw, bh = stats[k, :4]
    if x0 <= 0 or y0 <= 0 or x0 + bw >= w or y0 + bh >= h:
        raise InputError(f"{name}: the calibration element touches the image border; it must be fully in view")
    blob = lab == k
    fg = float(np.median(f[blob]))
    bg = float(np.median(f[~blob]))
    half = 0.5 * (fg + bg)
    # columns well inside the blob's x range: at the left and right corners the two edges merge
    xs = np.arange(x0 + 3, x0 + bw - 3)
    cols = blob[:, xs]
    has = cols.any(axis=0)
    xs, cols = xs[has], cols[:, has]
    top = np.argmax(cols, axis=0)  # first bright row
    bot = h - 1 - np.argmax(cols[::-1], axis=0)  # last bright row

    def crossing(y_out, y_in):
        a, b = f[y_out, xs], f[y_in, xs]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (half - a) / (b - a)
        return y_out + (y_in - y_out) * np.clip(t, 0, 1)

    yt = crossing(np.maximum(top - 1, 0), top)
    yb = crossing(np.minimum(bot + 1, h - 1), bot)
    ok = (bot - top) > 4
    return xs[ok].astype(float), yt[ok], yb[ok]


# --------------------------------------------------------------------------------------------------
# the paper's corner regression (Eq. 4)


def _line(x, y):
    A = np.c_[x, np.ones_like(x)]
    return np.linalg.lstsq(A, y, rcond=None)[0]  # (a, b): y = a x + b


def two_segment_split(x: np.ndarray, y: np.ndarray, min_points: int = 5):
    """Minimise H(x_s) (Eq. 4) over the split: returns (x_s, line_left, line_right, H_min).

    All splits are evaluated at once from prefix sums, so this is O(n) after sorting.
    """
    order = np.argsort(x)
    x, y = np.asarray(x, float)[order], np.asarray(y, float)[order]
    n = len(x)
    if n < 2 * min_points:
        raise InputError(f"calibration: only {n} edge points, need at least {2 * min_points}")
    xm, ym = x.mean(), y.mean()  # centre for numerical stability
    xc, yc = x - xm, y - ym

    def sse(cx, cy):
        k = np.arange(1, len(cx) + 1)
        sx, sy = np.cumsum(cx), np.cumsum(cy)
        sxx, sxy, syy = np.cumsum(cx * cx), np.cumsum(cx * cy), np.cumsum(cy * cy)
        vxx = sxx - sx * sx / k
        vxy = sxy - sx * sy / k
        vyy = syy - sy * sy / k
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(vxx > 0, vyy - vxy * vxy / vxx, np.inf)

    left = sse(xc, yc)  # left[i]: points 0..i
    right = sse(xc[::-1], yc[::-1])[::-1]  # right[i]: points i..n-1
    H = np.full(n, np.inf)
    idx = np.arange(min_points, n - min_points)
    H[idx] = left[idx - 1] + right[idx]
    s = int(np.argmin(H))
    la = _line(x[:s], y[:s])
    lb = _line(x[s:], y[s:])
    return 0.5 * (x[s - 1] + x[s]), la, lb, float(H[s])


def _intersect(l1, l2) -> np.ndarray:
    a1, b1 = l1
    a2, b2 = l2
    if abs(a1 - a2) < 1e-12:
        raise InputError("calibration: element edges are parallel in the image; is the element square-on?")
    x = (b2 - b1) / (a1 - a2)
    return np.array([x, a1 * x + b1])


def regression_corners(top: np.ndarray, bot: np.ndarray):
    """The paper's four corners from the element's edge points: (near, right, far, left) (4, 2) and the
    four regression lines.

    ``top``/``bot`` (N, 2) are the far and near edge profiles. near = intersection of the two regression
    lines of the near profile at its H-minimum split (Eq. 4), far = the same on the far profile,
    left/right = intersections of the near and far lines on each side.
    """
    _, bl, br, _ = two_segment_split(bot[:, 0], bot[:, 1])
    _, tl, tr, _ = two_segment_split(top[:, 0], top[:, 1])
    near, far = _intersect(bl, br), _intersect(tl, tr)
    left, right = _intersect(bl, tl), _intersect(br, tr)
    return np.array([near, right, far, left]), {"near_left": bl, "near_right": br, "far_left": tl, "far_right": tr}


# --------------------------------------------------------------------------------------------------
# homographies


def homography_eq3(plane: np.ndarray, image: np.ndarray) -> np.ndarray:
    """The paper's Eq. 3: four plane points t -> four image points v, p8 = 1, as an 8x8 linear system."""
    A = np.zeros((8, 8))
    rhs = np.zeros(8)
    for i, ((tx, ty), (vx, vy)) in enumerate(zip(plane, image)):
        A[2 * i] = [tx, ty, 1, 0, 0, 0, -vx * tx, -vx * ty]
        A[2 * i + 1] = [0, 0, 0, tx, ty, 1, -vy * tx, -vy * ty]
        rhs[2 * i], rhs[2 * i + 1] = vx, vy
    try:
        p = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        raise InputError("calibration: the four corners are degenerate (three in a line)") from None
    return np.append(p, 1.0).reshape(3, 3)


def _normaliser(pts: np.ndarray) -> np.ndarray:
    c = pts.mean(axis=0)
    s = np.sqrt(2) / max(np.mean(np.linalg.norm(pts - c, axis=1)), 1e-12)
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])


def homography_dlt(plane: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Hartley-normalised DLT (SVD) plane -> image, scaled so that H[2, 2] = 1."""
    Tp, Ti = _normaliser(plane), _normaliser(image)
    P = apply_h(Tp, plane)
    I = apply_h(Ti, image)
    rows = []
    for (x, y), (u, v) in zip(P, I):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.asarray(rows))
    Hn = vt[-1].reshape(3, 3)
    H = np.linalg.inv(Ti) @ Hn @ Tp
    return H / H[2, 2]


def apply_h(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, float).reshape(-1, 2)
    q = np.c_[pts, np.ones(len(pts))] @ np.asarray(H).T
    return q[:, :2] / q[:, 2:3]


def refine_homography(H0: np.ndarray, plane_corners: np.ndarray, edge_pts: np.ndarray, side: np.ndarray):
    """Refine plane->image H so that every edge point lies on the image of its element edge.

    ``side[i]`` says which edge (corner k to corner k+1) point i belongs to. The residual is the point's
    distance to the projected edge line, in pixels (the geometric error). Robust (soft L1) so that a few
    bad edge points do not pull the fit.
    """
    L = np.array([np.cross(np.r_[plane_corners[k], 1], np.r_[plane_corners[(k + 1) % 4], 1]) for k in range(4)])
    Ph = np.c_[edge_pts, np.ones(len(edge_pts))]
    scale = np.abs(H0[2, 2])

    def lines(h):
        H = np.append(h, scale).reshape(3, 3)
        return (np.linalg.inv(H).T @ L.T).T  # image lines l' = H^-T l

    def resid(h):
        li = lines(h)[side]
        return (li * Ph).sum(1) / np.hypot(li[:, 0], li[:, 1])

    res = least_squares(resid, H0.ravel()[:8], loss="soft_l1", f_scale=0.5, x_scale="jac", method="trf")
    H = np.append(res.x, scale).reshape(3, 3)
    return H / H[2, 2], resid(res.x)


# --------------------------------------------------------------------------------------------------
# lens calibration


def find_checkerboard(img: np.ndarray, pattern: tuple[int, int]):
    """Inner corners (N, 2) of a checkerboard, sub-pixel, or None. Large frames are searched downscaled."""
    img = np.asarray(img)
    if img.dtype != np.uint8:
        img = (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    scale = min(1.0, 1600.0 / max(img.shape))
    small = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else img
    ok, c = cv2.findChessboardCorners(small, tuple(pattern), flags=cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    c = (c.reshape(-1, 2) + 0.5) / scale - 0.5
    # the sub-pixel search window must stay inside one square; squares here are >= ~25 px
    win = max(3, int(round(4 / scale)))
    c = cv2.cornerSubPix(img, c.reshape(-1, 1, 2).astype(np.float32), (win, win), (-1, -1),
                         (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
    return c.reshape(-1, 2).astype(np.float64)


def calibrate_lens(images, pattern, square_m: float, image_size: tuple[int, int]):
    """Intrinsics and distortion (k1 k2 p1 p2, k3 fixed at 0) from checkerboard views.

    Returns (K, dist, rms_px, views_used). Raises InputError if fewer than 3 views show the board.
    """
    nx, ny = pattern
    obj = np.zeros((nx * ny, 3), np.float32)
    obj[:, :2] = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * square_m
    objs, imgs = [], []
    for im in images:
        c = find_checkerboard(im, pattern)
        if c is not None:
            objs.append(obj)
            imgs.append(c.astype(np.float32).reshape(-1, 1, 2))
    if len(imgs) < 3:
        raise InputError(f"lens calibration: the checkerboard ({nx}x{ny} inner corners) was found in only "
                         f"{len(imgs)} of {len(images)} views; need at least 3")
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, tuple(image_size), None, None,
                                             flags=cv2.CALIB_FIX_K3)
    return K, dist.ravel()[:5], float(rms), len(imgs)


# --------------------------------------------------------------------------------------------------


@dataclass
class CameraCalibration:
    """One camera's calibration. ``H`` maps laser-plane metres to working pixels: raw pixels when
    ``undistort`` is False, otherwise undistorted pixels (K applied to undistorted normalised coords)."""

    serial: str
    method: str
    K: np.ndarray
    dist: np.ndarray
    H: np.ndarray
    undistort: bool
    corners_px: np.ndarray  # (4, 2) element corners in working pixels, in plane-corner order
    info: dict = field(default_factory=dict)

    def working_pixels(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        if not self.undistort:
            return uv
        xn = undistort_pixels(uv, self.K, self.dist)
        return xn @ self.K[:2, :2].T + self.K[:2, 2]

    def image_to_plane(self, uv: np.ndarray) -> np.ndarray:
        """Raw image points (N, 2) -> laser-plane points (N, 2), metres."""
        return apply_h(np.linalg.inv(self.H), self.working_pixels(uv))

    def plane_to_image(self, xy: np.ndarray) -> np.ndarray:
        """Laser-plane points -> raw image pixels (re-distorted when needed)."""
        w = apply_h(self.H, xy)
        if not self.undistort:
            return w
        from scanner_io.rig import distort_normalized
        xn = (w - self.K[:2, 2]) / np.diag(self.K)[:2]
        return distort_normalized(xn, self.dist) @ self.K[:2, :2].T + self.K[:2, 2]

    def to_dict(self) -> dict:
        return {"serial": self.serial, "method": self.method, "K": self.K.tolist(), "dist": self.dist.tolist(),
                "homography_plane_to_image": self.H.tolist(), "undistort": self.undistort,
                "corners_px": self.corners_px.tolist(), **self.info}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraCalibration":
        extra = {k: v for k, v in d.items() if k not in
                 ("serial", "method", "K", "dist", "homography_plane_to_image", "undistort", "corners_px")}
        return cls(d["serial"], d["method"], np.asarray(d["K"], float), np.asarray(d["dist"], float),
                   np.asarray(d["homography_plane_to_image"], float), bool(d["undistort"]),
                   np.asarray(d["corners_px"], float), extra)


def _corner_order(cam: Camera, element: dict) -> np.ndarray:
    """Indices of the plane corners seen as (near, right, far, left) by this camera (from its nominal pose)."""
    xy = corners_of_element(element)
    uv = cam.project(np.c_[xy, np.zeros(4)], 0.0, distort=False)
    near = int(np.argmax(uv[:, 1]))
    far = int(np.argmin(uv[:, 1]))
    rest = [i for i in range(4) if i not in (near, far)]
    right, left = sorted(rest, key=lambda i: -uv[i, 0])
    order = np.array([near, right, far, left])
    if len(set(order.tolist())) != 4:
        raise InputError(f"camera {cam.serial}: cannot tell the element's corners apart from this pose")
    return order


def calibrate_camera(cam: Camera, element: dict, element_img: np.ndarray, method: str = "improved",
                     checker_imgs=None, checkerboard: dict | None = None, lens=None) -> CameraCalibration:
    """Calibrate one camera from its image of the element (and checkerboard views for ``improved``).

    ``lens`` = (K, dist, rms, views) skips the checkerboard step (reuse one lens calibration for several
    methods).
    """
    if method not in METHODS:
        raise InputError(f"unknown calibration method '{method}' (choose from {', '.join(METHODS)})")
    w, h = cam.resolution
    if element_img.shape[:2] != (h, w):
        raise InputError(f"camera {cam.serial}: calibration image is {element_img.shape[1]}x{element_img.shape[0]}, "
                         f"the rig says {w}x{h}")
    x, yt, yb = element_edge_points(element_img, name=f"camera {cam.serial} calibration image")
    order = _corner_order(cam, element)
    plane = corners_of_element(element)[order]  # (near, right, far, left) in metres
    info: dict = {"edge_points": int(2 * len(x))}
    if method == "paper":
        corners, _ = regression_corners(np.c_[x, yt], np.c_[x, yb])
        H = homography_eq3(plane, corners)
        K, dist, undist = cam.K.copy(), np.zeros(5), False
        pts, side = _edge_sides_xy(np.c_[x, yt], np.c_[x, yb], corners)
        l = _edge_residuals(H, plane, pts, side)
        info["edge_rms_px"] = float(np.sqrt(np.mean(l ** 2)))
    else:
        undist = method == "improved"
        if undist:
            if lens is None:
                if not checker_imgs:
                    raise InputError(f"camera {cam.serial}: the improved calibration needs checkerboard views")
                cb = checkerboard or {}
                lens = calibrate_lens(checker_imgs, tuple(cb.get("inner_corners", (9, 6))),
                                      float(cb.get("square_m", 0.02)), (w, h))
            K, dist, rms, views = lens
            info.update(checkerboard_rms_px=rms, checkerboard_views=views)
        else:
            K, dist = cam.K.copy(), np.zeros(5)
        top = np.c_[x, yt]
        bot = np.c_[x, yb]
        if undist:
            top = undistort_pixels(top, K, dist) @ K[:2, :2].T + K[:2, 2]
            bot = undistort_pixels(bot, K, dist) @ K[:2, :2].T + K[:2, 2]
        # undistortion moves points off their columns; the split and line fits do not need columns
        corners, _ = regression_corners(top, bot)
        H0 = homography_dlt(plane, corners)
        pts, side = _edge_sides_xy(top, bot, corners)
        H, r = refine_homography(H0, plane, pts, side)
        info["edge_rms_px"] = float(np.sqrt(np.mean(r ** 2)))
        corners = apply_h(H, plane)
    info["corner_order"] = order.tolist()
    return CameraCalibration(cam.serial, method, np.asarray(K, float), np.asarray(dist, float), H, undist,
                             apply_h(H, plane) if method != "paper" else corners, info)


def _edge_sides_xy(top, bot, corners, margin_px: float = 6.0):
    """Assign edge points to element edges (near->right = 0, right->far = 1, far->left = 2, left->near = 3),
    dropping points within ``margin_px`` of a corner, where blur rounds the edge."""
    near, right, far, left = corners
    sides = [(bot, bot[:, 0] >= near[0], 0), (top, top[:, 0] >= far[0], 1),
             (top, top[:, 0] < far[0], 2), (bot, bot[:, 0] < near[0], 3)]
    pts, side = [], []
    for P, sel, k in sides:
        Q = P[sel]
        d = np.min(np.linalg.norm(Q[:, None, :] - corners[None], axis=2), axis=1)
        Q = Q[d > margin_px]
        pts.append(Q)
        side.append(np.full(len(Q), k))
    return np.concatenate(pts), np.concatenate(side)


def _edge_residuals(H, plane, pts, side):
    L = np.array([np.cross(np.r_[plane[k], 1], np.r_[plane[(k + 1) % 4], 1]) for k in range(4)])
    li = (np.linalg.inv(H).T @ L.T).T[side]
    return (li * np.c_[pts, np.ones(len(pts))]).sum(1) / np.hypot(li[:, 0], li[:, 1])
