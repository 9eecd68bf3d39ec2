"""Eleventh round (docs/tryon.md, "Circular skirts, eleventh round"): the benchmark's circular skirt (0.5 m,
default body, seed 0), soft c = 8 mm and stiff c = 35 mm, on the eighth round's graded yoke and on a uniform
1.5 cm mesh, under ``TENTH_ROUND_SOLVE`` and under the default settle (``TENTH_ROUND_SETTLING``). Each case is
one ``benchmarks/tryon_skirt_mesh.py`` run (one at a time); its JSON line gets a ``label`` and is appended to
``benchmarks/results/tryon_round11_skirt.jsonl``.

``python benchmarks/tryon_round11_skirt.py CASE [CASE ...] [--save-dir DIR] [--options JSON]``, CASE one of
``CASES``' keys, e.g. ``graded-solve-soft``; ``--coarse MESH SOLVE`` instead settles the coarse case of
``tests/test_tryon_settle.py`` (3 cm, 0.3 m, both fabrics; does a setting keep that file's stiff > 1.04 × soft?)
with the mesh's grading (its ratios scaled to the 0.3 m length) and the solve's options.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from sim.tryon.settle import TENTH_ROUND_SETTLING, TENTH_ROUND_SOLVE

GRADED = {"waist_ratio": 0.5, "fine_depth": 0.10, "refine_depth": 0.20}  # eighth round: 1 cm to 10 cm, 2 cm from 20 cm
MESHES = {"graded": (0.02, GRADED), "uniform15": (0.015, {}), "uniform20": (0.02, {})}
# "polish": TENTH_ROUND_SOLVE started from the "default" case's saved state (SAVE_DIR/MESH-default-FABRIC.npz), the
# second stage of ``settle(..., polish=TENTH_ROUND_SOLVE)``; "twostage" (coarse case only): both stages in one settle
SOLVES = {"solve": TENTH_ROUND_SOLVE, "default": TENTH_ROUND_SETTLING, "polish": TENTH_ROUND_SOLVE,
          "twostage": {**TENTH_ROUND_SETTLING, "polish": TENTH_ROUND_SOLVE}}
FABRICS = {"soft": 0.008, "stiff": 0.035}
CASES = {f"{mesh}-{solve}-{fabric}": (mesh, solve, fabric) for mesh in MESHES for solve in SOLVES for fabric in FABRICS}
RESULTS = os.path.join(os.path.dirname(__file__), "results", "tryon_round11_skirt.jsonl")


def run_case(name: str, save_dir: str | None, extra: dict | None = None) -> dict:
    """One settle of case ``name`` in a child process (its own CPU clock); ``extra`` overrides settle options."""
    mesh, solve, fabric = CASES[name]
    spacing, grading = MESHES[mesh]
    options = {**SOLVES[solve], **(extra or {})}
    cmd = [sys.executable, os.path.join(os.path.dirname(__file__), "tryon_skirt_mesh.py"), str(FABRICS[fabric]),
           str(spacing), json.dumps(grading), json.dumps(options)]
    if save_dir:
        cmd += ["--save", os.path.join(save_dir, f"{name}.npz")]
    if solve == "polish":
        cmd += ["--initial", os.path.join(save_dir, f"{mesh}-default-{fabric}.npz")]
    line = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1]
    return {"label": name, **json.loads(line)}


def run_coarse(mesh: str, solve: str, extra: dict | None = None) -> list[dict]:
    """The tests' coarse case (3 cm, 0.3 m) of both fabrics with ``mesh``'s grading, depths scaled by 0.3 / 0.5."""
    import time

    from sim.params import ClothParams
    from sim.tryon.tryon import run_tryon

    scale = 0.30 / 0.50
    grading = {k: (v * scale if k.endswith("_depth") else v) for k, v in MESHES[mesh][1].items()} or None
    rows = []
    for fabric, c in FABRICS.items():
        c0 = time.process_time()
        r = run_tryon(ClothParams.from_bending_length(c), garment="skirt", spacing=0.03, length=0.30, max_steps=8000,
                      grading=grading, **{**SOLVES[solve], **(extra or {})})
        m = r.metrics
        rows.append({"label": f"coarse-{mesh}-{solve}-{fabric}", "bending_length_mm": c * 1e3, "spacing_m": 0.03,
                     "length_m": 0.30, "grading": grading or {}, "options": {**SOLVES[solve], **(extra or {})},
                     "vertices": int(r.garment.n_vertices), "steps": r.result.steps, "converged": r.result.converged,
                     "final_speed_mm_s": r.result.speed * 1e3, "settle_cpu_seconds": r.result.cpu_seconds,
                     "cpu_seconds": time.process_time() - c0,
                     **{k: v for k, v in m.items() if k.startswith(("strain_principal", "triangles"))},
                     "hem_circumference_mm": m["hem_circumference_mm"], "hem_nodes": m["hem_nodes"],
                     "penetration_max_mm": m["penetration_max_mm"], "vertices_inside_body": m["vertices_inside_body"],
                     "load_average": os.getloadavg()})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", help=f"any of {', '.join(sorted(CASES))}")
    ap.add_argument("--coarse", nargs=2, metavar=("MESH", "SOLVE"))
    ap.add_argument("--save-dir")
    ap.add_argument("--options", default="{}", help="settle options that override the case's (JSON)")
    ap.add_argument("--tag", default="", help="appended to each row's label (a variant of the cases)")
    args = ap.parse_args()
    unknown = [name for name in args.cases if name not in CASES]
    if unknown or not (args.cases or args.coarse):
        ap.error(f"unknown cases {unknown}" if unknown else "give cases or --coarse")
    rows = (run_coarse(*args.coarse, json.loads(args.options)) if args.coarse else
            (run_case(name, args.save_dir, json.loads(args.options)) for name in args.cases))
    for row in rows:
        row["label"] += args.tag
        name = row["label"]
        with open(RESULTS, "a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(name, row["steps"], row["converged"], round(row["settle_cpu_seconds"]),
              round(row["strain_principal_max_percent"], 2), round(row["hem_circumference_mm"]), row["hem_nodes"],
              flush=True)


if __name__ == "__main__":
    main()
