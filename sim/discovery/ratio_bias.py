"""The anisotropy ratio's low bias (issue 5, docs/discovery.md "The anisotropy ratio's bias"): recorder and checks.

``--record DIR``: runs confusion-table cases (:func:`sim.discovery.confusion.run_case`) with the locked family's
inputs recorded (:class:`sim.discovery.aniso_null.LockedRecorder`, the captures cut to harmonics 0-2), plus
diagnostic drapes that tell where the ratio estimate's error comes from: the truth's ratio draped centred at
the base bending length and at the truth's (same seeds as the responses), and the isotropic drape at the truth's
bending length (their pair). Each case is pickled to DIR, so the analysis needs no simulation.

``--table OUT.json OUT.md``: the before/after table from ``--before`` (a confusion table, the centred-curve
ratios), ``--after`` (confusion JSONs run with the twin re-estimate, the anisotropy cases and the ``none``
cases) and ``--diagnose DIR`` (the records: :func:`case_summary` without simulation and :func:`jitter_check`,
12 drapes per case).

Run: ``python -m sim.discovery.ratio_bias --record DIR --seed 2032 --design v2 --jobs 1,6,11`` and
``python -m sim.discovery.ratio_bias --table OUT.json OUT.md --before T.json --after A.json N.json --diagnose DIR``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np


def diagnostic_drapes(truth, c_base: float, seeds, levels, settings) -> dict:
    """c_2 profiles (L,) complex, axis along x, of the truth's ratio at ``c_base`` and at the truth's bending
    length, each minus the isotropic drape of the same seed at the same bending length (mean over ``seeds``)."""
    from scanner_io.meshio import SampleMeta
    from sim.discovery.residuals import harmonic_stack
    from sim.discovery.response import _paired_mean, base_params, simulate_captures

    meta = SampleMeta(warp_angle_deg=truth.warp_angle_deg)
    r = float(truth.params["ratio"])
    sets = {"aniso_at_base": dataclasses.replace(base_params(c_base, meta), bending_ratio=r),
            "iso_at_truth": base_params(truth.bending_length_m, meta),
            "aniso_at_truth": dataclasses.replace(base_params(truth.bending_length_m, meta), bending_ratio=r),
            "iso_at_base": base_params(c_base, meta)}
    params = [p for p in sets.values() for _ in seeds]
    caps = simulate_captures(params, [s for _ in sets for s in seeds], levels, meta, settings)
    n = len(seeds)
    g = {k: caps[i * n:(i + 1) * n] for i, k in enumerate(sets)}
    return {"p2_true_ratio_at_base_c": _paired_mean(g["aniso_at_base"], g["iso_at_base"], 2),
            "p2_true_ratio_at_true_c": _paired_mean(g["aniso_at_truth"], g["iso_at_truth"], 2),
            # the mean radius (a0/2) per level: does the anisotropic drape's differ from the isotropic one's?
            **{f"mean_radius_{k}": harmonic_stack([c for c in g[k] if c is not None], 2)[0].mean(axis=0) for k in g}}


def record_case(index: int, seed: int, n_captures: int, spacing: float, design: str, diagnose: bool = True) -> dict:
    from sim.discovery import confusion
    from sim.discovery.aniso_null import LockedRecorder, compact_record
    from sim.discovery.detectability import record_captures
    from sim.discovery.response import SimSettings

    t_cpu = time.process_time()
    with record_captures() as caps, LockedRecorder() as locked:
        row = confusion.run_case(index, seed, n_captures, spacing, generator_design=design)
    row["cpu_seconds"] = time.process_time() - t_cpu
    stratum, truth, _ = confusion.case_truth(index, seed, generator_design=design)
    rec = compact_record({"spec": f"seed {seed} case {index}", "truth": truth.to_dict(), "verdict": row["verdict"],
                          "captures": caps.returned, "locked": locked.record()})
    rec["row"] = row
    if diagnose and truth.cause == "bending_anisotropy":
        t1 = time.process_time()
        levels = [l["z_m"] for l in caps.returned[0]["levels"]]
        rec["diagnostic"] = diagnostic_drapes(truth, row["base_bending_length_m"], [seed * 1000 + k for k in range(3)],
                                              levels, SimSettings(spacing=spacing))
        rec["diagnostic_cpu_seconds"] = time.process_time() - t1
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", metavar="DIR")
    ap.add_argument("--table", nargs=2, metavar=("OUT_JSON", "OUT_MD"))
    ap.add_argument("--before")
    ap.add_argument("--after", nargs="+", default=[])
    ap.add_argument("--diagnose", metavar="DIR")
    ap.add_argument("--soft", metavar="JSON", help="with --table: the soft-c check's rows (discover9_soft_check.json)")
    ap.add_argument("--seed", type=int, default=2032)
    ap.add_argument("--design", default="v2")
    ap.add_argument("--captures", type=int, default=6)
    ap.add_argument("--spacing", type=float, default=0.01)
    ap.add_argument("--jobs", help="case indices, comma-separated")
    ap.add_argument("--no-diagnose", action="store_true")
    args = ap.parse_args(argv)
    if args.table:
        return write_table(args)
    if not (args.record and args.jobs):
        ap.error("give --record DIR --jobs I,J,... or --table OUT.json OUT.md")
    out = Path(args.record)
    out.mkdir(parents=True, exist_ok=True)
    for i in [int(x) for x in args.jobs.split(",") if x.strip()]:
        rec = record_case(i, args.seed, args.captures, args.spacing, args.design, not args.no_diagnose)
        (out / f"seed{args.seed}_case{i}.pkl").write_bytes(pickle.dumps(rec))
        r = rec["row"]
        sys.stderr.write(f"ratio_bias: case {i} {r['truth']['cause']} -> {r['verdict']} {json.dumps(r['params'])} "
                         f"cpu {r['cpu_seconds']:.0f} s\n")
    return 0


def case_summary(rec: dict) -> dict:
    """Where one recorded anisotropy case's ratio error comes from (no simulation): the material 2nd harmonic's
    re-drape mean, turned to the truth's axis, against the centred drapes at the truth's ratio (at the base and
    at the truth's bending length) and against the response curve interpolated there."""
    from sim.discovery.aniso_null import material_c
    from sim.discovery.response import interpolate_curve
    from sim.discovery.select import anisotropy_model, locked_coefficients, offset_model

    lk, truth, row = rec["locked"], rec["truth"], rec["row"]
    c = locked_coefficients(rec["captures"])
    off = offset_model(lk["offset_d"], lk["offset_p1"], lk["offset_p2"])
    placement_sig = next(x for x in row["candidates"] if x["cause"] == "off_centre")["significant"]
    cm = material_c(c, lk, placement_sig, off)[:, :, 1]  # (M, L): the material's c_2 per capture
    turn = np.exp(2j * np.radians(truth["params"]["axis_deg"]))  # c_2 of an axis-A drape is P_2 e^{-2iA}
    per = cm * turn
    d = rec["diagnostic"]
    t_true = float(np.log(truth["params"]["ratio"]))
    p_interp = interpolate_curve(lk["aniso_t"], lk["aniso_p2"], t_true)

    def amp(p):  # least-squares amplitude of the captures' mean on profile p, and its SE over captures
        a = (np.conj(p)[None] * per).sum(axis=1).real / float(np.sum(np.abs(p) ** 2))
        return float(a.mean()), float(a.std(ddof=1) / np.sqrt(len(a)))

    model = anisotropy_model(lk["aniso_t"], lk["aniso_p2"])
    return {"case": row["case"], "c_true_mm": 1000 * truth["bending_length_m"], "c_base_mm": 1000 * row["base_bending_length_m"],
            "ratio_true": truth["params"]["ratio"], "ratio_fit": row["params"].get("ratio"),
            "ratio_refit": model.fit(cm.mean(axis=0)[:, None].repeat(2, axis=1))["ratio"],
            "amp_vs_true_ratio_true_c": amp(d["p2_true_ratio_at_true_c"]),
            "amp_vs_true_ratio_base_c": amp(d["p2_true_ratio_at_base_c"]),
            "amp_vs_interp_base_c": amp(p_interp),
            "interp_over_sim_base_c": float((np.conj(d["p2_true_ratio_at_base_c"]) * p_interp).sum().real
                                            / np.sum(np.abs(d["p2_true_ratio_at_base_c"]) ** 2)),
            "placement_significant": bool(placement_sig),
            "placement_rms_mm": float(np.sqrt(np.mean(np.abs(np.array([complex(*x[:2]) for x in
                                                                        [cc["placement_offset_m"] for cc in rec["captures"]]])) ** 2)) * 1000),
            "mean_radius_aniso_minus_iso_mm": (1000 * (d["mean_radius_aniso_at_truth"] - d["mean_radius_iso_at_truth"])).round(2).tolist()}


def jitter_check(rec: dict, seed: int, spacing: float = 0.01, design: str = "v2") -> dict:
    """Is the captures' 2nd harmonic smaller than the centred references' because of how they were laid? The
    case's captures re-draped with their own seeds and laying angles but CENTRED (placement jitter removed),
    and the isotropic drape of the same seeds (their pair): the captures against the first isolates the
    placement jitter's effect (same seeds), the pair's difference against the reference seeds' response the
    seed draw's."""
    from scanner_io.meshio import SampleMeta
    from sim.discovery import confusion
    from sim.discovery.response import SimSettings, _paired_mean, simulate_captures
    from sim.discovery.select import locked_coefficients
    from sim.discovery.synthetic import Truth, capture_params

    truth = Truth(**rec["truth"])
    _, _, sample_seed = confusion.case_truth(rec["row"]["case"], seed, generator_design=design)
    meta = SampleMeta(warp_angle_deg=truth.warp_angle_deg)
    m = len(rec["captures"])
    caps_params = capture_params(truth, m, np.random.default_rng(sample_seed), meta)
    seeds = (truth.seeds * m)[:m]
    centred = [dataclasses.replace(p, offset_x=0.0, offset_y=0.0) for p in caps_params]
    iso = [dataclasses.replace(p, bending_ratio=1.0) for p in centred]
    levels = [l["z_m"] for l in rec["captures"][0]["levels"]]
    out = simulate_captures(centred + iso, seeds + seeds, levels, meta, SimSettings(spacing=spacing))
    turn = np.exp(2j * np.radians(truth.params["axis_deg"]))
    c_caps = locked_coefficients(rec["captures"])[:, :, 1].mean(axis=0) * turn
    c_centred = locked_coefficients([x for x in out[:m] if x is not None])[:, :, 1].mean(axis=0) * turn
    p2_capture_seeds = _paired_mean(out[:m], out[m:], 2) * turn
    ref = rec["diagnostic"]["p2_true_ratio_at_true_c"]
    a = lambda x, p: float((np.conj(p) * x).sum().real / np.sum(np.abs(p) ** 2))
    return {"case": rec["row"]["case"], "captures_over_centred_same_seeds": a(c_caps, c_centred),
            "centred_capture_seeds_over_reference_seeds": a(p2_capture_seeds, ref),
            "captures_over_reference_seeds": a(c_caps, ref),
            "c2_captures_mm": np.round(1000 * np.abs(c_caps), 2).tolist(),
            "c2_centred_mm": np.round(1000 * np.abs(c_centred), 2).tolist(),
            "p2_capture_seeds_mm": np.round(1000 * np.abs(p2_capture_seeds), 2).tolist(),
            "p2_reference_seeds_mm": np.round(1000 * np.abs(ref), 2).tolist()}


def twin_estimate_on_record(rec: dict, seed: int, spacing: float = 0.01) -> dict:
    """:func:`sim.discovery.anisotropy_twins.reestimate_ratio` on a recorded case (its selection rebuilt from
    the record: the material c_2, the verdict's ratio and axis; units = captures, twins at their placements)."""
    from types import SimpleNamespace

    from scanner_io.meshio import SampleMeta
    from sim.discovery.aniso_null import material_c
    from sim.discovery.anisotropy_twins import reestimate_ratio
    from sim.discovery.response import SimSettings
    from sim.discovery.select import locked_coefficients, offset_model

    lk, row = rec["locked"], rec["row"]
    c = locked_coefficients(rec["captures"])
    off = offset_model(lk["offset_d"], lk["offset_p1"], lk["offset_p2"])
    sig = next(x for x in row["candidates"] if x["cause"] == "off_centre")["significant"]
    # the first estimate: the anisotropy candidate's (the verdict's ratio is the twins' in records made with them)
    first = next(x for x in row["candidates"] if x["cause"] == "bending_anisotropy")["params"]
    sel = SimpleNamespace(verdict={"params": first}, material=material_c(c, lk, sig, off))
    twins = np.array([complex(*cc["placement_offset_m"][:2]) for cc in rec["captures"]])
    levels = [l["z_m"] for l in rec["captures"][0]["levels"]]
    return reestimate_ratio(sel, rec["captures"], lk["groups"], twins, row["base_bending_length_m"],
                            SampleMeta(warp_angle_deg=rec["truth"]["warp_angle_deg"]), levels,
                            [seed * 1000 + k for k in range(3)], SimSettings(spacing=spacing))


def write_table(args) -> int:
    from scanner_io.atomic import atomic_write_text

    before = {r["case"]: r for r in json.loads(Path(args.before).read_text())["rows"]}
    after = {r["case"]: r for f in args.after for r in json.loads(Path(f).read_text())["rows"]}
    diag = {}
    if args.diagnose:
        for f in sorted(Path(args.diagnose).glob("*.pkl")):
            rec = pickle.loads(f.read_bytes())
            if "diagnostic" in rec:
                tw = twin_estimate_on_record(rec, args.seed, args.spacing)
                diag[rec["row"]["case"]] = {**case_summary(rec), **jitter_check(rec, args.seed, args.spacing, args.design),
                                            "ratio_twin_recorded": tw["ratio"], "ratio_twin_recorded_se": tw["ratio_se"]}
    rows = []
    for k in sorted(after):
        a, b = after[k], before.get(k, {})
        t = a["truth"]
        row = {"case": k, "truth": t["cause"], "c_true_mm": 1000 * t["bending_length_m"],
               "c_base_mm": 1000 * a["base_bending_length_m"], "verdict_before": b.get("verdict"),
               "verdict_after": a["verdict"], "cpu_seconds_before": b.get("cpu_seconds"),
               "cpu_seconds_after": a.get("cpu_seconds")}
        if t["cause"] == "bending_anisotropy":
            row.update(ratio_true=t["params"]["ratio"], ratio_before=b.get("params", {}).get("ratio"),
                       ratio_after=a["params"].get("ratio"), axis_error_before_deg=b.get("axis_error_deg"),
                       axis_error_after_deg=a.get("axis_error_deg"), ratio_error_before=b.get("ratio_error"),
                       ratio_error_after=a.get("ratio_error"))
            if k in diag:
                d = diag[k]
                row.update(captures_over_centred=d["captures_over_centred_same_seeds"],
                           capture_seeds_over_reference_seeds=d["centred_capture_seeds_over_reference_seeds"],
                           interpolated_over_simulated=d["interp_over_sim_base_c"],
                           ratio_final=d["ratio_twin_recorded"], ratio_final_se=d["ratio_twin_recorded_se"],
                           ratio_error_final=d["ratio_twin_recorded"] / t["params"]["ratio"] - 1.0,
                           placement_rms_mm=d["placement_rms_mm"],
                           mean_radius_aniso_minus_iso_mm=d["mean_radius_aniso_minus_iso_mm"])
        rows.append(row)
    an = [r for r in rows if r["truth"] == "bending_anisotropy" and r.get("ratio_error_after") is not None]
    med = lambda xs: float(np.median(xs)) if xs else None
    summ = {"anisotropy_cases": len(an),
            "ratio_error_before_median": med([r["ratio_error_before"] for r in an]),
            "ratio_error_after_median": med([r["ratio_error_after"] for r in an]),
            "ratio_error_before_max_abs": max((abs(r["ratio_error_before"]) for r in an), default=None),
            "ratio_error_after_max_abs": max((abs(r["ratio_error_after"]) for r in an), default=None),
            "ratio_error_final_median": med([r["ratio_error_final"] for r in an if "ratio_error_final" in r]),
            "ratio_error_final_max_abs": max((abs(r["ratio_error_final"]) for r in an if "ratio_error_final" in r),
                                             default=None),
            "verdicts_changed": [r["case"] for r in rows if r["verdict_before"] != r["verdict_after"]],
            "none_cases": sum(r["truth"] == "none" for r in rows),
            "none_cases_not_none_after": [r["case"] for r in rows if r["truth"] == "none" and r["verdict_after"] != "none"]}
    atomic_write_text(Path(args.table[0]), json.dumps({"seed": args.seed, "summary": summ, "rows": rows}, indent=1,
                                                      default=str))
    f = lambda x, fmt="%.2f": "-" if x is None else fmt % x
    lines = ["# The anisotropy ratio's low bias: centred curve (before) against twins at the placements (after)", "",
             f"Seed-{args.seed} table (design {args.design}, 6 captures, 10 mm), the 8 anisotropy and 8 `none` cases. "
             "Before: the committed table (`discover_confusion.json`, centred response curve). After: the same cases "
             "rerun with `pipeline.TWIN_RATIO` (the ratio re-fitted on anisotropic twins at the captures' measured "
             "placements, axis kept). Generated by `python -m sim.discovery.ratio_bias --table ...`.", "",
             "`after (pipeline)`: the confusion rerun through `discover_captures` with the twins' first version (seeds "
             "`seeds[u % 3]`, as the profile twins); `final`: the committed version (a seed of its own per unit, "
             "`anisotropy_twins.unit_seed`) on the recorded cases (`twin_estimate_on_record`: the same function the "
             "pipeline calls, on the recorded selection inputs; the first version reproduced the pipeline's ratios to "
             "all digits this way), with its jackknife SE.", "",
             "| case | c true / base mm | ratio true | before | error | after (pipeline) | error | final ± SE | error | "
             "axis err before / after deg | "
             "captures / centred c_2 | capture / ref seeds | interp / sim | placements rms mm | cpu s before / after |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in an:
        lines.append(f"| {r['case']} | {r['c_true_mm']:.1f} / {r['c_base_mm']:.1f} | {r['ratio_true']:.2f} | "
                     f"{f(r['ratio_before'])} | {100 * r['ratio_error_before']:+.1f} % | {f(r['ratio_after'])} | "
                     f"{100 * r['ratio_error_after']:+.1f} % | {f(r.get('ratio_final'))} ± {f(r.get('ratio_final_se'))} | "
                     f"{f(100 * r['ratio_error_final'] if 'ratio_error_final' in r else None, '%+.1f')} % | "
                     f"{f(r['axis_error_before_deg'], '%+.1f')} / "
                     f"{f(r['axis_error_after_deg'], '%+.1f')} | {f(r.get('captures_over_centred'), '%.3f')} | "
                     f"{f(r.get('capture_seeds_over_reference_seeds'), '%.3f')} | "
                     f"{f(r.get('interpolated_over_simulated'), '%.3f')} | {f(r.get('placement_rms_mm'))} | "
                     f"{f(r['cpu_seconds_before'], '%.0f')} / {f(r['cpu_seconds_after'], '%.0f')} |")
    lines += ["", f"Ratio error median {100 * summ['ratio_error_before_median']:+.1f} % before, "
              f"{100 * summ['ratio_error_after_median']:+.1f} % after; largest |error| "
              f"{100 * summ['ratio_error_before_max_abs']:.1f} % before, {100 * summ['ratio_error_after_max_abs']:.1f} % after"
              + (f"; final: median {100 * summ['ratio_error_final_median']:+.1f} %, largest |error| "
                 f"{100 * summ['ratio_error_final_max_abs']:.1f} %." if summ["ratio_error_final_median"] is not None else "."),
              "", "Columns of the diagnosis (amplitudes: least-squares amplitude of one 2nd-harmonic profile on another, "
              "turned to the truth's axis): `captures / centred c_2`, the captures against the same drapes (seeds, laying "
              "angles) re-draped centred (the placement jitter's effect); `capture / ref seeds`, the truth's centred "
              "response with the captures' seeds against the reference seeds' (the seed draw); `interp / sim`, the "
              "centred curve interpolated at the true ratio against a drape simulated there (the interpolation).", "",
              "| case | truth | verdict before | verdict after | cpu s before / after |", "|---|---|---|---|---|"]
    for r in rows:
        if r["truth"] == "none":
            lines.append(f"| {r['case']} | none | {r['verdict_before']} | {r['verdict_after']} | "
                         f"{f(r['cpu_seconds_before'], '%.0f')} / {f(r['cpu_seconds_after'], '%.0f')} |")
    lines += ["", f"Verdicts changed: {summ['verdicts_changed'] or 'none'}; `none` cases named a cause after: "
              f"{summ['none_cases_not_none_after'] or 'none'} (of {summ['none_cases']})."]
    if args.soft:
        soft = json.loads(Path(args.soft).read_text())["rows"]
        lines += ["", "## Soft fabrics (c 12-16 mm): seeds 2030 and 2031, current model, final version through the pipeline",
                  "", "| seed | case | c true / base mm | ratio true | before | error | final ± SE | error | cpu s |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['seed']} | {r['case']} | {r['c_true_mm']:.1f} / {r['c_base_mm']:.1f} | {r['ratio_true']:.2f} | "
                  f"{r['ratio_before']:.2f} | {100 * r['ratio_error_before']:+.1f} % | {r['ratio_final']:.2f} ± "
                  f"{r['ratio_final_se']:.2f} | {100 * r['ratio_error_final']:+.1f} % | {r['cpu_seconds']:.0f} |" for r in soft]
    atomic_write_text(Path(args.table[1]), "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
