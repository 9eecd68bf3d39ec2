"""CPU cost of the opt-in angle bend form (ClothParams.bend_form="angle") against the shipped chord form
(docs/simulator.md, "Bending energy on an oblique cylinder" and "The angle form's element pass"): 2 drapes
(c = 1.2 cm, cell shear, seeds 0 and 1) x 1500 steps at 6 mm, both step kernels, on the CPU.

    PYTHONPATH=. python benchmarks/bend_angle_cost.py --json OUT.json [--reps 7] [--baseline TREE]
    PYTHONPATH=. python benchmarks/bend_angle_cost.py --json OUT.json --device cuda --batch 1000 [--baseline TREE]

ns per node-step = process CPU time of the stepping (SolveResult.cpu_seconds) / (sample nodes, held ones
included, x steps); the wall time and the 1-minute load average are recorded next to it (on a shared box the CPU
time is the load-free figure). With ``--baseline TREE`` (another commit's ``sim``, e.g. from
``git archive COMMIT sim | tar -x -C TREE``) that tree's simulator is imported into the same process as a second
package (``sim_baseline``: a copy with its ``sim`` imports renamed, so Warp builds it as a module of its own) and
measured side by side: each repetition runs every (tree, kernel, form) once, in turn, so a slow spell of a shared
box falls on all of them. The table is the median over repetitions; every run is in ``rows``. On CUDA
(``--device cuda``, a batch of ``--batch`` drapes, seeds 0..batch-1, CUDA graphs) the CPU time means nothing: the
table's "ns" columns are then wall time per node-step (``ns_cpu_*`` keep the process CPU time)."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import re
import shutil
import statistics
import sys
import tempfile


def baseline_package(tree: str) -> str:
    """Copy ``tree``/sim to a temporary directory as the package ``sim_baseline`` (absolute ``sim`` imports
    renamed) and put it on the path; returns the package name."""
    root = tempfile.mkdtemp(prefix="sim_baseline_")
    dst = os.path.join(root, "sim_baseline")
    shutil.copytree(os.path.join(tree, "sim"), dst, ignore=shutil.ignore_patterns("__pycache__"))
    for name in os.listdir(dst):
        if name.endswith(".py"):
            path = os.path.join(dst, name)
            with open(path) as fh:
                src = fh.read()
            src = re.sub(r"\bfrom sim\b", "from sim_baseline", src)
            src = re.sub(r"\bimport sim\.", "import sim_baseline.", src)
            with open(path, "w") as fh:
                fh.write(src)
    sys.path.insert(0, root)
    return "sim_baseline"


def measure_once(pkg: str, kernel: str, form: str, steps: int = 1500, spacing: float = 0.006, device: str = "cpu",
                 batch: int = 2) -> dict:
    """One solve of the benchmark's ``batch`` drapes with package ``pkg`` ("sim" or the baseline's)."""
    builder = importlib.import_module(f"{pkg}.builder")
    params_mod = importlib.import_module(f"{pkg}.params")
    solver = importlib.import_module(f"{pkg}.solver")
    params = [params_mod.ClothParams.from_bending_length(0.012, shear_model="cell", bend_form=form)
              for _ in range(batch)]
    model, init = builder.build_drape_model(params, list(range(batch)), spacing=spacing, device=device)
    nodes = batch * int(model.grid.active.sum())
    r = solver.solve(model, init, max_steps=steps, check_every=200, kernel=kernel, speed_tol=0.0)
    n = int(r.steps.max())
    return {"kernel": kernel, "bend_form": form, "node_steps": nodes * n, "cpu_s": r.cpu_seconds, "wall_s": r.seconds,
            "ns_per_node_step_cpu": 1e9 * r.cpu_seconds / (nodes * n),
            "ns_per_node_step_wall": 1e9 * r.seconds / (nodes * n), "load_1min": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--baseline", help="another tree whose sim to measure side by side (label 'baseline')")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batch", type=int, default=2)
    a = ap.parse_args()
    trees = {"this": "sim"}
    if a.baseline:
        trees = {"baseline": baseline_package(a.baseline), "this": "sim"}
    for pkg in trees.values():
        solver = importlib.import_module(f"{pkg}.solver")
        solver.quiet_warp()
        solver.load_kernels(a.device)
        measure_once(pkg, "fast", "angle", steps=200, device=a.device, batch=a.batch)  # warm-up: launches, allocator
    rows = []
    for rep in range(a.reps):
        for label, pkg in trees.items():
            for kernel in ("reference", "fast"):
                for form in ("chord", "angle"):
                    rows.append({"tree": label, "rep": rep,
                                 **measure_once(pkg, kernel, form, device=a.device, batch=a.batch)})
    table = []
    for label in trees:
        for kernel in ("reference", "fast"):
            for form in ("chord", "angle"):
                sel = [r for r in rows if (r["tree"], r["kernel"], r["bend_form"]) == (label, kernel, form)]
                table.append({"tree": label, "kernel": kernel, "bend_form": form,
                              "ns_cpu_median": statistics.median(r["ns_per_node_step_cpu"] for r in sel),
                              "ns_cpu_min": min(r["ns_per_node_step_cpu"] for r in sel),
                              "ns_cpu_max": max(r["ns_per_node_step_cpu"] for r in sel),
                              "ns_wall_median": statistics.median(r["ns_per_node_step_wall"] for r in sel)})
    col = "ns_cpu_median" if a.device == "cpu" else "ns_wall_median"
    chord = {(t["tree"], t["kernel"]): t[col] for t in table if t["bend_form"] == "chord"}
    for t in table:
        t["over_chord"] = t[col] / chord[t["tree"], t["kernel"]]
        print(f"{t['tree']:8s} {t['kernel']:9s} {t['bend_form']:5s} {t['ns_cpu_median']:6.1f} ns CPU per node-step "
              f"(min {t['ns_cpu_min']:.1f}, max {t['ns_cpu_max']:.1f}; wall {t['ns_wall_median']:.1f}), "
              f"{t['over_chord']:.2f}x its chord")
    loads = [r["load_1min"] for r in rows]
    print(f"load average (1 min) {min(loads):.2f}-{max(loads):.2f}")
    cmd = f"python benchmarks/bend_angle_cost.py --json {a.json} --reps {a.reps}"
    if a.device != "cpu" or a.batch != 2:
        cmd += f" --device {a.device} --batch {a.batch}"
    if a.baseline:
        cmd += f" --baseline {a.baseline}"
    with open(a.json, "w") as fh:
        json.dump({"command": cmd, "machine": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                   "device": a.device, "batch": a.batch, "over_chord_from": col,
                   "load_1min_range": [min(loads), max(loads)], "table": table, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
