"""What a try-on shows: how deep the garment goes into the body, how much it is stretched, and how the hem
hangs.

* ``penetration``: signed distance of every garment vertex to the body (Warp's mesh query, the same BVH the
  solver uses; tests cross-check it with trimesh's independent signed distance).
* ``strain_principal_*`` (the garment-strain measure of issue #9): per triangle, the principal stretches
  σ₁ ≥ σ₂ of the deformation gradient F = [x₁−x₀, x₂−x₀]·Dm⁻¹ against the flat pattern (singular values of
  the 3 × 2 F); tension is σ₁ − 1, compression 1 − σ₂, the strain of a triangle max(σ₁ − 1, 1 − σ₂);
  reported as max and 99th percentile over the triangles that have a free vertex, for all, tension and
  compression. It bounds every direction in the triangle, shear included.
* ``strain_over_2_percent_where``: the triangles beyond 2 % split by their larger part and located (pinned
  corner, touching the body, in the yoke, free folds), to see what holds the strain up (fourth round).
* ``edge_strain``: (l − l₀)/l₀ of every mesh edge against the flat pattern (the second round's measure;
  an edge's strain lies between σ₂ − 1 and σ₁ − 1 of its triangles, so it can miss shear).
* ``hem``: the hem's plan-view envelope about the body axis, R(φ) (the largest radius of the hem polyline
  in each of ``HEM_BINS`` angle bins, the way a drape's shadow is its envelope); its tape-measure
  circumference (the perimeter of the convex hull of the hem in plan view: what a tape laid around the
  hanging skirt at the hem reads); and its nodes, counted by ``scanner_io.metrics.find_nodes`` exactly as a
  Cusick drape's (prominence-filtered peaks of R(φ)).

Only numpy and warp are needed, except the node count (scipy, through scanner_io); without scipy it is None.
"""

from __future__ import annotations

import math

import numpy as np

from sim.tryon.body import Body
from sim.tryon.garment import Garment
from sim.tryon.model import TryonModel, principal_stretches
from sim.tryon.settle import edge_strain

HEM_BINS = 360
YOKE = 0.10  # m of pattern below the waist: where a flat skirt turns from the waist to hanging (see docs)


def signed_distance(points: np.ndarray, body: Body, device: str = "cpu", max_dist: float = 1.0) -> np.ndarray:
    """Signed distance (m) of each point to the body surface, negative inside (Warp mesh query)."""
    import warp as wp

    from sim.tryon import kernels as K
    from sim.tryon.settle import load_kernels

    load_kernels(device)
    mesh = wp.Mesh(points=wp.array(body.vertices.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(body.faces.astype(np.int32).ravel(), dtype=wp.int32, device=device))
    x = wp.array(points.astype(np.float32), dtype=wp.vec3, device=device)
    out = wp.zeros(len(points), dtype=float, device=device)
    wp.launch(K.signed_distance, dim=len(points), inputs=[mesh.id, x, float(max_dist), out], device=device)
    return out.numpy().astype(np.float64)


def convex_hull_perimeter(xy: np.ndarray) -> float:
    """Perimeter of the 2-D convex hull (Andrew's monotone chain)."""
    pts = np.unique(np.round(xy, 12), axis=0)
    if len(pts) < 3:
        return 0.0
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def turn(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(points):
        hull = []
        for p in points:
            while len(hull) >= 2 and turn(hull[-2], hull[-1], p) <= 0:
                hull.pop()
            hull.append(p)
        return hull

    hull = np.array(half(pts)[:-1] + half(pts[::-1])[:-1])
    return float(np.linalg.norm(np.diff(np.vstack([hull, hull[:1]]), axis=0), axis=1).sum())


def hem_profile(hem_points: np.ndarray, bins: int = HEM_BINS) -> np.ndarray:
    """R(φ) of the hem's plan-view envelope at φ_k = (k + ½)·2π/bins: the hem polyline (closed) is resampled
    every millimetre and each bin keeps its largest radius; empty bins are interpolated periodically."""
    closed = np.vstack([hem_points, hem_points[:1]])[:, :2]
    seg = np.diff(closed, axis=0)
    length = np.linalg.norm(seg, axis=1)
    pieces = [closed[k] + np.outer(np.arange(max(1, int(math.ceil(length[k] / 1e-3)))) /
                                   max(1, int(math.ceil(length[k] / 1e-3))), seg[k]) for k in range(len(seg))]
    pts = np.vstack(pieces)
    phi = np.mod(np.arctan2(pts[:, 1], pts[:, 0]), 2 * math.pi)
    r = np.hypot(pts[:, 0], pts[:, 1])
    k = np.minimum((phi / (2 * math.pi) * bins).astype(int), bins - 1)
    envelope = np.full(bins, -np.inf)
    np.maximum.at(envelope, k, r)
    filled = np.isfinite(envelope)
    if not filled.all():
        centres = (np.arange(bins) + 0.5) * 2 * math.pi / bins
        envelope = np.interp(centres, centres[filled], envelope[filled], period=2 * math.pi)
    return envelope


def triangle_strain_metrics(garment: Garment, positions: np.ndarray) -> dict:
    """Max and 99th percentile (%) over triangles of the principal-stretch strains (module docstring)."""
    free = ~garment.pinned[garment.faces].all(axis=1)  # a triangle of three pinned vertices is held
    sigma = principal_stretches(positions, garment.faces[free], garment.corner_uv[free])
    tension, compression = sigma[:, 0] - 1.0, 1.0 - sigma[:, 1]
    strain = np.maximum(tension, compression)
    out = {}
    for name, values in (("", strain), ("_tension", tension), ("_compression", compression)):
        out[f"strain_principal{name}_max_percent"] = float(values.max() * 100)
        out[f"strain_principal{name}_p99_percent"] = float(np.percentile(values, 99) * 100)
    out["triangles_over_2_percent"] = int((strain > 0.02).sum())
    out["triangles"] = int(len(strain))
    return out


TOUCH = 1.5e-3  # m: a triangle with a corner this close to the body touches it (contact offset 1 mm)


def strain_locations(garment: Garment, positions: np.ndarray, clearance: np.ndarray) -> dict:
    """Where the triangles beyond 2 % principal strain are, split by their larger part (tension σ₁ − 1 or
    compression 1 − σ₂): how many have a pinned corner (waistband or shoulder seam), touch the body (a corner
    within ``TOUCH``), lie in the yoke (mean pattern distance to the anchor below ``YOKE``), or none of these
    (free folds); and the max of each part with the place of the worst triangle."""
    free = ~garment.pinned[garment.faces].all(axis=1)
    faces = garment.faces[free]
    sigma = principal_stretches(positions, faces, garment.corner_uv[free])
    tension, compression = sigma[:, 0] - 1.0, 1.0 - sigma[:, 1]
    pinned = garment.pinned[faces].any(axis=1)
    touching = clearance[faces].min(axis=1) < TOUCH
    yoke = garment.tether[faces].mean(axis=1) < YOKE
    out = {}
    larger = {"tension": tension >= compression, "compression": compression > tension}  # each triangle once
    for name, part in (("tension", tension), ("compression", compression)):
        over = (part > 0.02) & larger[name]
        worst = int(np.argmax(part))
        out[name] = {"triangles": int(over.sum()), "pinned_corner": int((over & pinned).sum()),
                     "touching_body": int((over & touching).sum()), "in_yoke": int((over & yoke).sum()),
                     "free_folds": int((over & ~pinned & ~touching & ~yoke).sum()),
                     "max_percent": float(part[worst] * 100),
                     "worst_depth_m": float(garment.tether[faces[worst]].mean()),
                     "worst_clearance_mm": float(clearance[faces[worst]].min() * 1e3),
                     "worst_pinned_corner": bool(pinned[worst])}
    return out


def tryon_metrics(garment: Garment, model: TryonModel, body: Body, positions: np.ndarray,
                  device: str = "cpu") -> dict:
    """The numbers issue #9 asks for (SI in the computation; mm and % at the edge, as named)."""
    sd = signed_distance(positions, body, device)
    strain = edge_strain(positions, model.edges, model.rest_length)
    free = ~(garment.pinned[model.edges[:, 0]] & garment.pinned[model.edges[:, 1]])
    strain = strain[free]  # an edge between two pinned waistband vertices is held, not simulated
    touches_waist = garment.pinned[model.edges[free, 0]] | garment.pinned[model.edges[free, 1]]
    below_yoke = garment.tether[model.edges[free]].min(axis=1) > YOKE
    hem = positions[garment.hem]
    profile = hem_profile(hem)
    try:
        from scanner_io.metrics import find_nodes

        nodes = len(find_nodes(profile))
    except ImportError:  # a bare numpy+warp machine: no scipy
        nodes = None
    hem_loop = np.vstack([hem, hem[:1]])
    return {
        **triangle_strain_metrics(garment, positions),
        "strain_over_2_percent_where": strain_locations(garment, positions, sd),
        "penetration_max_mm": float(max(0.0, -sd.min()) * 1e3),
        "vertices_inside_body": int((sd < 0).sum()),
        "min_clearance_mm": float(sd.min() * 1e3),
        "strain_max_percent": float(np.abs(strain).max() * 100),
        "strain_tension_max_percent": float(strain.max() * 100),
        "strain_compression_max_percent": float(-strain.min() * 100),
        "strain_p99_percent": float(np.percentile(np.abs(strain), 99) * 100),
        "strain_max_away_from_waistband_percent": float(np.abs(strain[~touches_waist]).max() * 100),
        "strain_max_below_yoke_percent": float(np.abs(strain[below_yoke]).max() * 100),
        "yoke_m": YOKE,
        "hem_circumference_mm": convex_hull_perimeter(hem[:, :2]) * 1e3,
        "hem_mean_radius_mm": float(profile.mean() * 1e3),
        "hem_radius_range_mm": float((profile.max() - profile.min()) * 1e3),
        "hem_nodes": nodes,
        "hem_length_3d_mm": float(np.linalg.norm(np.diff(hem_loop, axis=0), axis=1).sum() * 1e3),
        "hem_height_mm": [float(hem[:, 2].min() * 1e3), float(hem[:, 2].max() * 1e3)],
    }
