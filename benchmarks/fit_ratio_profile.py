"""Profile of the fit objective along the warp/weft ratio for the orthotropic round trip
(tests/test_fit_roundtrip.py::test_round_trip_orthotropic_with_unknown_axis; docs/fitting.md, "The orthotropic round
trip under the cell/angle default").

The truth (c = 2.3 cm, ratio 2.0, warp at 30 degrees, 12 mm grid, seeds 601-604) is draped and measured as the test
does it; then the fit's own objective (:class:`sim.fitting.fit.Evaluator`, the seeds of fit seeds 0-2, every
candidate dropped from flat) is evaluated at the truth c for a row of ratios, with the candidates' warp at the
truth axis and at the axis the fit estimates from the captures. Per candidate it records J and its parts (the
node-pattern term, the locked re-drape-mean second harmonic, the shadow term), each seed's DC, node count and the
direction of its own second harmonic, so that a flat or displaced minimum can be traced to its cause.

    PYTHONPATH=. python benchmarks/fit_ratio_profile.py --json OUT.json [--model new|shipped|both]
        [--spacing 0.012,0.010] [--axis-sweep 0,15,30,45,60,75] [--c 0.023] [--ratio 2.0] [--axis 30]
        [--ratios 1.4,1.6,...] [--fit-seeds 0,1,2]

``new`` is the ClothParams default (shear_model "cell", bend_form "angle"), ``shipped`` the springs + chord model
of main; truth and candidates always use the same model and grid.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

MODELS = {"new": dict(shear_model="cell", bend_form="angle"), "shipped": dict(shear_model="springs", bend_form="chord")}


def measured_captures(params_list, seeds, spacing):
    """Drape and measure as the round-trip test does (tests/test_fit_roundtrip.py::_drapes)."""
    from scanner_io.meshio import SampleMeta, mesh_from_arrays
    from sim.drape import simulate_drapes
    from sim.fitting.capture import measure_at_levels

    batch = simulate_drapes(params_list, seeds, spacing=spacing, measure_meshes=False)
    return [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), check=False, name=f"s{d.seed}")
            for d in batch.drapes]


def harmonic_axis_deg(levels) -> float:
    """Direction (deg in [0, 180)) of one drape's second harmonic, summed over levels, as the fit's warp-axis test."""
    from sim.fitting.fit import warp_axis_from_captures

    return math.degrees(warp_axis_from_captures([{"levels": levels}])[0])


def axis_sweep(model: str, c: float, ratio: float, axes, spacing: float, seeds=(601, 602, 603, 604, 0, 1)) -> list:
    """Per warp direction, the truth's drapes (one per seed): node count, DC and the direction of the second
    harmonic, which the fit takes for the warp (:func:`sim.fitting.fit.warp_axis_from_captures`)."""
    from sim.params import ClothParams

    rows = []
    for axis in axes:
        p = ClothParams.from_bending_length(c, 0.2, bending_ratio=ratio, bending_axis_deg=axis, **MODELS[model])
        caps = measured_captures([p] * len(seeds), list(seeds), spacing)
        found = [harmonic_axis_deg(k["levels"]) for k in caps]
        rows.append({"axis_deg": axis, "seeds": list(seeds), "nodes": [int(k["nodes"]) for k in caps],
                     "dc_percent": [float(k["dc_percent"]) for k in caps], "harmonic2_axis_deg": found,
                     # signed offset of the second harmonic from the warp, folded into (-90, 90]
                     "offset_deg": [float((a - axis + 90.0) % 180.0 - 90.0) for a in found]})
    return rows


def profile(model: str, c: float, ratio: float, axis: float, ratios, fit_seeds, spacing: float) -> dict:
    from scanner_io.meshio import SampleMeta
    from sim.fitting.fit import Evaluator, FitOptions, warp_axis_from_captures
    from sim.params import ClothParams

    kw = MODELS[model]
    truth = ClothParams.from_bending_length(c, 0.2, bending_ratio=ratio, bending_axis_deg=axis, **kw)
    caps = measured_captures([truth] * 4, [601, 602, 603, 604], spacing)
    axis_est = math.degrees(warp_axis_from_captures(caps)[0]) % 180.0
    out = {"model": model, "model_kwargs": kw, "truth": {"bending_length_m": c, "bending_ratio": ratio,
                                                         "bending_axis_deg": axis},
           "captures": [{"nodes": int(k["nodes"]), "dc_percent": float(k["dc_percent"]),
                         "harmonic2_axis_deg": harmonic_axis_deg(k["levels"])} for k in caps],
           "estimated_axis_deg": axis_est, "profiles": []}
    for axis_name, axis_deg in (("truth", axis), ("estimated", axis_est)):
        for seed in fit_seeds:
            options = FitOptions(spacing=spacing, progress=False, refine_below_c_over_h=0, seed=seed)
            ev = Evaluator(caps, [lv["z_m"] for lv in caps[0]["levels"]], SampleMeta(), options, axis_deg=axis_deg)
            # the model's fields go to every candidate through the evaluator's fixed extras
            ev.extra = dict(kw)
            seeds = [seed * 1000 + k for k in range(options.seeds_per_candidate)]
            xs = [np.array([math.log(c), math.log(r)]) for r in ratios]
            evs = ev.evaluate(xs, seeds)
            rows = []
            for r, e in zip(ratios, evs):
                rows.append({"ratio": r, "objective_m2": e.j, "pattern_m2": float(e.d.min(axis=1).mean()),
                             "locked_m2": float(e.locked), "shadow_m2": float(np.mean(e.shadow)),
                             "dc_percent_sim": [s["dc_percent"] if s else None for s in e.sims],
                             "nodes_sim": [int(s["nodes"]) if s else None for s in e.sims],
                             "harmonic2_axis_deg": [harmonic_axis_deg(s["levels"]) if s else None for s in e.sims]})
            j = np.array([row["objective_m2"] for row in rows])
            out["profiles"].append({"axis": axis_name, "axis_deg": axis_deg, "fit_seed": seed, "seeds": seeds,
                                    "argmin_ratio": ratios[int(np.argmin(j))], "rows": rows})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--model", choices=("new", "shipped", "both"), default="both")
    ap.add_argument("--spacing", default="0.012", help="grid spacing(s) in m, comma-separated")
    ap.add_argument("--axis-sweep", default="0,15,30,45,60,75",
                    help="warp directions (deg) at which to record the truth drapes' second-harmonic direction "
                         "('' skips)")
    ap.add_argument("--c", type=float, default=0.023)
    ap.add_argument("--ratio", type=float, default=2.0)
    ap.add_argument("--axis", type=float, default=30.0)
    ap.add_argument("--ratios", default="1.4,1.6,1.8,2.0,2.2,2.4,2.6,2.8")
    ap.add_argument("--fit-seeds", default="0,1,2")
    a = ap.parse_args(argv)
    ratios = [float(v) for v in a.ratios.split(",")]
    fit_seeds = [int(v) for v in a.fit_seeds.split(",")]
    t_cpu, t_wall = time.process_time(), time.perf_counter()
    models = ("new", "shipped") if a.model == "both" else (a.model,)
    spacings = [float(v) for v in a.spacing.split(",")]
    sweep_axes = [float(v) for v in a.axis_sweep.split(",")] if a.axis_sweep else []
    results = []
    for h in spacings:
        for m in models:
            res = profile(m, a.c, a.ratio, a.axis, ratios, fit_seeds, h)
            res["spacing_m"] = h
            res["axis_sweep"] = axis_sweep(m, a.c, a.ratio, sweep_axes, h)
            results.append(res)
    out = {"benchmark": "fit_ratio_profile", "command": "python benchmarks/fit_ratio_profile.py " + " ".join(
               sys.argv[1:] if argv is None else argv),
           "spacings_m": spacings, "ratios": ratios, "fit_seeds": fit_seeds, "results": results,
           "cpu_seconds": time.process_time() - t_cpu, "wall_seconds": time.perf_counter() - t_wall,
           "load_average": os.getloadavg(), "host": platform.node()}
    with open(a.json, "w") as fh:
        json.dump(out, fh, indent=1)
    for res in results:
        caps = [(k["nodes"], round(k["dc_percent"], 2), round(k["harmonic2_axis_deg"], 1)) for k in res["captures"]]
        print(f"{res['model']} at {1000 * res['spacing_m']:g} mm: captures (nodes, DC, 2nd-harmonic axis) {caps}, "
              f"estimated axis {res['estimated_axis_deg']:.1f}")
        for p in res["profiles"]:
            print(f"  axis {p['axis']} ({p['axis_deg']:.1f}) seed {p['fit_seed']}: argmin {p['argmin_ratio']}")
            for row in p["rows"]:
                parts = " ".join(f"{k} {1e4 * row[k + '_m2']:.3f}" for k in ("pattern", "locked", "shadow"))
                dc = [round(v, 2) for v in row["dc_percent_sim"]]
                ax2 = [round(v, 1) for v in row["harmonic2_axis_deg"]]
                print(f"    r {row['ratio']:.2f} J {1e4 * row['objective_m2']:.3f}e-4 ({parts}) nodes {row['nodes_sim']} "
                      f"dc {dc} ax2 {ax2}")
        for row in res["axis_sweep"]:
            print(f"  warp {row['axis_deg']:g}: 2nd-harmonic offsets {[round(v, 1) for v in row['offset_deg']]} nodes "
                  f"{row['nodes']} dc {[round(v, 2) for v in row['dc_percent']]}")
    print(f"cpu {out['cpu_seconds']:.1f} s, wall {out['wall_seconds']:.1f} s, load {out['load_average']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
