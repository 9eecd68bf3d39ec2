"""The circular skirt of the benchmark's case (0.5 m, default body, seed 0) at a chosen mesh: uniform at
a spacing, or graded (finer in the yoke), settled with the default settle (or settle options); one JSON
line: mesh size, steps, settled?, CPU seconds, the principal-stretch metrics, where the triangles beyond
2 % are by depth below the waist (pattern distance) and by their larger part, hem and penetration
(docs/tryon.md, "Circular skirts' strain, eighth round"; results: benchmarks/results/tryon_round8_*.jsonl).

``python benchmarks/tryon_skirt_mesh.py BENDING_LENGTH_M SPACING_M ['GRADING_JSON' ['SETTLE_OPTIONS_JSON']]``,
e.g. ``python benchmarks/tryon_skirt_mesh.py 0.035 0.015`` (uniform 1.5 cm) or
``python benchmarks/tryon_skirt_mesh.py 0.008 0.02 '{"waist_ratio": 0.5, "refine_depth": 0.15}'``.
``--save FILE.npz`` keeps the settled positions (for later analysis); ``--initial FILE.npz`` starts the settle
from such a state (its velocities too, no relaxation passes: a second stage, as ``settle(..., polish=)``
runs it); ``--clamp-depth D`` (a diagnostic)
also holds the skirt flat within D of the waist; ``--dt S`` sets the time step (give ``max_steps`` in the
settle options for the same simulated time).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from sim.params import ClothParams
from sim.tryon.metrics import TOUCH, signed_distance
from sim.tryon.model import principal_stretches
from sim.tryon.tryon import run_tryon

DEPTH_BINS = (0.0, 0.02, 0.05, 0.10, 0.15, 0.20, 0.30, 1.0)  # m below the waist (pattern distance)


def over_2_by_depth(r) -> dict:
    """Triangles beyond 2 % by the pattern depth of their centroid below the waist, each counted once by
    its larger part, with how many touch the body."""
    g = r.garment
    free = ~g.pinned[g.faces].all(axis=1)
    faces = g.faces[free]
    sigma = principal_stretches(r.positions, faces, g.corner_uv[free])
    tension, compression = sigma[:, 0] - 1.0, 1.0 - sigma[:, 1]
    strain = np.maximum(tension, compression)
    depth = g.tether[faces].mean(axis=1)
    touching = signed_distance(r.positions, r.body)[faces].min(axis=1) < TOUCH
    over = strain > 0.02
    bins = {}
    for lo, hi in zip(DEPTH_BINS[:-1], DEPTH_BINS[1:]):
        sel = over & (depth >= lo) & (depth < hi)
        bins[f"{lo * 100:.0f}-{hi * 100:.0f} cm"] = {
            "tension": int((sel & (tension >= compression)).sum()),
            "compression": int((sel & (compression > tension)).sum()),
            "touching": int((sel & touching).sum())}
    yoke = depth < 0.10
    return {"by_depth": bins,
            "deepest_over_2_cm": float(depth[over].max() * 100) if over.any() else None,
            "yoke_max_percent": float(strain[yoke].max() * 100),
            "below_yoke_max_percent": float(strain[~yoke].max() * 100),
            "p99_yoke_percent": float(np.percentile(strain[yoke], 99) * 100)}


def custom_tryon(params, spacing, grading, clamp_depth, dt, opts):
    """``run_tryon`` with, as diagnostics, the skirt held flat within ``clamp_depth`` of the waist (it
    removes the waist's demand that a band leaving a pinned planar curve of its own geodesic curvature be
    horizontal there, and shows what the yoke's strain is without it) and/or the time step ``dt`` (s)
    instead of the model's."""
    from sim.tryon.body import make_body
    from sim.tryon.garment import make_garment
    from sim.tryon.metrics import tryon_metrics
    from sim.tryon.model import build_model
    from sim.tryon.settle import settle
    from sim.tryon.tryon import TryonResult

    body = make_body(None)
    garment = make_garment("skirt", body, spacing=spacing, grading=grading)
    if clamp_depth > 0:
        garment.pinned |= garment.tether <= clamp_depth + 1e-9
    model = build_model(garment, params, dt=dt or None)
    result = settle(model, garment, body, **opts)
    metrics = tryon_metrics(garment, model, body, result.positions)
    return TryonResult(body=body, garment=garment, model=model, result=result, metrics=metrics, seconds=0.0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("bending_length", type=float)
    ap.add_argument("spacing", type=float)
    ap.add_argument("grading", nargs="?", default="{}")
    ap.add_argument("options", nargs="?", default="{}")
    ap.add_argument("--save")
    ap.add_argument("--initial", help="start from this saved state (positions and velocities)")
    ap.add_argument("--dt", type=float, default=0.0, help="diagnostic: time step (s) instead of the model's")
    ap.add_argument("--clamp-depth", type=float, default=0.0,
                    help="diagnostic: also pin every vertex within this pattern depth (m) of the waist where it "
                         "was laid, flat and horizontal (a Cusick pedestal ring instead of a pinned waist line)")
    args = ap.parse_args()
    grading, opts = json.loads(args.grading), json.loads(args.options)
    run_opts = dict(opts)
    if args.initial:
        state = np.load(args.initial)
        run_opts.update(initial_positions=state["positions"], initial_velocities=state["velocities"], relax_passes=0)
    c0, w0 = time.process_time(), time.perf_counter()
    params = ClothParams.from_bending_length(args.bending_length)
    if args.clamp_depth > 0 or args.dt:
        r = custom_tryon(params, args.spacing, grading or None, args.clamp_depth, args.dt, run_opts)
    else:
        r = run_tryon(params, garment="skirt", spacing=args.spacing, grading=grading or None, **run_opts)
    m = r.metrics
    edges = np.linalg.norm(r.garment.corner_uv[:, [1, 2, 0]] - r.garment.corner_uv, axis=2)
    out = {
        "bending_length_mm": args.bending_length * 1e3, "spacing_m": args.spacing, "grading": grading,
        "options": opts, "initial": args.initial, "vertices": int(r.garment.n_vertices), "faces": int(len(r.garment.faces)),
        "pattern_edge_mm": [float(edges.min() * 1e3), float(np.median(edges) * 1e3), float(edges.max() * 1e3)],
        "dt_ms": r.result.dt * 1e3, "steps": r.result.steps, "converged": r.result.converged,
        "final_speed_mm_s": r.result.speed * 1e3, "settle_cpu_seconds": r.result.cpu_seconds,
        "cpu_seconds": time.process_time() - c0, "wall_seconds": time.perf_counter() - w0,
        **{k: v for k, v in m.items() if k.startswith(("strain_principal", "triangles"))},
        "strain_bound_residual_percent": r.result.bound_residual * 100,
        "hem_circumference_mm": m["hem_circumference_mm"], "hem_mean_radius_mm": m["hem_mean_radius_mm"],
        "hem_nodes": m["hem_nodes"], "penetration_max_mm": m["penetration_max_mm"],
        "vertices_inside_body": m["vertices_inside_body"],
        "where": m["strain_over_2_percent_where"], **over_2_by_depth(r), "load_average": os.getloadavg()}
    if args.save:
        np.savez_compressed(args.save, positions=r.positions, velocities=r.result.velocities)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
