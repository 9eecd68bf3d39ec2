"""Settle one garment of the benchmark's case (2 cm, 0.5 m, default body, seed 0) with settle options and
print one JSON line (the options go on top of the garment's own settle, ``GARMENT_SETTLE``; the line's
``settle_options`` is all of them): steps, phases, CPU seconds, the principal-stretch metrics and where the triangles
beyond 2 % are, hem, penetration, load average (docs/tryon.md, "Settling, fifth round" and "Strain, fifth
round"; their results: benchmarks/results/tryon_round5_garments.jsonl).

``python benchmarks/tryon_garment.py GARMENT BENDING_LENGTH_M 'SETTLE_OPTIONS_JSON'``, e.g.
``python benchmarks/tryon_garment.py a-line 0.02 '{"rest_damping": 4.0, "bending_damping": 0.005}'``.
"""

from __future__ import annotations

import json
import os
import sys
import time

from sim.params import ClothParams
from sim.tryon.tryon import run_tryon


def main(argv: list[str]) -> None:
    garment, c, opts = argv[0], float(argv[1]), json.loads(argv[2] if len(argv) > 2 else "{}")
    c0 = time.process_time()
    r = run_tryon(ClothParams.from_bending_length(c), garment=garment, **opts)
    m = r.metrics
    print(json.dumps({
        "garment": garment, "bending_length_mm": c * 1e3, "options": opts, "settle_options": r.settle_options, "steps": r.result.steps,
        "converged": r.result.converged, "final_speed_mm_s": r.result.speed * 1e3,
        "rest_phase_step": r.result.rest_phase_step, "final_phase_step": r.result.final_phase_step,
        "settle_cpu_seconds": r.result.cpu_seconds, "cpu_seconds": time.process_time() - c0,
        **{k: v for k, v in m.items() if k.startswith(("strain_principal", "triangles"))},
        "hem_circumference_mm": m["hem_circumference_mm"], "hem_nodes": m["hem_nodes"],
        "penetration_max_mm": m["penetration_max_mm"], "vertices_inside_body": m["vertices_inside_body"],
        "strain_bound_residual_percent": r.result.bound_residual * 100,
        "where": m["strain_over_2_percent_where"], "load_average": os.getloadavg()}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
