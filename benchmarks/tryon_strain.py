"""The third round's strain study (docs/tryon.md, "Strain, third round"): settle the circular skirt (3 cm,
0.4 m, c = 8 and 35 mm) with each strain-limiting variant and print one JSON line per run with the
principal-stretch metrics, the hem and the settle.

``python benchmarks/tryon_strain.py [--cases NAME,...] [--fabrics 0.008,0.035] [--device cpu]``
(~20 s of CPU per run on an idle core)."""

from __future__ import annotations

import argparse
import json
import os
import time

from sim.params import ClothParams
from sim.tryon.tryon import run_tryon

# name -> (run_tryon options, settle options)
CASES = {
    "edges": ({}, {"strain_limiting": "edges", "limits_last": False}),
    "triangles": ({}, {}),
    "triangles seed 1": ({"seed": 1}, {}),
    "triangles 8 iterations": ({}, {"iterations": 8, "limits_last": False}),
    "triangles + 4 passes": ({}, {"extra_limit_passes": 4}),
    "triangles compression 1 %": ({}, {"compression_limit": 0.01}),
    "triangles no self-contact": ({}, {"self_contact": False}),
    "triangles 0.3 m": ({"length": 0.3}, {}),
    "triangles 4 cm": ({"spacing": 0.04}, {}),
    "triangles 2 cm": ({"spacing": 0.02}, {}),
    "triangles 1.5 cm": ({"spacing": 0.015}, {}),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--fabrics", default="0.008,0.035")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    for name in args.cases.split(","):
        options, settle_options = CASES[name]
        for c in map(float, args.fabrics.split(",")):
            kw = {"spacing": 0.03, "length": 0.4, **options}
            c0 = time.process_time()
            r = run_tryon(ClothParams.from_bending_length(c), garment="skirt", device=args.device, **kw,
                          **settle_options)
            m = r.metrics
            print(json.dumps({"case": name, "bending_length_mm": c * 1e3, **kw, "steps": r.result.steps,
                              "converged": r.result.converged, "cpu_seconds": time.process_time() - c0,
                              "strain_bound_residual_percent": r.result.bound_residual * 100,
                              **{k: v for k, v in m.items() if k.startswith(("strain_principal", "triangles"))},
                              "hem_circumference_mm": m["hem_circumference_mm"], "hem_nodes": m["hem_nodes"],
                              "load_average": os.getloadavg()}), flush=True)


if __name__ == "__main__":
    main()
