"""Sub-pixel centres of the laser stripe in one camera frame.

``stripe_points(on, off)`` subtracts the laser-off frame (ambient light, the fabric's own texture), smooths
the difference with a Gaussian matched to the stripe width, and finds the centre line with Steger's
method: at each candidate pixel the Hessian's strongest negative curvature gives the normal across the
stripe, and a second-order Taylor step along it gives the sub-pixel centre (kept only if it falls inside
that pixel). It works for any stripe direction (steep or flat), and several stripes in one column are
several centres, not one averaged peak. Outliers are rejected by contrast and by isolation.

Frames are checked first (``check_frame``): a black frame, a saturated frame, or a pair whose sizes
differ is reported, never silently turned into points.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from scanner_io.errors import InputError


@dataclass
class StripePoints:
    """Stripe centres of one frame: ``uv`` (N, 2) sub-pixel image points, ``strength`` (N,) contrast in
    DN of the smoothed difference, ``normal`` (N, 2) unit normals across the stripe."""

    uv: np.ndarray
    strength: np.ndarray
    normal: np.ndarray
    sigma_px: float
    noise_dn: float

    def __len__(self) -> int:
        return len(self.uv)


class FrameProblem(Exception):
    """A frame that cannot give stripe points (black, saturated, no laser); the caller decides whether it
    is a warning (coverage lost) or an error."""


def _full_scale(img: np.ndarray) -> float:
    return 65535.0 if img.dtype == np.uint16 else 255.0


def check_frame(img: np.ndarray, name: str, expected_shape: tuple[int, int] | None = None) -> None:
    """Raise InputError for a frame that is not a usable grey image, FrameProblem for black/saturated."""
    if not isinstance(img, np.ndarray) or img.ndim != 2:
        raise InputError(f"{name}: expected a 2-D grey image, got {getattr(img, 'shape', type(img))}")
    if expected_shape is not None and img.shape != tuple(expected_shape):
        raise InputError(f"{name}: image is {img.shape[1]}x{img.shape[0]} px, expected "
                         f"{expected_shape[1]}x{expected_shape[0]} (wrong camera or a resized file?)")
    top = _full_scale(img)
    # a subsample is enough to tell a black or blown-out frame, and it is 100x cheaper on 24 MP
    sub = img[::7, ::7]
    if float(sub.max()) < 0.02 * top:
        raise FrameProblem(f"{name}: frame is black (max {sub.max()}); lens cap, exposure or camera fault")
    if float(np.mean(sub >= top)) > 0.2:
        raise FrameProblem(f"{name}: frame is saturated ({100 * np.mean(sub >= top):.0f} % of pixels at "
                           f"full scale); reduce exposure or laser power")


def estimate_noise(diff: np.ndarray) -> float:
    """Robust noise sigma of a difference image: MAD of neighbouring-pixel differences (ignores the stripe)."""
    sub = diff[::3, ::3]
    d = (sub[:, 1:] - sub[:, :-1]).ravel()
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2)) + 1e-6


def _profile_width(diff: np.ndarray, thr: float) -> float:
    """Median second-moment width (px) of the stripe's profile along the columns of ``diff``."""
    ys, xs = np.nonzero(diff > thr)
    if len(xs) == 0:
        return np.inf
    cols = np.unique(xs)
    cols = np.random.default_rng(0).choice(cols, size=min(200, len(cols)), replace=False)
    h = diff.shape[0]
    sig = []
    for c in cols:
        y = ys[xs == c]
        if y.max() - y.min() > 40:  # the stripe runs along this column, or crosses it twice
            continue
        peak = int(y[np.argmax(diff[y, c])])
        lo, hi = max(peak - 15, 0), min(peak + 16, h)
        p = np.clip(diff[lo:hi, c], 0, None)
        p = np.where(p > 0.1 * p.max(), p, 0)
        if p.sum() <= 0:
            continue
        yy = np.arange(lo, hi)
        m = (p * yy).sum() / p.sum()
        sig.append(np.sqrt((p * (yy - m) ** 2).sum() / p.sum()))
    return float(np.median(sig)) if len(sig) >= 5 else np.inf


def estimate_width(diff: np.ndarray, thr: float) -> float:
    """Gaussian sigma (px) of the stripe profile across the stripe.

    A stripe at angle theta has column profiles sigma/|cos theta| wide and row profiles sigma/|sin theta|
    wide, so 1/sigma^2 = 1/sigma_col^2 + 1/sigma_row^2 whatever the direction.
    """
    sc = _profile_width(diff, thr)
    sr = _profile_width(diff.T, thr)
    if not np.isfinite(sc) and not np.isfinite(sr):
        return 1.5
    return float(1.0 / np.sqrt(1.0 / sc ** 2 + 1.0 / sr ** 2))


def stripe_points(on: np.ndarray, off: np.ndarray | None = None, sigma: float | None = None,
                  min_snr: float = 8.0, min_rel: float = 0.12, name: str = "frame") -> StripePoints:
    """Sub-pixel stripe centres of a laser-on frame minus its laser-off frame (Steger's method).

    ``sigma``: smoothing in px (default: matched to the measured stripe width). A candidate must exceed
    ``min_snr`` noise sigmas and ``min_rel`` of the brightest stripe's contrast.
    """
    if off is not None and off.shape != on.shape:
        raise InputError(f"{name}: laser-on and laser-off frames differ in size ({on.shape} vs {off.shape})")
    scale = 255.0 / _full_scale(on)
    diff = on.astype(np.float32)
    if off is not None:
        diff -= off.astype(np.float32)
    if scale != 1.0:
        diff *= scale
    noise = estimate_noise(diff)
    coarse_thr = max(min_snr * noise, 5.0)
    if sigma is None:
        sigma = float(np.clip(0.8 * estimate_width(diff, coarse_thr), 1.0, 6.0))
    g = cv2.GaussianBlur(diff, (0, 0), sigma)
    # the smoothed stripe's peak is lower than the raw one; smoothed noise is lower too
    g_noise = noise / (2 * np.sqrt(np.pi) * sigma)
    top = float(np.percentile(g[g > max(min_snr * g_noise, 1.0)], 99)) if np.any(g > max(min_snr * g_noise, 1.0)) else 0.0
    if top <= 0:
        raise FrameProblem(f"{name}: no laser stripe found (the camera sees no laser)")
    thr = max(min_snr * g_noise, min_rel * top)
    h, w = g.shape
    cand = np.flatnonzero(g[1:-1, 1:-1] > thr)
    yy = cand // (w - 2) + 1
    xx = cand % (w - 2) + 1
    idx = yy * w + xx
    G = g.ravel()
    c = G[idx]
    gx = 0.5 * (G[idx + 1] - G[idx - 1])
    gy = 0.5 * (G[idx + w] - G[idx - w])
    gxx = G[idx + 1] - 2 * c + G[idx - 1]
    gyy = G[idx + w] - 2 * c + G[idx - w]
    gxy = 0.25 * (G[idx + w + 1] - G[idx + w - 1] - G[idx - w + 1] + G[idx - w - 1])
    # eigen-decomposition of [[gxx, gxy], [gxy, gyy]]: the most negative eigenvalue is across the stripe
    tr = 0.5 * (gxx + gyy)
    disc = np.sqrt(0.25 * (gxx - gyy) ** 2 + gxy ** 2)
    lam = tr - disc
    lam2 = tr + disc
    nx = gxy
    ny = lam - gxx
    small = (np.abs(nx) + np.abs(ny)) < 1e-12
    nx = np.where(small, np.where(gxx < gyy, 1.0, 0.0), nx)
    ny = np.where(small, np.where(gxx < gyy, 0.0, 1.0), ny)
    nn = np.hypot(nx, ny)
    nx, ny = nx / nn, ny / nn
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(gx * nx + gy * ny) / lam
    ox, oy = t * nx, t * ny
    # a line, not a blob: curvature across much stronger than along
    keep = (lam < 0) & (np.abs(ox) <= 0.5 + 1e-9) & (np.abs(oy) <= 0.5 + 1e-9) & (lam < -2.0 * np.abs(lam2)) & np.isfinite(t)
    uv = np.c_[xx[keep] + ox[keep], yy[keep] + oy[keep]]
    strength = c[keep] - 0.5 * lam[keep] * t[keep] ** 2  # peak value of the Taylor model
    normal = np.c_[nx[keep], ny[keep]]
    uv, strength, normal = _reject_isolated(uv, strength, normal)
    if len(uv) == 0:
        raise FrameProblem(f"{name}: no laser stripe found (the camera sees no laser)")
    return StripePoints(uv, strength.astype(np.float64), normal, float(sigma), float(noise))


def _reject_isolated(uv, strength, normal, min_length: float = 10.0):
    """Drop centres that do not belong to a stretch of stripe at least ``min_length`` px long.

    Centres are drawn into a mask, joined across one-pixel gaps, and grouped into connected pieces; a hot
    pixel, a speck of dust or a glint gives a compact piece, the laser curve a long one.
    """
    if len(uv) == 0:
        return uv, strength, normal
    ij = np.rint(uv).astype(np.int64)
    lo = ij.min(axis=0) - 2
    ij -= lo
    w, h = ij.max(axis=0) + 3
    mask = np.zeros((h, w), np.uint8)
    mask[ij[:, 1], ij[:, 0]] = 1
    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    extent = np.hypot(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]) - 2
    ok = extent[lab[ij[:, 1], ij[:, 0]]] >= min_length
    return uv[ok], strength[ok], normal[ok]
