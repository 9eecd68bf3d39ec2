"""Does a looser floating-point model make the CPU drape faster? (issue #3 goal B; session 13)

Warp compiles the CPU kernels with ``warp.config.cpu_compiler_flags`` (``-march=native`` plus inlining options
by default). This appends clang floating-point flags to that string and times single 6 mm drapes (c = 2 cm:
seed 6, goal B's slowest seed, and seed 0) with each flag set, interleaved over repetitions, one fresh process
per (flag set, repetition) because the flags are read when the kernels are built. It records the solve's CPU
time, the steps and the drape's DC and node count, so that a flag set that changes the result shows it.

    python benchmarks/cpu_compiler_flags.py --json benchmarks/results/cpu_compiler_flags.json --reps 3

``-ffast-math`` implies ``-ffinite-math-only``, under which clang may fold ``isfinite`` to true: the solver's
instability test (``wp.isfinite`` in the step kernel) would then never fire, so that set is measured only to
show what the finite-math assumption is worth, not as a candidate.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

FLAG_SETS = {
    "default": "",
    "unsafe-math (keeps inf/nan)": "-funsafe-math-optimizations",
    "fast-math (drops isfinite)": "-ffast-math",
}
CASES = [(0.02, 6), (0.02, 0)]


def run_one(extra: str) -> list[dict]:
    """Time the CASES in this process with ``extra`` appended to Warp's CPU compiler flags."""
    import warp.config

    if extra:
        warp.config.cpu_compiler_flags = (warp.config.cpu_compiler_flags or "-march=native") + " " + extra
    from sim.drape import simulate_drapes
    from sim.params import ClothParams
    from sim.solver import quiet_warp

    quiet_warp()
    simulate_drapes([ClothParams.from_bending_length(0.02)], [0], max_steps=400, measure_meshes=False,
                    raise_on_failure=False)  # build / load the kernels outside the timing
    rows = []
    for c, seed in CASES:
        b = simulate_drapes([ClothParams.from_bending_length(c)], [seed])
        d = b.drapes[0]
        rows.append({"c": c, "seed": seed, "cpu_s": b.cpu_seconds, "steps": d.steps, "converged": d.converged,
                     "dc": d.metrics["dc_percent"], "nodes": d.metrics["nodes"]})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child is not None:
        json.dump(run_one(a.child), sys.stdout)
        return 0
    out = {"machine": os.uname().nodename, "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "load_average_at_start": list(os.getloadavg()), "cases": [list(c) for c in CASES], "runs": []}
    for rep in range(a.reps):
        for name, flags in FLAG_SETS.items():
            got = subprocess.run([sys.executable, __file__, "--json", a.json, f"--child={flags}"],
                                 capture_output=True, text=True, check=True)
            for row in json.loads(got.stdout):
                out["runs"].append({"flags": name, "extra": flags, "rep": rep, **row})
                print(f"{name:30s} rep {rep} seed {row['seed']}: {row['cpu_s']:.3f} CPU-s, {row['steps']} steps, "
                      f"DC {row['dc']:.4f} %, {row['nodes']} nodes", flush=True)
    out["load_average_at_end"] = list(os.getloadavg())
    summary = {}
    import numpy as np

    for name in FLAG_SETS:
        for c, seed in CASES:
            rows = [r for r in out["runs"] if r["flags"] == name and r["seed"] == seed and r["c"] == c]
            base = [r for r in out["runs"] if r["flags"] == "default" and r["seed"] == seed and r["c"] == c]
            med, med0 = float(np.median([r["cpu_s"] for r in rows])), float(np.median([r["cpu_s"] for r in base]))
            summary[f"{name} | seed {seed}"] = {"median_cpu_s": med, "ratio_to_default": med / med0,
                                                "dc": rows[0]["dc"], "dc_default": base[0]["dc"],
                                                "steps": rows[0]["steps"], "nodes": rows[0]["nodes"]}
    out["summary"] = summary
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)
    for k, v in summary.items():
        print(f"{k}: median {v['median_cpu_s']:.3f} CPU-s, x{v['ratio_to_default']:.3f}, DC {v['dc']:.4f} "
              f"(default {v['dc_default']:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
