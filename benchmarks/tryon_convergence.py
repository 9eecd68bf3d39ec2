"""Is the settled skirt a property of the fabric, or of the solver? Settle the circular skirt for two fabrics
(c = 8 and 35 mm) at a baseline (3 cm mesh, 1 ms step, 4 iterations) and with each setting changed alone:
the iterations doubled, the time step halved, the mesh refined (2 cm, and 2 cm at 8 iterations); report the
hem circumference, the hem's mean radius, the node count, the strains and the strain-bound residual.

``python benchmarks/tryon_convergence.py [--length 0.4] [--cases NAME,...] [--device cuda]
[--json benchmarks/results/tryon_convergence.json]``
(one JSON line per run on stdout as it finishes; ~5 min of CPU for all cases)."""

from __future__ import annotations

import argparse
import json
import os
import time

from sim.params import ClothParams
from sim.tryon import tryon as T
from sim.tryon.model import build_model

# name -> (spacing m, time step s or None for the model's, iterations)
CASES = {"base": (0.03, None, 4), "iterations x2": (0.03, None, 8), "dt / 2": (0.03, 5e-4, 4),
         "mesh 2 cm": (0.02, None, 4), "mesh 2 cm, iterations x2": (0.02, None, 8),
         # the mesh study (third round; ~4x and ~9x the 3 cm vertices: for the GPU, --device cuda)
         "mesh 1.5 cm": (0.015, None, 4), "mesh 1 cm": (0.01, None, 4),
         # fourth round: below the soft fabric's bending length (8 mm), where its folds can be resolved
         # (~16x and ~36x the 3 cm vertices; GPU only)
         "mesh 7.5 mm": (0.0075, None, 4), "mesh 5 mm": (0.005, None, 4)}
FABRICS = (0.008, 0.035)


def settle_case(c: float, spacing: float, dt: float | None, iterations: int, length: float,
                device: str = "cpu") -> dict:
    original = T.build_model
    if dt is not None:  # the model's step is otherwise min(1 ms, 0.9 x its bending limit)
        T.build_model = lambda garment, params, **kw: build_model(garment, params, dt=dt, **kw)
    try:
        c0 = time.process_time()
        r = T.run_tryon(ClothParams.from_bending_length(c), garment="skirt", spacing=spacing, length=length,
                        max_steps=int(round(12.0 / (dt or 1e-3))), iterations=iterations,  # 12 s simulated
                        device=device)
    finally:
        T.build_model = original
    m = r.metrics
    return {"bending_length_mm": c * 1e3, "spacing_m": spacing, "dt_s": r.result.dt, "iterations": iterations,
            "vertices": r.garment.n_vertices, "steps": r.result.steps, "converged": bool(r.result.converged),
            "final_speed_m_s": r.result.speed, "cpu_seconds": time.process_time() - c0,
            "hem_circumference_mm": m["hem_circumference_mm"], "hem_mean_radius_mm": m["hem_mean_radius_mm"],
            "hem_nodes": m["hem_nodes"], "strain_max_percent": m["strain_max_percent"],
            "strain_tension_max_percent": m["strain_tension_max_percent"],
            "strain_compression_max_percent": m["strain_compression_max_percent"],
            "strain_p99_percent": m["strain_p99_percent"],
            "strain_max_below_yoke_percent": m["strain_max_below_yoke_percent"],
            "strain_bound_residual_percent": r.result.bound_residual * 100,
            **{k: v for k, v in m.items() if k.startswith("strain_principal") or k.startswith("triangles")},
            "device": device, "settle_seconds": r.result.seconds,
            "penetration_max_mm": m["penetration_max_mm"], "load_average": os.getloadavg()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--length", type=float, default=0.40)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", default=None)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    runs = []
    for name in args.cases.split(","):
        spacing, dt, iterations = CASES[name]
        for c in FABRICS:
            row = {"case": name, **settle_case(c, spacing, dt, iterations, args.length, args.device)}
            print(json.dumps(row), flush=True)
            runs.append(row)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"length_m": args.length, "device": args.device, "runs": runs}, fh, indent=2)
            fh.write("\n")


if __name__ == "__main__":
    main()
