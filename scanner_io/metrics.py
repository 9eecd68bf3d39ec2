"""Drape measures: drape coefficient, nodes, drape height, drape distance ratio, area check.

Public API::

    from scanner_io.metrics import (drape_coefficient, shadow_area_mesh, polar_area, find_nodes, Node,
                                    drape_distance_ratio, drape_height)

Definitions (DESIGN §3; details in docs/geometry.md):

- DC = (A_shadow - A_pedestal) / (A_sample - A_pedestal); the shadow is the vertical projection of the
  whole drape. From a mesh: the area of the union of all its triangles projected to z = 0
  (:func:`shadow_area_mesh`: exact polygon union with shapely, or a fast rasterisation with a
  half-resolution extrapolation that removes the edge bias). From sections: the polar area of the
  envelope of all levels (:func:`polar_area`).
- Nodes: prominence-filtered peaks of the periodic signal R(phi) (:func:`find_nodes`), not the dominant
  harmonic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner_io.errors import InputError

TWO_PI = 2 * np.pi
# A peak is a node if it rises above the troughs on both sides by at least this fraction of the
# peak-to-peak range of R(phi), and by at least NODE_MIN_PROMINENCE_M (so a nearly circular drape,
# whose range is all noise, has no nodes).
NODE_REL_PROMINENCE = 0.1
NODE_MIN_PROMINENCE_M = 0.002


def drape_coefficient(shadow_area_m2: float, sample_diameter_m: float = 0.30,
                      pedestal_diameter_m: float = 0.18) -> float:
    """DC in percent (Cusick / ISO 9073-9)."""
    a_s = np.pi * (0.5 * sample_diameter_m) ** 2
    a_p = np.pi * (0.5 * pedestal_diameter_m) ** 2
    return float(100.0 * (shadow_area_m2 - a_p) / (a_s - a_p))


def shadow_area_mesh(mesh, method: str = "raster", pixel_m: float = 1e-4,
                     pedestal_radius_m: float | None = None) -> float:
    """Area (m^2) of the vertical projection of ``mesh`` (all faces, projected to z = 0, unioned).

    ``method="exact"``: shapely union of the projected triangles (~0.1-0.6 s per capture).
    ``method="raster"``: every projected triangle filled into grids of ``pixel_m`` and 2 x ``pixel_m``
    pixels, extrapolated to zero pixel size (a fill's edge bias is proportional to the pixel size); within
    0.02 DC points of the exact union on the real captures (benchmarks/results/cusick_measure.md).
    Triangles are filled one by one: a single multi-polygon fill uses the even-odd rule and would leave
    the overlap of a fold that covers another part of the drape empty.

    ``pedestal_radius_m``: the pedestal top is shadowed whatever the mesh does there (it is under the
    sample), so the disc of 0.98 x that radius is added (on meshes that cover the pedestal top this changes
    nothing).

    Speed: a sheet whose boundary winds once around the axis covers, in projection, every point closer to
    the axis than its boundary comes (the projected boundary winds once around such a point, so the map
    from the sheet has degree 1 there). That disc is filled as one polygon and the triangles inside it are
    skipped: most of a drape's triangles, the exact area unchanged.
    """
    vertices, faces = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces)
    tri = vertices[faces][:, :, :2]
    # vertical triangles (a hem curtain) cover no area; a fill would still paint their edge pixels
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    tri = tri[np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) > 1e-14]
    disc = None
    inner = _covered_radius(vertices, faces)
    if pedestal_radius_m is not None:
        inner = max(inner, 0.98 * float(pedestal_radius_m))
    if inner > 0:
        # an inscribed 720-gon lies inside the covered disc; the triangles inside it add nothing
        n = 720
        inside = np.all(tri[:, :, 0] ** 2 + tri[:, :, 1] ** 2 < (inner * np.cos(np.pi / n)) ** 2, axis=1)
        tri = tri[~inside]
        ang = np.arange(n) * 2 * np.pi / n
        disc = np.column_stack([inner * np.cos(ang), inner * np.sin(ang)])
    if method == "exact":
        import shapely
        from shapely.ops import unary_union
        polys = shapely.polygons(tri)
        polys = list(polys[shapely.area(polys) > 0])
        if disc is not None:
            polys.append(shapely.Polygon(disc))
        return float(unary_union(polys).area)
    if method != "raster":
        raise InputError(f"unknown shadow method '{method}' (use 'raster' or 'exact')")
    fine = _raster_area(tri, pixel_m, disc)
    coarse = _raster_area(tri, 2 * pixel_m, disc)
    return float(2 * fine - coarse)


def _covered_radius(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Radius of the disc about the axis that the projection of the sheet surely covers: the closest
    approach of its boundary to the axis, if the oriented boundary winds exactly once around the axis
    (else 0: no shortcut)."""
    from scanner_io.sections import edge_table

    table = edge_table(faces, len(vertices))
    on_boundary = table.counts[table.face_edges] == 1  # (F, 3): sides (0,1), (1,2), (2,0)
    if not on_boundary.any():
        return 0.0
    f_idx, side = np.nonzero(on_boundary)
    a = faces[f_idx, side]
    b = faces[f_idx, (side + 1) % 3]
    pa, pb = vertices[a, :2], vertices[b, :2]
    turn = np.arctan2(pa[:, 0] * pb[:, 1] - pa[:, 1] * pb[:, 0], (pa * pb).sum(axis=1)).sum() / (2 * np.pi)
    if abs(abs(turn) - 1.0) > 1e-6:
        return 0.0
    d = pb - pa
    t = np.clip(-(pa * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-30), 0.0, 1.0)
    closest = pa + t[:, None] * d
    return float(np.sqrt((closest ** 2).sum(axis=1).min()))


def _raster_area(tri: np.ndarray, pixel: float, disc: np.ndarray | None = None) -> float:
    import cv2

    everything = tri.reshape(-1, 2) if disc is None else np.vstack([tri.reshape(-1, 2), disc])
    lo = everything.min(axis=0) - 2 * pixel
    hi = everything.max(axis=0) + 2 * pixel
    shape = np.ceil((hi - lo) / pixel).astype(int) + 1
    if shape.prod() > 60_000_000:
        raise InputError(f"mesh projection too large to rasterise ({hi - lo} m); is it in metres?")
    shift = 8  # sub-pixel vertex positions (1/256 pixel)
    scale = float(1 << shift) / pixel
    img = np.zeros((shape[1], shape[0]), dtype=np.uint8)
    if disc is not None:
        cv2.fillConvexPoly(img, np.round((disc - lo) * scale).astype(np.int32), 1, lineType=cv2.LINE_8, shift=shift)
    for t in np.round((tri - lo) * scale).astype(np.int32):
        cv2.fillConvexPoly(img, t, 1, lineType=cv2.LINE_8, shift=shift)
    return float(np.count_nonzero(img)) * pixel * pixel


def polar_area(r: np.ndarray) -> float:
    """Area enclosed by a polar curve sampled at evenly spaced angles: 1/2 sum r^2 dphi."""
    r = np.asarray(r, dtype=float)
    return float(0.5 * np.sum(r ** 2) * TWO_PI / len(r))


@dataclass
class Node:
    """One node (fold) of a drape profile: peak angle and radius, amplitude, wavelength, severity.

    ``amplitude_m`` = (R_peak - mean of the two neighbouring troughs) / 2; ``wavelength_m`` = trough-to-trough
    angle x mean radius (arc length at the mean radius); ``severity`` = 2 amplitude / wavelength (fold
    depth over fold width, dimensionless).
    """

    phi: float
    r_peak_m: float
    amplitude_m: float
    wavelength_m: float
    severity: float

    def to_dict(self) -> dict:
        return {"phi_deg": float(np.degrees(self.phi)), "r_peak_mm": 1000 * self.r_peak_m,
                "amplitude_mm": 1000 * self.amplitude_m, "wavelength_mm": 1000 * self.wavelength_m,
                "severity": self.severity}


def find_nodes(r: np.ndarray, rel_prominence: float = NODE_REL_PROMINENCE,
               min_prominence_m: float = NODE_MIN_PROMINENCE_M) -> list[Node]:
    """Nodes of a closed profile ``r`` sampled at evenly spaced angles phi_k = (k + 1/2) 2 pi / len(r).

    Peaks of the periodic signal (the signal is tiled three times so that peaks near 0 / 2 pi and their
    prominences are seen whole), kept if their prominence reaches ``max(rel_prominence x (max - min),
    min_prominence_m)``.
    """
    from scipy.signal import find_peaks

    r = np.asarray(r, dtype=float)
    n = len(r)
    if n < 8 or not np.all(np.isfinite(r)):
        raise InputError("a node count needs a complete profile of finite radii")
    threshold = max(rel_prominence * float(r.max() - r.min()), min_prominence_m)
    tiled = np.concatenate([r, r, r])
    peaks, _ = find_peaks(tiled, prominence=threshold)
    peaks = peaks[(peaks >= n) & (peaks < 2 * n)]
    troughs, _ = find_peaks(-tiled)
    step = TWO_PI / n
    mean_r = float(r.mean())
    nodes = []
    for p in peaks:
        left = troughs[troughs < p]
        right = troughs[troughs > p]
        lt = left[-1] if len(left) else p - n // 2
        rt = right[0] if len(right) else p + n // 2
        # the deepest trough between this peak and its node neighbours, not a noise dip on its flank
        lt = _deepest_between(tiled, _prev_peak(peaks, p, n), p, lt)
        rt = _deepest_between(tiled, p, _next_peak(peaks, p, n), rt)
        amp = 0.5 * (tiled[p] - 0.5 * (tiled[lt] + tiled[rt]))
        wl = (rt - lt) * step * mean_r
        nodes.append(Node(phi=float(((p - n) + 0.5) * step), r_peak_m=float(tiled[p]), amplitude_m=float(amp),
                          wavelength_m=float(wl), severity=float(2 * amp / wl) if wl > 0 else 0.0))
    return nodes


def _prev_peak(peaks, p, n):
    before = peaks[peaks < p]
    return before[-1] if len(before) else (peaks[-1] - n if len(peaks) else p - n)


def _next_peak(peaks, p, n):
    after = peaks[peaks > p]
    return after[0] if len(after) else (peaks[0] + n if len(peaks) else p + n)


def _deepest_between(tiled, a, b, fallback):
    if b - a < 2:
        return fallback
    return int(a + np.argmin(tiled[a:b + 1]))


def drape_distance_ratio(mean_radius_m: float, sample_radius_m: float, pedestal_radius_m: float) -> float:
    """Drape distance ratio in percent: (R_sample - R_mean) / (R_sample - R_pedestal) x 100, R_mean the mean
    radius of the shadow outline (0 % = flat, 100 % = hanging straight down)."""
    return float(100.0 * (sample_radius_m - mean_radius_m) / (sample_radius_m - pedestal_radius_m))


def drape_height(z: np.ndarray) -> float:
    """Drape height (m): how far the lowest point hangs below the pedestal top."""
    return float(-np.min(z))
