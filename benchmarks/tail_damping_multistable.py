"""Does the solver's default tail damping (``tail_damping="auto"``) move a drape's rest shape? (issue #3)

The tail damping halves a cloth's damping once its window speed creeps down slowly (sim/solver.py). The
equilibrium of a damped static problem does not depend on the damping only where the equilibrium is unique;
a Cusick drape is multistable (the node count differs between seeds), so a different path can end in a
different fold pattern. This runs the same drapes with ``tail_damping="auto"`` (the default) and ``None`` (off)
and compares them pairwise (same model, bending length and seed): how often the node count differs, and by
how much the drape coefficient does; plus the steps and the CPU time each setting costs.

Every drape goes through the product's own path (sim.builder.build_drape_model, sim.solver.solve with the
defaults of sim.drape.simulate_drapes: 40000 steps, check every 200, 2 mm/s), measured by sim.drape.measure
(the code that measures a scanned mesh). One batch per (model, bending length, setting), one cloth per seed;
a cloth's trajectory does not depend on its batch.

    PYTHONPATH=. python benchmarks/tail_damping_multistable.py --json benchmarks/results/adopt8t_tail_damping.json
    PYTHONPATH=. python benchmarks/tail_damping_multistable.py --spacing 0.01 --c 0.02 0.03 --seeds 6 \
        --models "cell+angle (new default)" --json benchmarks/results/adopt8t_tail_damping_10mm.json

(the second: the case of tests/test_sim_speed.py, c = 2 cm on a 10 mm grid, where every seed rests in one mode)
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from sim.builder import DEFAULT_SPACING, build_drape_model
from sim.drape import DEFAULT_MAX_STEPS, DEFAULT_SPEED_TOL, DrapeResult, measure
from sim.mesh import grid_mesh
from sim.params import ClothParams
from sim.solver import solve

MODELS = {  # name -> ClothParams keywords
    "cell+angle (new default)": {"shear_model": "cell", "bend_form": "angle"},
    "springs+chord (shipped before)": {"shear_model": "springs", "bend_form": "chord"},
}
SETTINGS = {"auto": "auto", "off": None}


def run_batch(p: ClothParams, seeds: list[int], spacing: float, tail) -> tuple[list[dict], dict]:
    """Drape ``p`` once per seed with the given tail damping; per drape DC, nodes, steps, end damping."""
    model, init = build_drape_model([p] * len(seeds), seeds, spacing=spacing)
    c0, t0 = time.process_time(), time.perf_counter()
    res = solve(model, init, max_steps=DEFAULT_MAX_STEPS, check_every=200, speed_tol=DEFAULT_SPEED_TOL,
                tail_damping=tail)
    cost = {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0,
            "steps_total": int(res.steps.sum())}
    rows = []
    for b, seed in enumerate(seeds):
        v, f = grid_mesh(model.grid, res.positions[b], 0.5 * p.sample_diameter)
        d = DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=bool(res.converged[b]),
                        steps=int(res.steps[b]), sim_time_s=float(res.sim_time[b]), speed=float(res.speed[b]),
                        residual=float(res.residual[b]), strain=float(res.strain[b]), failure=res.failure[b])
        m = measure(d)
        rows.append({"seed": seed, "dc_percent": float(m["dc_percent"]), "nodes": int(m["nodes"]),
                     "steps": int(res.steps[b]), "converged": bool(res.converged[b]),
                     "damping_end": float(res.damping[b]), "switched": bool(res.damping[b] != p.damping)})
    return rows, cost


def compare(auto: list[dict], off: list[dict]) -> dict:
    """Pairwise auto - off over the seeds."""
    d_dc = np.array([a["dc_percent"] - o["dc_percent"] for a, o in zip(auto, off)])
    same_nodes = np.array([a["nodes"] == o["nodes"] for a, o in zip(auto, off)])
    n = len(d_dc)
    out = {"seeds": n, "node_count_differs": int((~same_nodes).sum()),
           "switched_by_auto": int(sum(a["switched"] for a in auto)),
           "dc_diff_mean": float(d_dc.mean()), "dc_diff_se": float(d_dc.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
           "dc_absdiff_max": float(np.abs(d_dc).max()),
           "dc_absdiff_max_same_nodes": float(np.abs(d_dc[same_nodes]).max()) if same_nodes.any() else None,
           "dc_absdiff_max_diff_nodes": float(np.abs(d_dc[~same_nodes]).max()) if (~same_nodes).any() else None,
           "mean_dc_auto": float(np.mean([a["dc_percent"] for a in auto])),
           "mean_dc_off": float(np.mean([o["dc_percent"] for o in off])),
           "nodes_auto": [a["nodes"] for a in auto], "nodes_off": [o["nodes"] for o in off],
           "steps_auto": int(sum(a["steps"] for a in auto)), "steps_off": int(sum(o["steps"] for o in off))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--c", type=float, nargs="+", default=[0.012, 0.02, 0.03], help="bending lengths (m)")
    ap.add_argument("--seeds", type=int, default=12, help="seeds 0 .. N-1")
    ap.add_argument("--spacing", type=float, default=DEFAULT_SPACING, help="grid spacing (m; the database's 6 mm)")
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    seeds = list(range(args.seeds))
    out = {"what": "tail_damping='auto' (solver default) vs None, same drapes; pairwise auto - off",
           "spacing_m": args.spacing, "seeds": seeds, "max_steps": DEFAULT_MAX_STEPS, "speed_tol": DEFAULT_SPEED_TOL,
           "load_average_start": list(os.getloadavg()), "cases": []}
    for name in args.models:
        for c in args.c:
            p = ClothParams.from_bending_length(c, **MODELS[name])
            runs = {}
            for label, tail in SETTINGS.items():
                runs[label] = run_batch(p, seeds, args.spacing, tail)
            case = {"model": name, "params": MODELS[name], "bending_length_m": c,
                    "runs": {k: {"drapes": r, "cost": cost} for k, (r, cost) in runs.items()},
                    "comparison": compare(runs["auto"][0], runs["off"][0])}
            cmp_, ca, co = case["comparison"], runs["auto"][1], runs["off"][1]
            print(f"{name:32s} c={c * 100:.1f} cm: nodes auto {cmp_['nodes_auto']} off {cmp_['nodes_off']}; "
                  f"differ {cmp_['node_count_differs']}/{len(seeds)}, switched {cmp_['switched_by_auto']}; "
                  f"dDC {cmp_['dc_diff_mean']:+.2f} +- {cmp_['dc_diff_se']:.2f} "
                  f"(max |d| {cmp_['dc_absdiff_max']:.2f}); "
                  f"steps {ca['steps_total']} vs {co['steps_total']}, CPU {ca['cpu_s']:.1f} vs {co['cpu_s']:.1f} s",
                  flush=True)
            out["cases"].append(case)
    out["summary"] = {}
    for name in args.models:
        cases = [k for k in out["cases"] if k["model"] == name]
        cmp_ = [k["comparison"] for k in cases]
        out["summary"][name] = {
            "pairs": sum(k["seeds"] for k in cmp_), "node_count_differs": sum(k["node_count_differs"] for k in cmp_),
            "switched_by_auto": sum(k["switched_by_auto"] for k in cmp_),
            "dc_absdiff_max": max(k["dc_absdiff_max"] for k in cmp_),
            "steps_auto": sum(k["steps_auto"] for k in cmp_), "steps_off": sum(k["steps_off"] for k in cmp_),
            "cpu_s_auto": sum(k["runs"]["auto"]["cost"]["cpu_s"] for k in cases),
            "cpu_s_off": sum(k["runs"]["off"]["cost"]["cpu_s"] for k in cases)}
        print(name, out["summary"][name], flush=True)
    out["load_average_end"] = list(os.getloadavg())
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
