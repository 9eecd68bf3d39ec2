"""The coarse cases of ``tests/test_tryon_settle.py`` (3 cm, 0.3 m circular skirts of both fabrics; the 6 cm
dress; the 5 cm A-line) settled with given settle options, one JSON line each: does a settle that changes
the default (docs/tryon.md, "Settling, tenth round") keep what those tests assert (settled, the stiff hem
> 1.04 × the soft one, strain, nothing inside the body)? Results: benchmarks/results/tryon_round10_coarse.jsonl.

    PYTHONPATH=. python benchmarks/tryon_coarse10.py ['SETTLE_OPTIONS_JSON' | tenth]
"""

from __future__ import annotations

import json
import os
import sys
import time

from sim.params import ClothParams
from sim.tryon.settle import TENTH_ROUND_SOLVE
from sim.tryon.tryon import run_tryon

CASES = [("skirt", 0.008, dict(spacing=0.03, length=0.30, max_steps=8000)),
         ("skirt", 0.035, dict(spacing=0.03, length=0.30, max_steps=8000)),
         ("dress", 0.02, dict(spacing=0.06, length=0.40, max_steps=6000)),
         ("a-line", 0.02, dict(spacing=0.05, length=0.40, max_steps=8000))]


def main() -> None:
    arg = sys.argv[1] if len(sys.argv) > 1 else "{}"
    opts = dict(TENTH_ROUND_SOLVE) if arg == "tenth" else json.loads(arg)
    for garment, c, case in CASES:
        c0 = time.process_time()
        r = run_tryon(ClothParams.from_bending_length(c), garment=garment, **case, **opts)
        m = r.metrics
        print(json.dumps({"garment": garment, "bending_length_mm": c * 1e3, "case": case, "options": arg,
                          "steps": r.result.steps, "converged": r.result.converged,
                          "final_speed_mm_s": r.result.speed * 1e3, "cpu_seconds": time.process_time() - c0,
                          "strain_principal_max_percent": m["strain_principal_max_percent"],
                          "strain_principal_p99_percent": m["strain_principal_p99_percent"],
                          "hem_circumference_mm": m["hem_circumference_mm"], "hem_nodes": m["hem_nodes"],
                          "penetration_max_mm": m["penetration_max_mm"],
                          "vertices_inside_body": m["vertices_inside_body"], "load_average": os.getloadavg()}),
              flush=True)


if __name__ == "__main__":
    main()
