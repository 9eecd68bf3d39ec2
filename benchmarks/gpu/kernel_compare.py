"""Side by side on one GPU, in one process: the reference step kernel (kernels.step_kernel) against the fast
one (kernels.step_kernel_fast) and its variants, and their agreement on the GPU.

    PYTHONPATH=. python3 benchmarks/gpu/kernel_compare.py --json OUT.json [--quick]

Needs only numpy and warp. Throughput = active particles x steps / wall seconds of sim.solver.solve with a
fixed step count (speed_tol = 0, check_every = 200, as workbench.bench.sim), after a 400-step warm-up (graph
capture), compile excluded. Variants: ``reference``; ``fast_vec3`` (fast kernel, moving
nodes only, vec3 layout: the thread compaction alone); ``fast_all_active`` (structure-of-arrays, threads also
for held nodes: the layout change alone); ``fast`` (the CUDA default: both) at several block sizes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

KNOWN_BANDWIDTH = {"H100 80GB HBM3": 3.35e12, "H100 PCIe": 2.0e12, "H100 NVL": 3.9e12, "H200": 4.8e12}
VARIANTS = [("reference", {"kernel": "reference"}),
            ("fast_vec3", {"kernel": "fast", "soa": False}),
            ("fast_all_active", {"kernel": "fast", "skip_held": False}),
            ("fast", {"kernel": "fast"}),
            ("fast_bd128", {"kernel": "fast", "block_dim": 128}),
            ("fast_bd512", {"kernel": "fast", "block_dim": 512})]


def write_json(out: dict, path: str) -> None:
    """The result as indented JSON to ``path`` (``-``: stdout)."""
    text = json.dumps(out, indent=2)
    if path == "-":
        print(text)
    else:
        with open(path, "w") as fh:
            fh.write(text + "\n")


def log(msg):
    sys.stderr.write(f"kernel_compare: {msg}\n")
    sys.stderr.flush()


def models(B, device):
    from sim.builder import build_drape_model
    from sim.params import ClothParams

    lengths = np.geomspace(0.008, 0.04, B)
    return build_drape_model([ClothParams.from_bending_length(c) for c in lengths], list(range(B)), device=device)


def main(argv=None):
    import warp as wp

    from sim.solver import load_kernels, quiet_warp, solve

    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default="-")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--batches", default=None, help="comma-separated batch sizes (default 1..4000; --quick 1,10,100)")
    args = ap.parse_args(argv)
    quiet_warp()
    wp.init()
    dev = wp.get_device(args.device)
    out = {"device": args.device, "device_name": dev.name, "warp": wp.__version__,
           "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "load_average_at_start": os.getloadavg()}
    t = time.perf_counter()
    load_kernels(args.device)
    out["module_load_seconds"] = time.perf_counter() - t
    batches = [1, 10, 100] if args.quick else [1, 10, 100, 1000, 2000, 4000]
    if args.batches:
        batches = [int(b) for b in args.batches.split(",")]
    steps = 400 if args.quick else args.steps
    rows = []
    for B in batches:
        model, init = models(B, args.device)
        moving = int(model.moving_nodes().sum())
        for name, opts in VARIANTS:
            solve(model, init, max_steps=400, speed_tol=0.0, check_every=200, **opts)  # warm-up
            res = solve(model, init, max_steps=steps, speed_tol=0.0, check_every=200, **opts)
            vs = model.n_particles * steps / res.seconds
            rows.append({"batch": B, "variant": name, "steps": steps, "seconds": res.seconds,
                         "cpu_seconds": res.cpu_seconds, "vertex_steps_per_s": vs,
                         "particles_per_drape": model.grid.n_active, "moving_per_drape": moving / B,
                         "grid_nodes_per_drape": model.grid.ncell})
            log(f"batch {B} {name}: {vs:.3g} vertex-steps/s ({res.seconds:.3f} s)")
    out["throughput"] = rows

    # agreement on the GPU: same batch, same steps, reference vs fast (positions, float32 round-off expected:
    # the two kernels are different code, so the compiler may contract different multiply-adds)
    agree = []
    for B, n in ((4, 400), (8, None)) if args.quick else ((16, 2000), (100, None)):
        model, init = models(B, args.device)
        kw = {"max_steps": n, "speed_tol": 0.0} if n else {}
        r_ref = solve(model, init, check_every=200, **kw, kernel="reference")
        r_fast = solve(model, init, check_every=200, **kw, kernel="fast")
        d = np.linalg.norm(r_ref.positions - r_fast.positions, axis=2)[:, model.grid.active]
        row = {"batch": B, "fixed_steps": n, "max_node_distance_m": float(d.max()),
               "rms_node_distance_m": float(np.sqrt((d ** 2).mean())),
               "steps_reference": r_ref.steps.tolist(), "steps_fast": r_fast.steps.tolist(),
               "converged_reference": int(r_ref.converged.sum()), "converged_fast": int(r_fast.converged.sum()),
               "seconds_reference": r_ref.seconds, "seconds_fast": r_fast.seconds}
        agree.append(row)
        log(f"agreement batch {B} steps {n}: max {row['max_node_distance_m']:.3g} m, "
            f"equilibrium seconds ref {r_ref.seconds:.3f} fast {r_fast.seconds:.3f}")
    out["agreement"] = agree

    if not args.quick:  # equilibrium batch of 1000 drapes (c = 0.8-4 cm), both kernels: time per drape
        model, init = models(1000, args.device)
        eq = {}
        for k in ("reference", "fast"):
            r = solve(model, init, check_every=200, kernel=k)
            eq[k] = {"seconds": r.seconds, "seconds_per_drape": r.seconds / 1000, "converged": int(r.converged.sum()),
                     "steps_max": int(r.steps.max()), "steps_mean": float(r.steps.mean())}
            log(f"equilibrium 1000 {k}: {r.seconds:.2f} s")
        out["equilibrium_batch_1000"] = eq

    # memory traffic: the fast kernel must read and write x, v (4 x 12 B) and read its node index (4 B) per
    # moving node, plus the flags (4 B, cached: one grid); the old floor counted 52 B per sample node + 4 B
    # per grid cell
    big = [r for r in rows if r["batch"] == max(batches)]
    best = {r["variant"]: r["vertex_steps_per_s"] for r in big}
    r0 = big[0]
    old_bytes = 52 + 4 * (r0["grid_nodes_per_drape"] - r0["particles_per_drape"]) / r0["particles_per_drape"]
    fast_bytes = 52 * r0["moving_per_drape"] / r0["particles_per_drape"]
    bw = {"batch": max(batches), "vertex_steps_per_s": best, "old_bytes_per_particle_step": old_bytes,
          "fast_bytes_per_particle_step": fast_bytes}
    for name, value in KNOWN_BANDWIDTH.items():
        if name.lower() in dev.name.lower():
            bw["card_bandwidth_bytes_per_s"] = value
            bw["old_floor_vertex_steps_per_s"] = value / old_bytes
            bw["fast_floor_vertex_steps_per_s"] = value / fast_bytes
            bw["achieved_bytes_per_s"] = {k: v * fast_bytes if k.startswith("fast") and k != "fast_all_active"
                                          else v * old_bytes for k, v in best.items()}
    out["bandwidth"] = bw
    out["load_average_at_end"] = os.getloadavg()
    write_json(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
