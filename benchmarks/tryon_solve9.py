"""The ninth round's constraint-solve study (docs/tryon.md, "Strain, ninth round: the constraint solve"): one
garment of the benchmark's case (0.5 m, default body, seed 0, 2 cm unless ``--spacing``) settled with settle
options, one JSON line: steps, settled?, CPU seconds (``time.process_time``) and wall seconds, the extra
(residual-controlled) iterations, the principal-stretch metrics, triangles beyond 2 %, penetration, hem and
nodes, load average. Results: benchmarks/results/tryon_round9_*.jsonl.

    PYTHONPATH=. python benchmarks/tryon_solve9.py GARMENT BENDING_LENGTH_M ['SETTLE_OPTIONS_JSON']
        [--spacing M] [--grading 'JSON'] [--save FILE.npz] [--restart FILE.npz --steps N]

``--restart`` starts from a saved settled state (``--save``) and runs exactly ``--steps`` steps (no
convergence stop): the step's fixed point under load is reached within a few hundred steps (sixth round), so
this screens a solve's residual at a fraction of a full settle's CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.metrics import tryon_metrics
from sim.tryon.model import build_model
from sim.tryon.settle import settle


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("garment")
    ap.add_argument("bending_length", type=float)
    ap.add_argument("options", nargs="?", default="{}")
    ap.add_argument("--spacing", type=float, default=0.02)
    ap.add_argument("--grading", default=None)
    ap.add_argument("--save")
    ap.add_argument("--restart")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--label", default="")
    args = ap.parse_args()
    opts = json.loads(args.options)
    grading = json.loads(args.grading) if args.grading else None
    c0, w0 = time.process_time(), time.perf_counter()
    body = make_body(None)
    garment = make_garment(args.garment, body, spacing=args.spacing, grading=grading)
    model = build_model(garment, ClothParams.from_bending_length(args.bending_length))
    if args.restart:
        state = np.load(args.restart)
        opts_run = {"initial_positions": state["positions"], "initial_velocities": state["velocities"],
                    "max_steps": args.steps, "speed_tol": 0.0, "relax_passes": 0, **opts}
    else:
        opts_run = opts
    r = settle(model, garment, body, **opts_run)
    m = tryon_metrics(garment, model, body, r.positions)
    out = {"label": args.label, "garment": args.garment, "bending_length_mm": args.bending_length * 1e3,
           "spacing_m": args.spacing, "grading": grading, "options": opts, "restart": args.restart,
           "vertices": int(garment.n_vertices), "steps": r.steps, "converged": r.converged,
           "final_speed_mm_s": r.speed * 1e3, "extra_iterations": r.extra_iterations,
           "extra_iterations_per_step": r.extra_iterations / max(r.steps, 1),
           # kinetic damping (tenth round): the step it began at (-1: never) and how often it stopped the cloth
           "kinetic_step": r.kinetic_step, "kinetic_zeroings": r.kinetic_zeroings,
           "settle_cpu_seconds": r.cpu_seconds, "settle_wall_seconds": r.seconds,
           "cpu_seconds": time.process_time() - c0, "wall_seconds": time.perf_counter() - w0,
           **{k: v for k, v in m.items() if k.startswith(("strain_principal", "triangles"))},
           "strain_bound_residual_percent": r.bound_residual * 100,
           "hem_circumference_mm": m["hem_circumference_mm"], "hem_nodes": m["hem_nodes"],
           "penetration_max_mm": m["penetration_max_mm"], "vertices_inside_body": m["vertices_inside_body"],
           "where": m["strain_over_2_percent_where"],
           # the window speed (mm/s) and max |edge strain| (%) every 1000 steps: does it settle, creep or ring?
           "history": [(s, v * 1e3, e * 100) for s, v, e in r.history if s % 1000 == 0],
           "load_average": os.getloadavg()}
    if args.save:
        np.savez_compressed(args.save, positions=r.positions, velocities=r.velocities)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
