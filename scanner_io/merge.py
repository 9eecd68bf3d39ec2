"""From stripe points to one section per level: plane mapping, the merge of four views, coverage.

Each camera's stripe centres are mapped into the laser plane by its calibration (pedestal-frame x, y in
metres, since the plane's origin is on the pedestal axis). The four views overlap at their edges. Per
angular bin, the views that agree (within ``agree_m`` of the camera looking most squarely at that angle)
are all kept, so the overlap averages their noise; a view that disagrees there sees another part of a
fold or a reflection, and the squarest view wins. The angular coverage is the fraction of bins with
points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TWO_PI = 2 * np.pi
DIP_DEPTH = 0.5  # how far (in level spacings) the hem dips at the middle of a run that ends above the next level


@dataclass
class MergedSection:
    """A level's merged stripe points: ``xy`` (N, 2) m, ``camera`` (N,) index of the view each came from,
    ``phi``/``r`` polar form about the pedestal axis, ``coverage`` (0..1), per-camera point counts."""

    z: float
    xy: np.ndarray
    camera: np.ndarray
    coverage: float
    per_camera: dict = field(default_factory=dict)
    dropped_disagreeing: int = 0

    @property
    def phi(self) -> np.ndarray:
        return np.mod(np.arctan2(self.xy[:, 1], self.xy[:, 0]), TWO_PI)

    @property
    def r(self) -> np.ndarray:
        return np.hypot(self.xy[:, 0], self.xy[:, 1])


def angular_coverage(phi: np.ndarray, bin_deg: float = 1.0) -> float:
    """Fraction of the full turn whose ``bin_deg`` bins hold at least one point."""
    n = int(round(360.0 / bin_deg))
    if len(phi) == 0:
        return 0.0
    b = np.floor(np.mod(phi, TWO_PI) / TWO_PI * n).astype(int) % n
    return float(len(np.unique(b)) / n)


def merge_views(views: list[tuple[np.ndarray, int]], camera_azimuth: dict[int, float], z: float = 0.0,
                bin_deg: float = 1.0, agree_m: float = 1.5e-3, r_max: float | None = None) -> MergedSection:
    """Merge per-camera plane points ``[(xy (N, 2), camera), ...]`` into one section.

    ``camera_azimuth[c]`` is camera c's direction from the axis (rad). Points beyond ``r_max`` (outside the
    sample's reach) are dropped as stray light.
    """
    xs, cs = [], []
    for xy, c in views:
        xy = np.asarray(xy, float).reshape(-1, 2)
        if r_max is not None:
            xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= r_max]
        xs.append(xy)
        cs.append(np.full(len(xy), int(c)))
    if not xs or sum(len(x) for x in xs) == 0:
        return MergedSection(z, np.zeros((0, 2)), np.zeros(0, int), 0.0, {})
    xy = np.concatenate(xs)
    cam = np.concatenate(cs)
    phi = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), TWO_PI)
    r = np.hypot(xy[:, 0], xy[:, 1])
    n = int(round(360.0 / bin_deg))
    b = np.floor(phi / TWO_PI * n).astype(int) % n
    keep = np.ones(len(xy), bool)
    centre = (np.arange(n) + 0.5) * TWO_PI / n
    # only bins seen by more than one camera need a decision
    key = b * 64 + cam
    uniq_key, inv = np.unique(key, return_inverse=True)
    ub, uc = uniq_key // 64, uniq_key % 64
    med = np.array([np.median(r[inv == k]) for k in range(len(uniq_key))]) if len(uniq_key) < 20000 else None
    if med is None:  # pragma: no cover - huge clouds; fall back to a sort-based median
        med = np.zeros(len(uniq_key))
        order = np.argsort(inv, kind="stable")
        splits = np.split(r[order], np.cumsum(np.bincount(inv))[:-1])
        med = np.array([np.median(s) for s in splits])
    counts = np.bincount(ub, minlength=n)
    for bb in np.flatnonzero(counts > 1):
        sel = np.flatnonzero(ub == bb)
        az = np.array([camera_azimuth.get(int(c), 0.0) for c in uc[sel]])
        off = np.abs((az - centre[bb] + np.pi) % TWO_PI - np.pi)
        ref = sel[np.argmin(off)]
        for k in sel:
            if abs(med[k] - med[ref]) > agree_m:
                keep[(b == bb) & (cam == uc[k])] = False
    per_camera = {int(c): int(np.sum(cam[keep] == c)) for c in np.unique(cam)}
    return MergedSection(z, xy[keep], cam[keep], angular_coverage(phi[keep], bin_deg), per_camera,
                         int((~keep).sum()))


def distance_to_segments(points: np.ndarray, segments: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Distance (N,) from each 2-D point to the nearest of the 2-D segments (S, 2, 2)."""
    points = np.asarray(points, float).reshape(-1, 2)
    a = np.asarray(segments, float)[:, 0, :2]
    d = np.asarray(segments, float)[:, 1, :2] - a
    dd = np.maximum((d * d).sum(1), 1e-30)
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :]
        t = np.clip(((p - a) * d).sum(2) / dd, 0, 1)
        q = a + t[..., None] * d
        out[s:s + chunk] = np.sqrt(((p - q) ** 2).sum(2).min(1))
    return out


def outer_profile(phi: np.ndarray, r: np.ndarray, bins: int = 720) -> np.ndarray:
    """The outer profile R(phi_k) at the bin centres phi_k = (k + 1/2) 2 pi / bins: NaN where the bin holds
    no point (the shadow's view of a section, as :mod:`scanner_io.sections` defines it).

    Each bin's outermost point is kept at its own angle and the profile is interpolated from those to the
    bin centres; taking the bin's maximum as its value would bias the enclosed area upwards (by 0.2-0.4
    DC points at 720 bins on real drapes, whose fold flanks are steep in phi).
    """
    phi = np.mod(np.asarray(phi, float), TWO_PI)
    r = np.asarray(r, float)
    out = np.full(bins, np.nan)
    if len(r) == 0:
        return out
    b = np.floor(phi / TWO_PI * bins).astype(int) % bins
    order = np.lexsort((r, b))  # by bin, then radius: the last of each bin is its outermost point
    last = np.r_[b[order][1:] != b[order][:-1], True]
    pick = order[last]
    pb, pphi, pr = b[pick], phi[pick], r[pick]
    if len(pick) == 1:
        out[pb] = pr
        return out
    centres = (pb + 0.5) * TWO_PI / bins
    xp = np.r_[pphi[-1] - TWO_PI, pphi, pphi[0] + TWO_PI]
    fp = np.r_[pr[-1], pr, pr[0]]
    val = np.interp(centres, xp, fp)
    # interpolate only between neighbouring bins; next to a gap keep the bin's own outermost point
    nb = np.r_[pb[-1] - bins, pb, pb[0] + bins]
    lonely = ((nb[1:-1] - nb[:-2]) > 1) | ((nb[2:] - nb[1:-1]) > 1)
    out[pb] = np.where(lonely, pr, val)
    return out


def _runs(mask: np.ndarray):
    """Circular runs of equal values: list of (start, length, value) over a 1-D array."""
    n = len(mask)
    change = np.flatnonzero(mask != np.roll(mask, 1))
    if len(change) == 0:
        return [(0, n, mask[0])]
    out = []
    for i, s in enumerate(change):
        e = change[(i + 1) % len(change)]
        out.append((int(s), int((e - s) % n) or n, mask[s]))
    return out


def hem_heights(lowest: np.ndarray, z_levels: np.ndarray) -> np.ndarray:
    """Estimated hem height per bin from the lowest level each bin reaches.

    A bin whose lowest lit level is k has its hem between z[k+1] and z[k]. The hem crosses z[k+1] where
    such a bin meets a bin that reaches deeper, and z[k] where it meets one that stops higher: those
    crossings are the ends of the open arcs. Between them the hem height is interpolated linearly along
    phi; where both ends of a run cross the same level the run is a bump (or dip) of the hem, taken to
    reach half-way between the levels at its middle.
    """
    n = len(lowest)
    zl = np.append(z_levels, z_levels[-1])  # below the lowest level: no information, stay at it
    out = np.full(n, np.nan)
    for start, length, k in _runs(lowest):
        if k < 0:
            continue
        left = lowest[(start - 1) % n]
        right = lowest[(start + length) % n]
        lo, hi = zl[k + 1], zl[k]
        zl_end = lo if left > k else hi
        zr_end = lo if right > k else hi
        t = (np.arange(length) + 0.5) / length
        z = zl_end + (zr_end - zl_end) * t
        if zl_end == zr_end and lo != hi:
            mid = 0.5 * (lo + hi)
            z = zl_end + (mid - zl_end) * (1 - np.abs(2 * t - 1))
        if length == n:
            z = np.full(n, 0.5 * (lo + hi))
        out[(start + np.arange(length)) % n] = z
    return out


def hem_increments(lowest: np.ndarray, prof: np.ndarray, z: np.ndarray, slope: np.ndarray,
                   dip_depth: float = 0.5) -> np.ndarray:
    """How far the hem reaches beyond the lowest level that sees it, per bin (m).

    A run of bins whose lowest lit level is k ends, on each side, either next to bins that reach level
    k+1 (the hem crosses z[k+1] there, and the two levels' radii at that neighbour measure how much the
    fabric flares out over the gap) or next to bins that stop higher (the hem crosses z[k]: no flare
    left). Inside the run the increment is interpolated along phi between its two ends; where both ends
    cross z[k+1] the hem rises between them (a bump), and half the flare is assumed at its middle; where
    both ends cross z[k] (a dip) the flare at the middle is the slope times half a level spacing.
    """
    n = len(lowest)
    L = len(z)
    out = np.zeros(n)
    for start, length, k in _runs(lowest):
        if k < 0 or k >= L - 1:
            continue
        idx = (start + np.arange(length)) % n
        if length == n:
            continue

        def end_inc(j):
            if lowest[j] > k and np.isfinite(prof[k + 1, j]) and np.isfinite(prof[k, j]):
                return max(prof[k + 1, j] - prof[k, j], 0.0), True
            return 0.0, False

        il, deep_l = end_inc((start - 1) % n)
        ir, deep_r = end_inc((start + length) % n)
        t = (np.arange(length) + 0.5) / length
        inc = il + (ir - il) * t
        hat = 1 - np.abs(2 * t - 1)  # 0 at the ends, 1 in the middle
        if deep_l and deep_r:
            inc *= 1 - 0.5 * hat
        elif not deep_l and not deep_r:
            inc = np.clip(slope[idx], 0, 3) * dip_depth * (z[k] - z[k + 1]) * hat
        out[idx] = inc
    return out


def fill_occlusion_gaps(prof: np.ndarray, max_gap_bins: int = 6) -> np.ndarray:
    """Close gaps of at most ``max_gap_bins`` bins in each level's profile (rows), by circular linear
    interpolation in phi. A short gap between two seen stretches is a part of the curve hidden from every
    camera, not the end of the fabric."""
    out = prof.copy()
    n = prof.shape[1]
    for k in range(prof.shape[0]):
        seen = np.isfinite(prof[k])
        if seen.all() or seen.sum() < 2:
            continue
        for start, length, value in _runs(seen):
            if value or length > max_gap_bins:
                continue
            a, b = (start - 1) % n, (start + length) % n
            t = (np.arange(length) + 1) / (length + 1)
            out[k, (start + np.arange(length)) % n] = prof[k, a] + (prof[k, b] - prof[k, a]) * t
    return out


def curtain_profiles(sections: list[MergedSection], bins: int = 720, hem_extrapolation: str | bool = "measured",
                     max_gap_bins: int = 0, return_interpolated: bool = False):
    """Outer profiles of the levels, with the gaps below the hem closed by the hem's curtain.

    Below the hem's highest point a level is an open arc: the fabric has ended above it at the other
    angles. The geometry core closes mesh sections the same way (``add_hem_curtain``: the hem dropped
    straight down), so a bin that a level does not reach takes the hem's radius there. The hem lies
    between the last level that reached the bin and the next; with ``hem_extrapolation`` its height comes
    from :func:`hem_heights` and its radius continues the flare dR/dz measured between the bin's two
    lowest levels (clipped to 0..3), instead of the last level's radius (which loses 2-7 DC points with
    6 mm between levels). Bins no level reaches stay NaN.

    Views blocked by the fabric are closed first: a level that misses a bin seen just above and somewhere
    below is interpolated in z (and, with ``max_gap_bins`` > 0, short gaps in phi are closed by
    :func:`fill_occlusion_gaps`; off by default, since narrow gaps between two folds' arcs are real).

    Returns (phi (bins,), r (L, bins), filled (L, bins) bool), rows in the order of ``sections``, and
    with ``return_interpolated`` also the (L, bins) mask of values interpolated in z (leave them out of
    the shadow: a fold that swings sideways with depth also leaves such gaps, and it casts no shadow
    there).
    """
    order = np.argsort([-s.z for s in sections])
    z = np.array([sections[i].z for i in order])
    phi = (np.arange(bins) + 0.5) * TWO_PI / bins
    prof = np.array([outer_profile(sections[i].phi, sections[i].r, bins) if len(sections[i].xy)
                     else np.full(bins, np.nan) for i in order])
    prof = fill_occlusion_gaps(prof, max_gap_bins) if max_gap_bins > 0 else prof
    # A bin missed at one level but seen both just above it (or at the top level) and somewhere below is
    # a view blocked by the fabric: cloth hanging above and below passes through this level too. It is
    # interpolated in z. (A fold swinging sideways and back could leave the same pattern; it is rare.)
    seen = np.isfinite(prof)
    deeper = np.flip(np.logical_or.accumulate(np.flip(seen, 0), 0), 0)  # seen at this level or below
    blocked = np.zeros_like(seen)
    for k in range(len(z)):
        above = seen[k - 1] if k > 0 else np.ones(bins, bool)
        below = deeper[k + 1] if k + 1 < len(z) else np.zeros(bins, bool)
        miss = ~seen[k] & above & below
        if not miss.any():
            continue
        for j in np.flatnonzero(miss):
            nxt = k + 1 + int(np.argmax(seen[k + 1:, j]))
            lo = k - 1 if k > 0 else nxt
            w = (z[k] - z[lo]) / (z[nxt] - z[lo]) if nxt != lo else 0.0
            prof[k, j] = prof[lo, j] + w * (prof[nxt, j] - prof[lo, j])
        seen[k] |= miss
        blocked[k] = miss
    # the lowest level reached per bin, counting only levels connected to the top: below a level that
    # misses the bin, the fabric has ended there (hem), or a fold swings sideways with depth; either
    # way the curtain from above is the outline
    lowest = np.full(bins, -1)
    for k in range(len(z)):
        lowest = np.where(seen[k] & (lowest == k - 1), k, lowest)
    last_r = np.full(bins, np.nan)
    slope = np.zeros(bins)  # dR/d(-z) at the lowest level a bin reaches
    curv = np.zeros(bins)  # d2R/dz2 there (quadratic through the three lowest levels)
    for k in range(len(z)):
        at = lowest == k
        last_r[at] = prof[k, at]
        if k > 0:
            slope[at] = (prof[k, at] - prof[k - 1, at]) / (z[k - 1] - z[k])
        if k > 1 and hem_extrapolation == "quadratic":
            h1, h2 = z[k - 1] - z[k], z[k - 2] - z[k - 1]
            s1 = slope[at]
            s2 = (prof[k - 1, at] - prof[k - 2, at]) / h2
            c = (s1 - s2) / (0.5 * (h1 + h2))
            ok = np.isfinite(c)
            curv[np.flatnonzero(at)[ok]] = c[ok]
            # the slope at z[k] itself, not mid-interval
            slope[np.flatnonzero(at)[ok]] = s1[ok] + 0.5 * h1 * c[ok]
    hem_r = last_r.copy()
    if hem_extrapolation == "measured":
        hem_r = last_r + hem_increments(lowest, prof, z, slope, DIP_DEPTH)
    elif hem_extrapolation:
        zh = hem_heights(lowest, z)
        zlast = np.where(lowest >= 0, z[np.maximum(lowest, 0)], np.nan)
        d = np.nan_to_num(np.where(lowest >= 0, zlast - zh, 0.0))
        sl = np.clip(np.nan_to_num(slope), 0, 3)
        # a flare that steepens towards the hem is real; one that would turn back inwards is not trusted
        step = sl * d + 0.5 * np.minimum(np.nan_to_num(curv), 0) * d * d
        hem_r = last_r + np.maximum(step, 0)
    r = np.full((len(sections), bins), np.nan)
    filled = np.zeros((len(sections), bins), bool)
    interpolated = np.zeros((len(sections), bins), bool)
    for k, i in enumerate(order):
        p = prof[k].copy()
        gap = ~seen[k] & (lowest >= 0) & (lowest < k)
        p[gap] = hem_r[gap]
        r[i] = p
        filled[i] = gap
        interpolated[i] = blocked[k]
    if return_interpolated:
        return phi, r, filled, interpolated
    return phi, r, filled


def resample_profiles(r, filled, factor: int):
    """Profiles (L, factor x n) on fine bins -> (L, n) coarse bins (``factor`` even): the value at each
    coarse bin centre, interpolated between the two fine bins either side of it (a bin maximum would
    bias the area upwards); a coarse bin is curtain-filled if any of its fine bins is. Returns
    (phi (n,), r (L, n), filled (L, n))."""
    n = r.shape[1] // factor
    a, b = factor // 2 - 1, factor // 2  # the fine bins that straddle the coarse centre
    ra, rb = r[:, a::factor][:, :n], r[:, b::factor][:, :n]
    with np.errstate(invalid="ignore"):
        out = np.where(np.isfinite(ra) & np.isfinite(rb), 0.5 * (ra + rb), np.where(np.isfinite(ra), ra, rb))
    fill = filled.reshape(filled.shape[0], n, factor).any(axis=2)
    return (np.arange(n) + 0.5) * 2 * np.pi / n, out, fill
