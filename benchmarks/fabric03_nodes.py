"""Fabric 3's node gap (issue #4): how many nodes the model drapes near fabric 3's fit, under grid refinement, a
softer membrane and other drop damping (session 10; docs/fitting.md, "Fabric 3's node gap, session 10").

The fit (benchmarks/results/fit_cpu_clamp3.json) puts fabric 3 at c = 6.648 mm on the 4 mm grid, where the model
drapes 14-15 nodes at the measured DC (14.9 %) against the measured mode of 11-12. Each run drapes 6 seeds from
flat with the default model except for the one factor named, measures them with the workbench's metrics and
appends one JSON line (nodes, DC, steps, converged, process CPU, load average):

    python benchmarks/fabric03_nodes.py refine OUT.jsonl            # 4 / 3 / 2 mm grids at the fitted c
    python benchmarks/fabric03_nodes.py membrane OUT.jsonl 4,16 1.0,1.2,1.4  # in-plane stiffness / 4, / 16 at c x f
    python benchmarks/fabric03_nodes.py damping OUT.jsonl 1,3,6,40 1.0       # the drop's damping (1/s) at c x f
    python benchmarks/fabric03_nodes.py contact OUT.jsonl                    # do folds touch? (4 mm, seeds 0-5)

``contact`` reports, per seed, the closest 3D distance between two nodes that lie more than 4 grid spacings apart in
the flat sample: the model has no self-contact, so folds that touch would show as such pairs within a fabric's
thickness.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

C_FIT = 0.006648  # m: fabric 3's fitted bending length (fit_cpu_clamp3.json)
SEEDS = list(range(6))


def drape_row(out: str, params, spacing: float, **fields) -> dict:
    from sim.drape import simulate_drapes

    cpu, wall = time.process_time(), time.perf_counter()
    batch = simulate_drapes([params] * len(SEEDS), SEEDS, spacing=spacing, threads=1, max_steps=60000)
    row = dict(fields, h_m=spacing, seeds=SEEDS, nodes=[d.metrics["nodes"] for d in batch.drapes],
               dc=[round(d.metrics["dc_percent"], 3) for d in batch.drapes], steps=[d.steps for d in batch.drapes],
               converged=[d.converged for d in batch.drapes], cpu_s=time.process_time() - cpu,
               wall_s=time.perf_counter() - wall, load=os.getloadavg())
    row["nodes_mean"], row["dc_mean"] = float(np.mean(row["nodes"])), float(np.mean(row["dc"]))
    with open(out, "a") as fh:
        fh.write(json.dumps(row) + "\n")
    print(json.dumps({k: row[k] for k in (*fields, "h_m", "nodes", "dc_mean", "cpu_s")}), flush=True)
    return row


def contact_row(out: str, spacing: float = 0.004) -> dict:
    from scipy.spatial import cKDTree

    from sim.batch import solve_drapes
    from sim.builder import build_drape_model
    from sim.params import ClothParams

    p = ClothParams.from_bending_length(C_FIT)
    model, _ = build_drape_model([p], [0], spacing=spacing)
    active = model.grid.active
    rest = model.rest[0][active, :2]
    _, res = solve_drapes([p] * len(SEEDS), SEEDS, spacing, threads=1)
    closest = []
    for k in range(len(SEEDS)):
        x = res.positions[k][active]
        pairs = cKDTree(x).query_pairs(5 * spacing, output_type="ndarray")
        far = pairs[np.linalg.norm(rest[pairs[:, 0]] - rest[pairs[:, 1]], axis=1) > 4 * spacing]
        closest.append(float(np.linalg.norm(x[far[:, 0]] - x[far[:, 1]], axis=1).min()) if len(far) else None)
    row = {"factor": "contact", "c_m": C_FIT, "h_m": spacing, "seeds": SEEDS, "converged": res.converged.tolist(),
           "closest_distant_pair_m": closest, "searched_within_m": 5 * spacing, "load": os.getloadavg()}
    with open(out, "a") as fh:
        fh.write(json.dumps(row) + "\n")
    print(json.dumps(row), flush=True)
    return row


def main(argv: list[str]) -> int:
    from sim.params import ClothParams

    if len(argv) == 2 and argv[0] == "contact":
        contact_row(argv[1])
        return 0
    if len(argv) < 2 or argv[0] not in ("refine", "membrane", "damping"):
        print(__doc__)
        return 2
    what, out = argv[0], argv[1]
    if what == "refine":
        for h in (0.004, 0.003, 0.002):
            drape_row(out, ClothParams.from_bending_length(C_FIT), h, factor="refine", c_m=C_FIT)
        return 0
    values = [float(a) for a in argv[2].split(",")]
    factors = [float(a) for a in argv[3].split(",")] if len(argv) > 3 else [1.0]
    for value in values:
        for f in factors:
            if what == "membrane":  # both in-plane stiffnesses divided by the same value
                base = ClothParams.from_bending_length(C_FIT)
                p = ClothParams.from_bending_length(C_FIT * f, stretch_stiffness=base.stretch_stiffness / value,
                                                    shear_stiffness=base.shear_stiffness / value)
                drape_row(out, p, 0.004, factor="membrane", membrane_scale=1 / value, c_m=C_FIT * f)
            else:
                p = ClothParams.from_bending_length(C_FIT * f, damping=value)
                drape_row(out, p, 0.004, factor="damping", damping=value, c_m=C_FIT * f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
