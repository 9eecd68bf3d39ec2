"""Eleventh round (docs/tryon.md, "Circular skirts, eleventh round"): a saved circular-skirt state read by depth
below the waist (pattern distance), to tell a yoke that cannot fold (locking: few folds, the strain on its bounds,
the skirt leaving the waist as a flaring cone) from a solve that pushes the skirt out. One JSON line: per depth
bin the triangles' tension / compression (median, p99, count beyond 2 %); per ring level the ring's plan-view
mean radius, its radius range and its fold count (nodes of its plan-view envelope, counted as the hem's are),
the ring's mean height, and the cone's slope between levels (mean radius gained per metre of drop).

``python benchmarks/tryon_round11_profile.py C SPACING 'GRADING_JSON' STATE.npz [--label L]`` (the state from
``tryon_skirt_mesh.py --save`` or ``tryon_solve9.py --save``).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from scanner_io.metrics import find_nodes
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.metrics import convex_hull_perimeter, hem_profile
from sim.tryon.model import principal_stretches

DEPTH_BINS = (0.0, 0.02, 0.05, 0.10, 0.15, 0.20, 0.30, 0.40, 0.51)  # m below the waist (pattern distance)
LEVELS = (0.02, 0.05, 0.10, 0.15, 0.20, 0.30, 0.40, 0.50)  # ring levels, m below the waist


def ring_at(garment, depth: float) -> np.ndarray:
    """The vertices of the mesh ring nearest ``depth`` below the waist, ordered by their placement's plan angle
    (the rings of the circular skirt's band share one tether value, to 0.1 mm)."""
    tether = np.round(garment.tether, 4)
    levels = np.unique(tether)
    level = levels[np.argmin(np.abs(levels - depth))]
    ring = np.flatnonzero(tether == level)
    angle = np.arctan2(garment.positions[ring, 1], garment.positions[ring, 0])
    return ring[np.argsort(angle)]


def depth_profile(garment, positions: np.ndarray) -> dict:
    """Strain by depth bin and the ring levels' radius, range, folds and height."""
    free = ~garment.pinned[garment.faces].all(axis=1)
    faces = garment.faces[free]
    sigma = principal_stretches(positions, faces, garment.corner_uv[free])
    tension, compression = (sigma[:, 0] - 1.0) * 100, (1.0 - sigma[:, 1]) * 100
    depth = garment.tether[faces].mean(axis=1)
    bins = {}
    for lo, hi in zip(DEPTH_BINS[:-1], DEPTH_BINS[1:]):
        sel = (depth >= lo) & (depth < hi)
        if not sel.any():
            continue
        bins[f"{lo * 100:.0f}-{hi * 100:.0f} cm"] = {
            "triangles": int(sel.sum()),
            "tension_median": float(np.median(tension[sel])), "tension_p99": float(np.percentile(tension[sel], 99)),
            "compression_median": float(np.median(compression[sel])),
            "compression_p99": float(np.percentile(compression[sel], 99)),
            "over_2": int((np.maximum(tension, compression)[sel] > 2.0).sum())}
    rings, previous = {}, None
    for d in LEVELS:
        ring = ring_at(garment, d)
        pts = positions[ring]
        profile = hem_profile(pts)
        level = {"depth_m": float(np.round(garment.tether[ring[0]], 4)), "vertices": int(len(ring)),
                 "mean_radius_mm": float(profile.mean() * 1e3),
                 "radius_range_mm": float((profile.max() - profile.min()) * 1e3),
                 "hull_circumference_mm": float(convex_hull_perimeter(pts[:, :2]) * 1e3),
                 "folds": len(find_nodes(profile)), "mean_height_mm": float(pts[:, 2].mean() * 1e3)}
        if previous is not None:  # the cone's slope: mean radius gained per metre of drop since the last level
            drop = previous["mean_height_mm"] - level["mean_height_mm"]
            level["slope_since_last"] = float((level["mean_radius_mm"] - previous["mean_radius_mm"]) / max(drop, 1e-6))
        rings[f"{d * 100:.0f} cm"] = previous = level
    return {"by_depth": bins, "rings": rings}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("bending_length", type=float)
    ap.add_argument("spacing", type=float)
    ap.add_argument("grading")
    ap.add_argument("state")
    ap.add_argument("--label", default="")
    args = ap.parse_args()
    grading = json.loads(args.grading) or None
    garment = make_garment("skirt", make_body(None), spacing=args.spacing, grading=grading)
    positions = np.load(args.state)["positions"]
    out = {"label": args.label, "state": args.state, "bending_length_mm": args.bending_length * 1e3,
           "spacing_m": args.spacing, "grading": grading or {}, **depth_profile(garment, positions)}
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
