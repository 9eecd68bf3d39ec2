"""Confusion table of discovery over generated cases (issue 5's acceptance measure).

Each case (seeded) draws a truth (:func:`sim.discovery.synthetic.draw_truth`), simulates its captures,
measures them at the fit levels and hands ONLY the captures and their meta to
:func:`sim.discovery.pipeline.discover_captures`; the truth is compared afterwards.

Run: ``python -m sim.discovery.confusion OUT.json OUT.md --cases 40 --captures 6 --seed 0``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np


EVALUATED_CAUSES = ("none", "bending_anisotropy", "off_centre", "bias_shear_softness", "nonlinear_bending")
CAUSE_THRESHOLDS = ("bending_anisotropy", "off_centre", "bias_shear_softness", "nonlinear_bending")
NOT_EVALUATED_CAUSES = ()  # every catalogue cause is evaluated now; kept for --extra-cases


def design(index: int, causes=EVALUATED_CAUSES) -> dict:
    """The stratum of case ``index``: the cause cycles, then weak/strong magnitude, then soft/stiff fabric,
    so that every 12 cases cover every (cause, magnitude bin, stiffness bin); values are drawn inside."""
    from sim.discovery.synthetic import BENDING_LENGTH_RANGE_M, SOFT_STIFF_SPLIT_M

    n = len(causes)
    strong = (index // n) % 2 == 1
    stiff = (index // (2 * n)) % 2 == 1
    c_range = (SOFT_STIFF_SPLIT_M, BENDING_LENGTH_RANGE_M[1]) if stiff else (BENDING_LENGTH_RANGE_M[0], SOFT_STIFF_SPLIT_M)
    return {"cause": causes[index % n], "strength_range": (0.5, 1.0) if strong else (0.0, 0.5),
            "bending_length_range_m": c_range, "magnitude_bin": "strong" if strong else "weak",
            "stiffness_bin": "stiff" if stiff else "soft"}


def case_truth(index: int, seed: int, causes=EVALUATED_CAUSES, generator_design: str | None = None):
    """``(stratum, truth, sample_seed)`` of case ``index`` of the table of generator ``seed``: no simulation,
    so the truth (and, through the sample seed, every capture's placement jitter) of a committed row can be
    reproduced exactly (:mod:`sim.discovery.detectability` uses it). ``generator_design``: the magnitude
    ranges (:data:`sim.discovery.synthetic.DESIGNS`; tables up to seed 2029 are "v1"), default the current."""
    from sim.discovery.synthetic import DEFAULT_DESIGN, draw_truth

    rng = np.random.default_rng([seed, index])
    stratum = design(index, causes)
    truth = draw_truth(rng, causes=(stratum["cause"],), strength=float(rng.uniform(*stratum["strength_range"])),
                       bending_length_range_m=stratum["bending_length_range_m"],
                       design=generator_design or DEFAULT_DESIGN)
    return stratum, truth, int(rng.integers(2**31))


def table_design(meta: dict) -> str:
    """The generator design of a table from its meta (tables written before designs existed are "v1")."""
    return meta.get("design", "v1")


def run_case(index: int, seed: int, n_captures: int, spacing: float = 0.01, causes=EVALUATED_CAUSES,
             generator_design: str | None = None) -> dict:
    stratum, truth, sample_seed = case_truth(index, seed, causes, generator_design)
    row = run_truth(truth, sample_seed, seed, n_captures, spacing)
    row["case"] = index
    row["stratum"] = {k: stratum[k] for k in ("magnitude_bin", "stiffness_bin")}
    return row


def run_truth(truth, sample_seed: int, seed: int, n_captures: int, spacing: float = 0.01) -> dict:
    """Simulate the captures of ``truth``, hand ONLY the captures and their meta to discovery, and compare its
    verdict with the truth afterwards: one row of a confusion table (without case index and stratum)."""
    from scanner_io.meshio import SampleMeta
    from sim.discovery.pipeline import discover_captures
    from sim.discovery.placement import measure_placed_capture
    from sim.discovery.response import SimSettings
    from sim.discovery.synthetic import make_sample_set

    t0 = time.perf_counter()
    meshes, meta = make_sample_set(truth, n_captures=n_captures, seed=sample_seed, spacing=spacing)
    captures = [measure_placed_capture(mesh, meta, f"capture_{k}") for k, mesh in enumerate(meshes)]
    t1 = time.perf_counter()
    result = discover_captures(captures, SampleMeta(warp_angle_deg=meta.warp_angle_deg),
                               seeds=[seed * 1000 + k for k in range(3)], settings=SimSettings(spacing=spacing))
    v = result["verdict"]
    row = {"truth": truth.to_dict(), "verdict": v["cause"], "params": v.get("params", {}),
           "also_significant": v.get("also_significant", []), "gain": v.get("gain"),
           "correct": v["cause"] == truth.cause, "generate_seconds": t1 - t0,
           "discover_seconds": result["seconds"], "base_bending_length_m": result["baseline"]["bending_length_m"],
           "base_refinement": result["baseline"].get("bending_length_refinement"),
           "repeatable_significant": result["repeatable_residual"]["significant"],
           "candidates": [{k: c[k] for k in ("cause", "params", "gain", "signature_p", "significant")}
                          for c in result["candidates"]],
           "placements_mm": [[1000 * x for x in c["placement_offset_m"]] for c in captures],
           # the scalars behind each candidate's decision (held-out errors, penalised gains, test statistics) and
           # the profile null's fit: what a diagnosis of a miss needs (sim.discovery.detectability)
           "candidates_detail": [{k: x for k, x in c.items() if k != "_full" and not isinstance(x, (list, dict))}
                                 for c in result["candidates"]],
           "profile_null": {k: x for k, x in result["baseline"].get("profile", {}).items()
                            if not isinstance(x, (list, dict))},
           # is the base model within the noise (the `none` verdict needs it: profile.base_misfit_test)
           "base_misfit": {k: x for k, x in result["baseline"].get("profile", {}).get("misfit_test", {}).items()
                           if not isinstance(x, (list, dict, str))}}
    if truth.cause == "bending_anisotropy" and v["cause"] == truth.cause:
        row["ratio_error"] = v["params"]["ratio"] / truth.params["ratio"] - 1.0
        d = (v["params"]["axis_deg"] - truth.params["axis_deg"] + 90.0) % 180.0 - 90.0
        row["axis_error_deg"] = d
    if truth.cause in ("nonlinear_bending", "bias_shear_softness") and v["cause"] == truth.cause:
        name = "softening" if truth.cause == "nonlinear_bending" else "shear_ratio"
        row["param_error"] = v["params"][name] - truth.params[name]
    if truth.cause == "off_centre" and v["cause"] == truth.cause:
        row["offset_error_mm"] = math.hypot(v["params"]["dx_mm"] - truth.params["dx_mm"],
                                            v["params"]["dy_mm"] - truth.params["dy_mm"])
    return row


def magnitude(truth: dict) -> float:
    p = truth["params"]
    if truth["cause"] == "bending_anisotropy":
        return p["ratio"]
    if truth["cause"] == "off_centre":
        return math.hypot(p["dx_mm"], p["dy_mm"])
    if truth["cause"] == "bias_shear_softness":
        return p["shear_ratio"]
    if truth["cause"] == "nonlinear_bending":
        return p["softening"]
    return 0.0


def _fmt_row(r: dict) -> str:
    err = ("ratio %+.0f %%, axis %+.1f deg" % (100 * r["ratio_error"], r["axis_error_deg"]) if "ratio_error" in r
           else "%.2f mm" % r["offset_error_mm"] if "offset_error_mm" in r
           else "%+.2f" % r["param_error"] if "param_error" in r else "")
    params = ", ".join(f"{k} {v:.2f}" for k, v in r["params"].items())
    also = ", ".join(r.get("also_significant", []))
    st = r.get("stratum", {})
    return (f"| {r['case']} | {r['truth']['cause']} | {magnitude(r['truth']):.2f} | {st.get('magnitude_bin', '')} | "
            f"{1000 * r['truth']['bending_length_m']:.1f} | {st.get('stiffness_bin', '')} | {r['verdict']} | {params} | "
            f"{also} | {err} | {r['discover_seconds']:.0f} | {r.get('cpu_seconds', float('nan')):.0f} |")


def _num(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def summary(rows: list) -> dict:
    """The issue's goals measured on ``rows`` (evaluated causes only)."""
    ev = [r for r in rows if r.get("evaluated", True)]
    out = {"cases": len(ev), "correct": sum(r["correct"] for r in ev),
           "cause_named_on_none": sum(1 for r in ev if r["truth"]["cause"] == "none" and r["verdict"] != "none")}
    an = [r for r in ev if "ratio_error" in r]
    off = [r for r in ev if "offset_error_mm" in r]
    out["ratio_within_20"] = [sum(abs(r["ratio_error"]) <= 0.2 for r in an), len(an)]
    out["axis_within_15"] = [sum(abs(r["axis_error_deg"]) <= 15 for r in an), len(an)]
    out["offset_within_2mm"] = [sum(r["offset_error_mm"] <= 2.0 for r in off), len(off)]
    prof = [r for r in ev if "param_error" in r]
    out["profile_param_errors"] = {c: sorted(round(r["param_error"], 3) for r in prof if r["truth"]["cause"] == c)
                                   for c in ("nonlinear_bending", "bias_shear_softness")}
    for cause in ("bending_anisotropy", "off_centre", "bias_shear_softness", "nonlinear_bending"):
        hit = [magnitude(r["truth"]) for r in ev if r["truth"]["cause"] == cause and r["correct"]]
        miss = [magnitude(r["truth"]) for r in ev if r["truth"]["cause"] == cause and not r["correct"]]
        # the weakest effect detected (for shear softness the LARGEST shear_ratio, 1 being no effect)
        weakest = max if cause == "bias_shear_softness" else min
        out[f"{cause}_smallest_detected"] = weakest(hit) if hit else None
        out[f"{cause}_largest_missed"] = max(miss) if miss else None
        out[f"{cause}_missed"] = sorted(miss)
    secs = sorted(r["discover_seconds"] for r in ev)
    cpu = sorted(r.get("cpu_seconds", math.nan) for r in ev)
    out["discover_seconds_median"], out["discover_seconds_max"] = secs[len(secs) // 2], secs[-1]
    out["cpu_seconds_median"], out["cpu_seconds_max"] = cpu[len(cpu) // 2], cpu[-1]
    by = {}
    for r in ev:
        for key in ("magnitude_bin", "stiffness_bin"):
            b = r.get("stratum", {}).get(key)
            if b:
                hit = by.setdefault(b, [0, 0])
                hit[0] += r["correct"]
                hit[1] += 1
    out["by_bin"] = by
    # cases of a (cause, stiffness) class in which the method detects some plausible magnitude at least half the
    # time (synthetic.DETECTION_THRESHOLD), and the others (shear at stiff c, softening): what the score means
    from sim.discovery.synthetic import identifiable

    ident = [r for r in ev if r["truth"]["cause"] not in CAUSE_THRESHOLDS
             or identifiable(r["truth"]["cause"], r["truth"]["bending_length_m"])]
    out["identifiable"] = [sum(r["correct"] for r in ident), len(ident)]
    ident_ids = {id(r) for r in ident}
    out["not_identifiable"] = [sum(r["correct"] for r in ev if id(r) not in ident_ids), len(ev) - len(ident)]
    out["secondary_named"] = sum(1 for r in ev if r.get("also_significant"))
    return out


def markdown(rows: list, meta: dict) -> str:
    ev = [r for r in rows if r.get("evaluated", True)]
    extra = [r for r in rows if not r.get("evaluated", True)]
    causes = sorted({r["truth"]["cause"] for r in ev} | {r["verdict"] for r in ev})
    lines = ["# Discovery confusion table (generated cases)", "",
             f"Generated by `python -m sim.discovery.confusion` ({len(ev)} cases of the evaluated causes + "
             f"{len(extra)} of the not-evaluated ones, {meta['captures']} captures each, spacing "
             f"{1000 * meta['spacing']:.0f} mm, generator seed {meta['seed']}, design {table_design(meta)}"
             + (", profile features with the free-harmonic rms (--free-rms)" if meta.get("free_rms") else "")
             + ", load average at start "
             f"{meta.get('load_average', '?')}"
             + (f"; run as {meta['shards']} shards merged with --merge, rows by case" if meta.get("shards") else "")
             + "); rows: truth, columns: verdict.", "",
             "| truth \\ verdict | " + " | ".join(causes) + " |", "|---|" + "---|" * len(causes)]
    for t in causes:
        counts = [sum(1 for r in ev if r["truth"]["cause"] == t and r["verdict"] == v) for v in causes]
        if sum(counts):
            lines.append(f"| {t} | " + " | ".join(str(c) for c in counts) + " |")
    s = summary(rows)
    ok = s["correct"]
    lines += ["", f"Correct: {ok}/{s['cases']} ({100 * ok / max(s['cases'], 1):.0f} %). Cause named on a none case: "
              f"{s['cause_named_on_none']}. Cases where a second cause was also significant: {s['secondary_named']}.",
              "", "Correct by stratum: " + ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in sorted(s["by_bin"].items())) + ".",
              "", f"Correct on cases of an identifiable (cause, stiffness) class (none, and those with a measured "
              f"detection threshold, `synthetic.DETECTION_THRESHOLD`): {s['identifiable'][0]}/{s['identifiable'][1]}; "
              f"on the not identifiable ones (shear softness at stiff c, softening): "
              f"{s['not_identifiable'][0]}/{s['not_identifiable'][1]}.",
              "", "| case | truth | magnitude | bin | c mm | fabric | verdict | params | also significant | error | "
              "seconds | cpu s |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [_fmt_row(r) for r in ev]
    if extra:
        lines += ["", "## Causes the method does not evaluate yet (not counted above)", "",
                  "Hidden `bias_shear_softness` / `nonlinear_bending` (shear_ratio / softening as magnitude): what "
                  "discovery says about them. `none` or `unexplained` is the honest answer while they are not in "
                  "the candidate set; naming another cause would be a false discovery.", "",
                  "| case | truth | magnitude | bin | c mm | fabric | verdict | params | also significant | error | "
                  "seconds | cpu s |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        lines += [_fmt_row(r) for r in extra]
    lines += ["", "## Against the issue's goals", "", "| goal | measured |", "|---|---|",
              f"| >= 90 % correct causes | {ok}/{s['cases']} = {100 * ok / max(s['cases'], 1):.0f} % |",
              f"| no cause named on `none` | {s['cause_named_on_none']} named |",
              f"| anisotropy ratio within 20 % | {s['ratio_within_20'][0]}/{s['ratio_within_20'][1]} detected |",
              f"| anisotropy axis within 15 deg | {s['axis_within_15'][0]}/{s['axis_within_15'][1]} detected |",
              f"| offset within 2 mm | {s['offset_within_2mm'][0]}/{s['offset_within_2mm'][1]} detected |",
              f"| smallest detected | ratio {_num(s['bending_anisotropy_smallest_detected'])}, offset "
              f"{_num(s['off_centre_smallest_detected'])} mm (missed: ratios {', '.join('%.2f' % x for x in s['bending_anisotropy_missed']) or '-'}; "
              f"offsets {', '.join('%.2f' % x for x in s['off_centre_missed']) or '-'} mm) |",
              f"| smallest detected (profile causes) | shear_ratio {_num(s['bias_shear_softness_smallest_detected'])} "
              f"(weakest detected, 1 = none; missed: "
              f"{', '.join('%.2f' % x for x in s['bias_shear_softness_missed']) or '-'}); softening "
              f"{_num(s['nonlinear_bending_smallest_detected'])} (missed: "
              f"{', '.join('%.2f' % x for x in s['nonlinear_bending_missed']) or '-'}) |",
              f"| profile-cause parameter errors (fitted - true) | shear_ratio "
              f"{', '.join('%+.2f' % x for x in s['profile_param_errors']['bias_shear_softness']) or '-'}; softening "
              f"{', '.join('%+.2f' % x for x in s['profile_param_errors']['nonlinear_bending']) or '-'} |",
              f"| < 5 min per sample set | discover median {s['discover_seconds_median']:.0f} s, max "
              f"{s['discover_seconds_max']:.0f} s wall; CPU median {s['cpu_seconds_median']:.0f} s, max "
              f"{s['cpu_seconds_max']:.0f} s (generation included in CPU) |"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_out")
    ap.add_argument("md_out")
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--captures", type=int, default=6)
    ap.add_argument("--spacing", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--free-rms", action=argparse.BooleanOptionalAction, default=None,
                    help="the free-harmonic rms per level in the profile features (profile.USE_FREE_RMS, on by "
                         "default since the eighth session); --no-free-rms: the mean radius alone, as the tables of "
                         "seeds 2026-2030")
    ap.add_argument("--design", default=None, help="generator design (magnitude ranges): v2 (default: from the "
                    "measured detection thresholds to strong plausible magnitudes) or v1 (tables of seeds 2026-2029)")
    ap.add_argument("--extra-cases", type=int, default=0,
                    help="cases that hide a cause discovery does not evaluate yet (reported apart)")
    ap.add_argument("--jobs", metavar="START:STOP[:STEP] | I,J,...", default=None,
                    help="run only these cases (a Python slice of the case list, or case indices in the order to run "
                         "them): shards of one table in parallel; an order that alternates the strata leaves a "
                         "cut-off run spanning them")
    ap.add_argument("--merge", nargs="+", metavar="SHARD_JSON",
                    help="write OUT from shard JSONs of the same table (rows by case, first shard wins) and stop")
    args = ap.parse_args(argv)
    import os

    from scanner_io.atomic import atomic_write_text
    from sim.discovery.synthetic import DEFAULT_DESIGN, DESIGNS

    if args.design is not None and args.design not in DESIGNS:
        ap.error(f"--design {args.design}: unknown; known: {', '.join(DESIGNS)}")
    generator_design = args.design or DEFAULT_DESIGN

    if args.merge:
        shards = [json.loads(Path(f).read_text()) for f in args.merge]
        by_case = {}
        for sh in shards:
            for r in sh["rows"]:
                by_case.setdefault(r["case"], r)
        rows = [by_case[k] for k in sorted(by_case)]
        meta = {**shards[0]["meta"], "shards": len(shards),
                "load_average": ", ".join(sh["meta"].get("load_average", "?") for sh in shards)}
        atomic_write_text(Path(args.json_out), json.dumps({"meta": meta, "summary": summary(rows), "rows": rows},
                                                          indent=1, default=str))
        atomic_write_text(Path(args.md_out), markdown(rows, {**meta, "cases": len(rows)}))
        return 0
    from sim.discovery import profile

    free_rms = profile.USE_FREE_RMS if args.free_rms is None else bool(args.free_rms)
    rows = []
    meta = {"cases": args.cases, "captures": args.captures, "spacing": args.spacing, "seed": args.seed,
            "design": generator_design, "free_rms": free_rms, "base_misfit_rule": True, "extra_cases": args.extra_cases,
            "load_average": "%.1f" % os.getloadavg()[0]}
    jobs = [(i, EVALUATED_CAUSES, True) for i in range(args.cases)] + \
           [(args.cases + i, NOT_EVALUATED_CAUSES, False) for i in range(args.extra_cases)]
    if args.jobs:
        if "," in args.jobs:  # an explicit list of case indices, run in that order
            by_index = {j[0]: j for j in jobs}
            jobs = [by_index[int(x)] for x in args.jobs.split(",") if x.strip()]
        else:
            parts = (args.jobs.split(":") + ["", ""])[:3]
            a, b, step = (int(x) if x else None for x in parts)
            jobs = jobs[a:b:step]
    for i, causes, evaluated in jobs:
        t_cpu = time.process_time()
        from unittest import mock

        with mock.patch.object(profile, "USE_FREE_RMS", free_rms):
            rows.append(run_case(i, args.seed, args.captures, args.spacing, causes=causes,
                                 generator_design=generator_design))
        r = rows[-1]
        r["evaluated"], r["cpu_seconds"] = evaluated, time.process_time() - t_cpu
        sys.stderr.write(f"confusion: case {i} truth {r['truth']['cause']} ({magnitude(r['truth']):.2f}) -> "
                         f"{r['verdict']} {r['params']}\n")
        # partial results are written after every case: a long run that is cut off still leaves evidence
        atomic_write_text(Path(args.json_out), json.dumps({"meta": meta, "summary": summary(rows), "rows": rows},
                                                          indent=1, default=str))
        atomic_write_text(Path(args.md_out), markdown(rows, {**meta, "cases": len(rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
