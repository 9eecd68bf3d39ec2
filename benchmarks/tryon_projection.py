"""Sixth round (docs/tryon.md, "Strain, sixth round"): which constraint holds the triangles beyond 2 % up?

From a garment's settled state (the benchmark's case: 2 cm, 0.5 m, default body, seed 0, default settle,
or the settle options given), run pure constraint projections -- no gravity, no bending, no velocity, no
friction -- for up to ``--passes`` passes and record, after 1, 4, 16, ... passes, the principal-stretch
max and p99 (the metric of ``sim.tryon.metrics``, over triangles with a free corner), the triangles beyond
2 %, the depth inside the body and how far the garment has moved. If the strain bounds and the body
contact are compatible near the settled shape, iterating them converges to a state under the bounds
(max ≤ 1.9 %); if it does not, the >2 % triangles are a conflict between them, not a lack of
iterations. Variants (``--variants``, comma-separated):

* ``limit``: the Gauss–Seidel triangle limiter alone (``kernels.limit_triangles``, colour by colour; pins
  kept, the body ignored);
* ``limit+freeze``: the same with every vertex touching the body (within 1.5 mm) held fixed as well (the
  contact frozen instead of projected);
* ``limit+contact``: limiter, long-range attachments, frictionless body projection (``collide_body``), in
  the solver's order;
* ``aware+contact``: the contact-aware limiter (``kernels.limit_triangles_contact``: a body-contact corner
  weighs ``--normal-stiffness`` × its mass more along the body normal in the triangle's translation;
  ``aware+drop+contact`` also drops what is left of a contact corner's inward move);
* ``jacobi+contact``: the Jacobi limiter (``kernels.limit_triangles_jacobi`` + ``apply_average``, over-relaxed
  by ``--omega``), attachments, body projection.

Also printed: the >2 % triangles by number of pinned corners and of corners touching the body.

``python benchmarks/tryon_projection.py GARMENT BENDING_LENGTH_M [--state FILE.npz] [--save-state FILE.npz]
[--passes 4096] [--variants ...] [--settle-options JSON]`` prints one JSON line per variant.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from sim.params import ClothParams
from sim.tryon import kernels as K
from sim.tryon.metrics import TOUCH, signed_distance
from sim.tryon.model import principal_stretches
from sim.tryon.settle import COMPRESSION_LIMIT, CONTACT_OFFSET, STRAIN_LIMIT, load_kernels
from sim.tryon.tryon import run_tryon

CHECKPOINTS = (1, 4, 16, 64, 256, 1024, 4096, 16384)


def restart_from(x0: np.ndarray, r, args) -> list:
    """Settle from ``x0`` at rest for ``args.restart_steps`` steps (the same model, garment and body);
    the principal-stretch metrics at 100, 500, 1500, ... steps and how far the garment moved from x0."""
    from sim.tryon.metrics import tryon_metrics
    from sim.tryon.settle import settle

    out = []

    def record(steps, positions, speed):
        if steps in (100, 500, 1500, 4000) or steps == args.restart_steps:
            m = tryon_metrics(r.garment, r.model, r.body, positions)
            out.append({"steps": steps, "window_speed_mm_s": speed * 1e3,
                        **{k: m[k] for k in ("strain_principal_max_percent", "strain_principal_p99_percent",
                                             "strain_principal_tension_max_percent",
                                             "strain_principal_compression_max_percent",
                                             "triangles_over_2_percent", "penetration_max_mm")},
                        "max_move_mm": float(np.linalg.norm(positions - x0, axis=1).max() * 1e3)})

    settle(r.model, r.garment, r.body, max_steps=args.restart_steps, speed_tol=0.0, relax_passes=0,
           initial_positions=x0, initial_velocities=np.zeros_like(x0), on_check=record,
           **json.loads(args.restart_options))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("garment")
    ap.add_argument("bending_length", type=float)
    ap.add_argument("--state", help="a saved settled state (npz with positions) instead of settling")
    ap.add_argument("--save-state", help="save the settled state here (npz: positions, velocities)")
    ap.add_argument("--settle-options", default="{}", help="JSON of settle options for the settle")
    ap.add_argument("--passes", type=int, default=4096)
    ap.add_argument("--limit-passes", type=int, default=16384, help="passes of the variant 'limit' (cheap)")
    ap.add_argument("--variants", default="limit,limit+freeze,limit+contact,jacobi+contact,aware+contact")
    ap.add_argument("--omega", type=float, default=1.5, help="over-relaxation of the Jacobi limiter")
    ap.add_argument("--save-projected", help="save each variant's final positions as PREFIX_VARIANT.npy")
    ap.add_argument("--restart-steps", type=int, default=0,
                    help="then restart the settle from each variant's projected state (zero velocity) for this many "
                         "steps and report the metrics at 100, 500, ... steps (does the projected state hold?)")
    ap.add_argument("--restart-options", default="{}", help="JSON of settle options for the restart")
    ap.add_argument("--compression-limit", type=float, default=COMPRESSION_LIMIT,
                    help="the limiter's compression bound in the projections (the settle's: 0.019)")
    ap.add_argument("--normal-stiffness", type=float, default=1e4, help="the contact-aware limiter's weight")
    args = ap.parse_args()
    import warp as wp

    device = "cpu"
    load_kernels(device)
    params = ClothParams.from_bending_length(args.bending_length)
    c0 = time.process_time()
    # the settle builds the body, garment and model; with --state, 0 steps (only the placement is used)
    r = run_tryon(params, garment=args.garment, max_steps=0 if args.state else 12000,
                  **json.loads(args.settle_options))
    settle_cpu = time.process_time() - c0
    g, model, body = r.garment, r.model, r.body
    x0 = np.load(args.state)["positions"] if args.state else r.positions
    if args.save_state:
        np.savez(args.save_state, positions=r.positions, velocities=r.result.velocities)
    free = ~g.pinned[g.faces].all(axis=1)
    faces = g.faces[free]

    def strain(x):
        s = principal_stretches(x, faces, g.corner_uv[free])
        return np.maximum(s[:, 0] - 1.0, 1.0 - s[:, 1])

    s0, sd0 = strain(x0), signed_distance(x0, body)
    over = s0 > 0.02
    head = {"garment": args.garment, "bending_length_mm": args.bending_length * 1e3, "state": args.state,
            "settle_cpu_seconds": settle_cpu, "max_percent": float(s0.max() * 100),
            "over_2_percent": int(over.sum()),
            "over_by_pinned_corners": np.bincount(g.pinned[faces[over]].sum(axis=1), minlength=4).tolist(),
            "over_by_touching_corners": np.bincount((sd0[faces[over]] < TOUCH).sum(axis=1), minlength=4).tolist()}
    vec = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=wp.vec3, device=device)  # noqa: E731
    flt = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=float, device=device)  # noqa: E731
    n = g.n_vertices
    tris = wp.array(model.triangles, dtype=wp.int32, device=device)
    rest = wp.array(model.tri_rest.astype(np.float32), dtype=wp.mat22, device=device)
    rest_inv = wp.array(model.tri_rest_inv.astype(np.float32), dtype=wp.mat22, device=device)
    mesh = wp.Mesh(points=vec(body.vertices),
                   indices=wp.array(body.faces.astype(np.int32).ravel(), dtype=wp.int32, device=device))
    anchor, max_tether = vec(g.anchor), flt(g.tether * (1.0 + STRAIN_LIMIT))
    starts = model.tri_colour_start
    for variant in args.variants.split(","):
        inv_mass = flt(np.where(sd0 < TOUCH, 0.0, model.inv_mass) if "freeze" in variant else model.inv_mass)
        x, x_prev = vec(x0), vec(x0)
        normal = wp.zeros(n, dtype=wp.vec3, device=device)
        dx, count = wp.zeros(n, dtype=wp.vec3, device=device), wp.zeros(n, dtype=float, device=device)
        contact = "contact" in variant

        def project_body():
            if "aware" in variant:  # the projection also records each contact's normal for the limiter
                wp.launch(K.collide_body_normals, dim=n, device=device,
                          inputs=[mesh.id, x, x_prev, inv_mass, CONTACT_OFFSET, 0.0, 0.02, 0.5e-3, normal])
            else:
                wp.launch(K.collide_body, dim=n, device=device,
                          inputs=[mesh.id, x, x_prev, inv_mass, CONTACT_OFFSET, 0.0, 0.02])

        if "aware" in variant:
            project_body()
        rows = []
        c1 = time.process_time()
        passes = args.limit_passes if variant == "limit" else args.passes
        for p in range(1, passes + 1):
            if variant.startswith("jacobi"):
                wp.launch(K.limit_triangles_jacobi, dim=len(model.triangles), device=device,
                          inputs=[x, inv_mass, tris, rest, rest_inv, STRAIN_LIMIT, args.compression_limit, dx, count])
                wp.launch(K.apply_average, dim=n, inputs=[x, dx, count, float(args.omega)], device=device)
            else:
                for c in range(model.n_triangle_colours):
                    common = [x, inv_mass, tris, rest, rest_inv, STRAIN_LIMIT, args.compression_limit, int(starts[c])]
                    if "aware" in variant:
                        wp.launch(K.limit_triangles_contact, dim=int(starts[c + 1] - starts[c]), device=device,
                                  inputs=common + [normal, float(args.normal_stiffness), int("drop" in variant)])
                    else:
                        wp.launch(K.limit_triangles, dim=int(starts[c + 1] - starts[c]), device=device,
                                  inputs=common + [1.0, 1.0])
            if contact:
                wp.launch(K.tether, dim=n, inputs=[x, inv_mass, anchor, max_tether], device=device)
                project_body()
            if p in CHECKPOINTS or p == passes:
                xs = x.numpy().astype(np.float64)
                s = strain(xs)
                bad = s > 0.02
                rows.append({"passes": p, "max_percent": round(float(s.max() * 100), 3),
                             "over_2_with_pinned_corner": int((bad & g.pinned[faces].any(axis=1)).sum()),
                             "over_2_depth_cm": [round(float(q), 1) for q in
                                                 np.percentile(g.tether[faces[bad]].mean(axis=1) * 100, [0, 50, 100])]
                             if bad.any() else None,
                             "p99_percent": round(float(np.percentile(s, 99) * 100), 3),
                             "over_2_percent": int((s > 0.02).sum()),
                             "penetration_mm": round(float(max(0.0, -signed_distance(xs, body).min()) * 1e3), 3),
                             "max_move_mm": round(float(np.linalg.norm(xs - x0, axis=1).max() * 1e3), 2)})
        restart = []
        if args.restart_steps:
            restart = restart_from(x.numpy().astype(np.float64), r, args)
        if args.save_projected:
            np.save(f"{args.save_projected}_{variant}.npy", x.numpy().astype(np.float64))
        print(json.dumps({**head, "variant": variant, "compression_limit": args.compression_limit, "omega": args.omega if variant.startswith("jacobi") else None,
                          "rows": rows, "restart_options": json.loads(args.restart_options) if restart else None,
                          "restart": restart, "cpu_seconds": time.process_time() - c1, "load_average": os.getloadavg()}),
              flush=True)


if __name__ == "__main__":
    main()
