"""The drafted A-line of the benchmark's case (2 cm, 0.5 m, default body, seed 0) settled at a given time step, one JSON
line (docs/tryon.md, "Circular skirts' strain, eighth round", the A-line paragraph; results
benchmarks/results/tryon_round8_aline_dt.jsonl):

    PYTHONPATH=. python benchmarks/tryon_aline_dt.py BENDING_LENGTH_M DT_S MAX_STEPS   # DT_S 0: the model's dt
"""

import json, os, sys, time
import numpy as np
from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.metrics import tryon_metrics
from sim.tryon.model import build_model
from sim.tryon.settle import settle

c, dt, max_steps = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
c0 = time.process_time()
body = make_body(None)
g = make_garment("a-line", body, spacing=0.02)
model = build_model(g, ClothParams.from_bending_length(c), dt=dt or None)
r = settle(model, g, body, max_steps=max_steps)
m = tryon_metrics(g, model, body, r.positions)
print(json.dumps({"garment": "a-line", "bending_length_mm": c * 1e3, "dt_ms": r.dt * 1e3, "max_steps": max_steps,
                  "steps": r.steps, "converged": r.converged, "final_speed_mm_s": r.speed * 1e3,
                  "cpu_seconds": time.process_time() - c0,
                  **{k: v for k, v in m.items() if k.startswith(("strain_principal", "triangles"))},
                  "hem_circumference_mm": m["hem_circumference_mm"], "hem_nodes": m["hem_nodes"],
                  "penetration_max_mm": m["penetration_max_mm"], "where": m["strain_over_2_percent_where"],
                  "load_average": os.getloadavg()}), flush=True)
