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
    """Largest radius per angular bin (bins,), NaN where the bin holds no point (the shadow's view of a
    section, as :mod:`scanner_io.sections` defines it)."""
    out = np.full(bins, -np.inf)
    b = np.floor(np.mod(phi, TWO_PI) / TWO_PI * bins).astype(int) % bins
    np.maximum.at(out, b, r)
    return np.where(np.isfinite(out), out, np.nan)


def curtain_profiles(sections: list[MergedSection], bins: int = 720, hem_extrapolation: bool = True):
    """Outer profiles of the levels, with the gaps below the hem closed by the hem's curtain.

    Below the hem's highest point a level is an open arc: the fabric has ended above it at the other
    angles. The geometry core closes mesh sections the same way (``add_hem_curtain``: the hem dropped
    straight down), so a bin that a level does not reach takes the hem's radius there. The hem lies
    somewhere between the last level that reached the bin and this one; with ``hem_extrapolation`` it is
    taken half-way, continuing the flare dR/dz measured between the two levels above (clipped to
    0..3), which removes the bias of taking the last level's radius (it would lose ~2 DC points with
    6 mm between levels). Bins no level above reaches stay NaN.

    Returns (phi (bins,), r (L, bins), filled (L, bins) bool), rows in the order of ``sections``.
    """
    order = np.argsort([-s.z for s in sections])
    phi = (np.arange(bins) + 0.5) * TWO_PI / bins
    r = np.full((len(sections), bins), np.nan)
    filled = np.zeros((len(sections), bins), bool)
    last_r = np.full(bins, np.nan)  # the lowest measured radius so far, per bin
    last_z = np.full(bins, np.nan)
    slope = np.zeros(bins)  # dR/d(-z) at the lowest measurement
    hem = np.full(bins, np.nan)  # curtain radius, fixed once the bin has ended
    for i in order:
        s = sections[i]
        prof = outer_profile(s.phi, s.r, bins) if len(s.xy) else np.full(bins, np.nan)
        seen = np.isfinite(prof)
        ended = ~seen & np.isfinite(last_r)
        new_end = ended & ~np.isfinite(hem)
        if hem_extrapolation:
            hem[new_end] = last_r[new_end] + np.clip(slope[new_end], 0, 3) * 0.5 * (last_z[new_end] - s.z)
        else:
            hem[new_end] = last_r[new_end]
        prof[ended] = hem[ended]
        filled[i] = ended
        r[i] = prof
        with np.errstate(invalid="ignore", divide="ignore"):
            new_slope = (prof - last_r) / (last_z - s.z)
        upd = seen & np.isfinite(last_r)
        slope[upd] = new_slope[upd]
        last_r = np.where(seen, prof, last_r)
        last_z = np.where(seen, s.z, last_z)
        hem[seen] = np.nan  # a bin seen again (a fold rising back into view) is not ended
    return phi, r, filled
