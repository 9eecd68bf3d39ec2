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
    cols = np.random.default_rng(0).choice(cols, size=min(80, len(cols)), replace=False)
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
    return max(float(np.median(sig)), 0.3) if len(sig) >= 5 else np.inf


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


def stripe_regions(on: np.ndarray, off: np.ndarray | None, tile: int = 64, factor: int = 8,
                   min_snr: float = 5.0) -> list[tuple[int, int, int, int]]:
    """Boxes ``(y0, y1, x0, x1)`` that hold the stripe: runs of ``tile``-pixel tiles, per tile row, whose
    block means (``factor`` x ``factor``) stand out of the noise. On a 24-MP frame the stripe covers a
    few per cent of the pixels, so the sub-pixel work is done only there."""
    h, w = on.shape
    hc, wc = h // factor, w // factor
    if hc < 2 or wc < 2:
        return [(0, h, 0, w)]
    con = cv2.resize(on[: hc * factor, : wc * factor], (wc, hc), interpolation=cv2.INTER_AREA).astype(np.float32)
    if off is not None:
        con -= cv2.resize(off[: hc * factor, : wc * factor], (wc, hc), interpolation=cv2.INTER_AREA).astype(np.float32)
    con *= 255.0 / _full_scale(on)
    active = con > max(min_snr * estimate_noise(con), 1.0)
    k = max(1, tile // factor)
    th, tw = -(-hc // k), -(-wc // k)
    pad = np.zeros((th * k, tw * k), bool)
    pad[:hc, :wc] = active
    tiles = pad.reshape(th, k, tw, k).any(axis=(1, 3)).astype(np.uint8)
    tiles = cv2.dilate(tiles, np.ones((3, 3), np.uint8))  # a weak stripe end can sit in the next tile
    boxes = []
    for r in range(th):
        row = tiles[r].astype(bool)
        if not row.any():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, row.astype(np.int8), 0]))
        for c0, c1 in zip(edges[::2], edges[1::2]):
            boxes.append((r * tile, min(h, (r + 1) * tile), c0 * tile, min(w, c1 * tile)))
    return boxes


def _centres(g: np.ndarray, thr: float, core: tuple[int, int, int, int]):
    """Steger centres in the ``core`` box (y0, y1, x0, x1; local coordinates, >= 1 px from g's border)
    of a smoothed image g: returns (x, y, strength, nx, ny) arrays in g's coordinates."""
    y0, y1, x0, x1 = core
    h, w = g.shape
    sub = g[y0:y1, x0:x1]
    ly, lx = np.nonzero(sub > thr)
    yy, xx = ly + y0, lx + x0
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
    # a line, not a blob: curvature across much stronger than along; the centre inside this pixel
    keep = (lam < 0) & (np.abs(ox) <= 0.5 + 1e-9) & (np.abs(oy) <= 0.5 + 1e-9) & (lam < -2.0 * np.abs(lam2)) \
        & np.isfinite(t)
    strength = c - 0.5 * lam * t * t  # peak value of the Taylor model
    return xx[keep] + ox[keep], yy[keep] + oy[keep], strength[keep], nx[keep], ny[keep]


def stripe_points(on: np.ndarray, off: np.ndarray | None = None, sigma: float | None = None,
                  min_snr: float = 8.0, min_rel: float = 0.12, name: str = "frame") -> StripePoints:
    """Sub-pixel stripe centres of a laser-on frame minus its laser-off frame (Steger's method).

    ``sigma``: smoothing in px (default: matched to the measured stripe width). A candidate must exceed
    ``min_snr`` noise sigmas and ``min_rel`` of the brightest stripe's contrast. Only the regions that
    hold the stripe (:func:`stripe_regions`) are processed at full resolution.
    """
    if off is not None and off.shape != on.shape:
        raise InputError(f"{name}: laser-on and laser-off frames differ in size ({on.shape} vs {off.shape})")
    scale = np.float32(255.0 / _full_scale(on))
    h, w = on.shape
    sub = on[::8, ::8].astype(np.float32) - (off[::8, ::8].astype(np.float32) if off is not None else 0)
    noise = estimate_noise(sub * scale)
    boxes = stripe_regions(on, off)
    if not boxes:
        raise FrameProblem(f"{name}: no laser stripe found (the camera sees no laser)")
    margin = 32  # > 4 sigma of the widest smoothing (sigma <= 6) plus the Hessian's pixel
    crops = []
    for y0, y1, x0, x1 in boxes:
        Y0, Y1, X0, X1 = max(0, y0 - margin), min(h, y1 + margin), max(0, x0 - margin), min(w, x1 + margin)
        d = on[Y0:Y1, X0:X1].astype(np.float32)
        if off is not None:
            d -= off[Y0:Y1, X0:X1]
        if scale != 1:
            d *= scale
        core = (max(y0, 1) - Y0, min(y1, h - 1) - Y0, max(x0, 1) - X0, min(x1, w - 1) - X0)
        crops.append(((Y0, X0), core, d))
    if sigma is None:
        biggest = sorted(crops, key=lambda c: -c[2].size)[:4]
        widths = [estimate_width(c[2], max(min_snr * noise, 5.0)) for c in biggest]
        sigma = float(np.clip(0.8 * np.median(widths), 1.0, 6.0))
    # the smoothed stripe's peak is lower than the raw one; smoothed noise is lower too
    g_noise = noise / (2 * np.sqrt(np.pi) * sigma)
    floor = max(min_snr * g_noise, 1.0)
    blurred = [cv2.GaussianBlur(d, (0, 0), sigma) for _, _, d in crops]
    bright = np.concatenate([g[c[0]:c[1], c[2]:c[3]][g[c[0]:c[1], c[2]:c[3]] > floor]
                             for g, (_, c, _) in zip(blurred, crops)])
    if bright.size == 0:
        raise FrameProblem(f"{name}: no laser stripe found (the camera sees no laser)")
    thr = max(floor, min_rel * float(np.percentile(bright, 99)))
    parts = []
    for g, ((Y0, X0), core, _) in zip(blurred, crops):
        x, y, st, nx, ny = _centres(g, thr, core)
        parts.append(np.c_[x + X0, y + Y0, st, nx, ny])
    allp = np.concatenate(parts)
    uv, strength, normal = allp[:, :2], allp[:, 2], allp[:, 3:5]
    uv, strength, normal = _suppress_flanks(uv, strength, normal, 2.0 * np.sqrt(sigma ** 2 + 1.0))
    uv, strength, normal = _reject_isolated(uv, strength, normal)
    if len(uv) == 0:
        raise FrameProblem(f"{name}: no laser stripe found (the camera sees no laser)")
    return StripePoints(uv, strength.astype(np.float64), normal, float(sigma), float(noise))


def _suppress_flanks(uv, strength, normal, reach: float):
    """Non-maximum suppression across the stripe: of two centres less than ``reach`` px apart along the
    normal (and at least 1 px) and side by side along the stripe (within 0.5 px), keep the stronger. Noise can raise a weak
    ridge on a stripe's flank; two real stripes that close would be one blob anyway."""
    if len(uv) < 2:
        return uv, strength, normal
    from scipy.spatial import cKDTree

    pairs = cKDTree(uv).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return uv, strength, normal
    i, j = pairs[:, 0], pairs[:, 1]
    d = uv[j] - uv[i]
    tangent = np.c_[-normal[i, 1], normal[i, 0]]
    side = (np.abs((d * tangent).sum(1)) < 0.5) & (np.abs((d * normal[i]).sum(1)) >= 1.0)
    weaker = np.where(strength[i] < strength[j], i, j)[side]
    keep = np.ones(len(uv), bool)
    keep[weaker] = False
    return uv[keep], strength[keep], normal[keep]


def _reject_isolated(uv, strength, normal, min_length: float = 10.0, min_rel_strength: float = 0.5):
    """Drop centres that do not belong to a stretch of stripe at least ``min_length`` px long, and centres
    weaker than ``min_rel_strength`` of their stretch's median.

    Centres are grouped into connected pieces: each centre's pixel grown by one pixel (3 x 3), pieces
    joined where the grown pixels touch (8-connected), i.e. centres whose pixels are at most 3 apart in x
    and in y (one-pixel gaps are bridged). A hot pixel, a speck of dust or a glint gives a compact piece,
    the laser curve a long one. The groups come from a k-d tree and a sparse graph, not a mask of the
    points' bounding box (which on a 24-MP frame is most of the frame). Where the curve ends (the hem, or
    the fabric hiding it) the blurred stripe runs on past the end with a falling contrast, which is
    exactly half the stripe's at the true end: the strength test cuts that cap.
    """
    if len(uv) == 0:
        return uv, strength, normal
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    ij = np.rint(uv).astype(np.int64)
    pix, first = np.unique(ij, axis=0, return_inverse=True)  # distinct pixels; centres share theirs
    first = first.ravel()
    pairs = cKDTree(pix).query_pairs(3.0, p=np.inf, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(len(pix), len(pix)))
    n, lab_pix = connected_components(graph, directed=False)
    piece = lab_pix[first]
    # extent of a piece: the diagonal of its grown pixels' bounding box, less the growth
    lo = np.full((n, 2), np.iinfo(np.int64).max)
    hi = np.full((n, 2), np.iinfo(np.int64).min)
    np.minimum.at(lo, lab_pix, pix)
    np.maximum.at(hi, lab_pix, pix)
    size = hi - lo + 3
    extent = np.hypot(size[:, 0], size[:, 1]) - 2
    order = np.argsort(piece, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(piece, minlength=n))]
    med = np.zeros(n)
    for k in np.flatnonzero(np.diff(bounds) > 0):
        med[k] = np.median(strength[order[bounds[k]:bounds[k + 1]]])
    ok = (extent[piece] >= min_length) & (strength >= min_rel_strength * med[piece])
    return uv[ok], strength[ok], normal[ok]
