"""``workbench bench fit``: round trips on our own simulations (parameters not in the database), fit time and
simulations used, the start-point and objective-variant comparisons, and (without ``--quick``) one real fabric.

Round trip: drape a fabric with parameters that are not in the database, with seeds that are not the fit's,
measure it like a real capture, fit it, and compare. Goals: bending length within 3 %, ratio within 10 %.
"""

from __future__ import annotations

import sys
import time

CASES = (  # (bending length m, ratio, axis deg): none of these is a database parameter set
    (0.0213, 1.0, 0.0),
    (0.0137, 1.0, 0.0),
    (0.0172, 2.2, 30.0),
)


def _captures(c: float, ratio: float, axis_deg: float, seeds, spacing=None) -> list[dict]:
    from scanner_io.meshio import SampleMeta, mesh_from_arrays
    from sim.builder import DEFAULT_SPACING
    from sim.drape import simulate_drapes
    from sim.fitting.capture import measure_at_levels
    from sim.params import ClothParams

    p = ClothParams.from_bending_length(c, 0.2, bending_ratio=ratio, bending_axis_deg=axis_deg)
    batch = simulate_drapes([p] * len(seeds), list(seeds), spacing=spacing or DEFAULT_SPACING, measure_meshes=False)
    return [measure_at_levels(mesh_from_arrays(d.vertices, d.faces), SampleMeta(), name=f"truth_seed{d.seed}",
                              check=False) for d in batch.drapes]


def round_trip(c: float, ratio: float, axis_deg: float, sets, seed: int = 0, optimiser: str = "star",
               captures: int = 4, spacing=None) -> dict:
    from scanner_io.meshio import SampleMeta
    from sim.fitting.fit import FitOptions, fit_captures

    caps = _captures(c, ratio, axis_deg, range(7000 + 10 * seed, 7000 + 10 * seed + captures), spacing)
    t0 = time.perf_counter()
    fit = fit_captures(caps, SampleMeta(), sets, FitOptions(seed=seed, optimiser=optimiser, spacing=spacing),
                       model="auto")
    p = fit["params"]
    return {"truth": {"bending_length_m": c, "bending_ratio": ratio, "bending_axis_deg": axis_deg},
            "fit": p, "model": fit["model"], "start": fit["start"],
            "bending_length_error": p["bending_length_m"] / c - 1,
            "ratio_error": p["bending_ratio"] / ratio - 1,
            "bending_length_ok": abs(p["bending_length_m"] / c - 1) <= 0.03,
            "ratio_ok": abs(p["bending_ratio"] / ratio - 1) <= 0.10,
            "simulations": fit["simulations"], "seconds": time.perf_counter() - t0,
            "rms_radial_mm": fit["quality"]["rms_radial_mm"]}


def run(args) -> dict:
    import contextlib

    from sim.fitting.expert_db import DEFAULT_DATABASE, ExpertDatabase
    from sim.fitting.start import compare_starts, compare_variants, group_sets

    with contextlib.redirect_stdout(sys.stderr):
        with ExpertDatabase(DEFAULT_DATABASE) as db:
            sets = group_sets(db.drapes())
            spacing = db.meta().get("spacing_m")
        out = {"database_sets": len(sets), "spacing_m": spacing}
        t0 = time.perf_counter()
        out["start_comparison"] = compare_starts(sets, seed=args.seed)
        out["variant_comparison"] = compare_variants(sets, seed=args.seed)
        out["comparison_seconds"] = time.perf_counter() - t0
        cases = CASES[:1] if args.quick else CASES
        out["round_trips"] = []
        for c, r, a in cases:
            sys.stderr.write(f"bench fit: round trip c = {c} m, ratio {r}, axis {a} deg\n")
            out["round_trips"].append(round_trip(c, r, a, sets, seed=args.seed, spacing=spacing))
        if not args.quick:
            sys.stderr.write("bench fit: optimiser comparison (Brent line search) on the first case\n")
            out["brent_round_trip"] = round_trip(*CASES[0], sets, seed=args.seed, optimiser="brent", spacing=spacing)
        rts = out["round_trips"]
        out["summary"] = {"fit_seconds_mean": sum(r["seconds"] for r in rts) / len(rts),
                          "simulations_mean": sum(r["simulations"] for r in rts) / len(rts),
                          "bending_length_within_3pct": sum(r["bending_length_ok"] for r in rts),
                          "ratio_within_10pct": sum(r["ratio_ok"] for r in rts if r["truth"]["bending_ratio"] != 1.0),
                          "cases": len(rts), "device": args.device}
    return out
