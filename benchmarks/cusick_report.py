"""Measure all 480 real Cusick captures (../shared/data/cusick_bdp) and write the validation report.

    nice .venv/bin/python benchmarks/cusick_report.py [--data DIR] [--out benchmarks/results] [--every K]

Writes ``cusick_measure.json`` (every capture and every fabric), ``cusick_measure.md`` (tables) and
``cusick_measure.png`` (plots). Per capture: DC from the mesh's projected shadow (exact polygon union,
and the fast raster that ``workbench measure`` uses), DC from the reconstructed surface (Fourier levels +
Bezier surface), nodes, order, drape height and the area check. Also: the kezif sections (6 nodes,
49,681 mm^2) and a check of the hem continuation of section-only measurement on the real meshes.
Progress goes to stderr; ``--every K`` measures every K-th capture (a quick look).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from scanner_io.atomic import atomic_write, atomic_write_json, atomic_write_text  # noqa: E402
from scanner_io.measure import analyse_mesh, analyse_sections, summarise  # noqa: E402
from scanner_io.meshio import SampleMeta, load_sample_set  # noqa: E402
from scanner_io.metrics import drape_coefficient, shadow_area_mesh  # noqa: E402
from scanner_io.sections import slice_levels  # noqa: E402
from scanner_io.surface import readable  # noqa: E402

KEZIF_LEVELS = [-0.015, -0.0183, -0.0217, -0.025]
KEZIF_AREA_MM2 = 49681.0


def measure_fabric(path: Path, every: int, log) -> list[dict]:
    ss = load_sample_set(path)
    rows = []
    for k, cap in enumerate(ss.captures):
        if k % every:
            continue
        a = analyse_mesh(cap.mesh, ss.meta, name=cap.name, check=False)
        exact = drape_coefficient(shadow_area_mesh(cap.mesh, "exact"))
        d = a.to_dict()
        parts = cap.name.replace(".obj", "").split("_")
        rows.append({
            "name": cap.name, "fabric": int(parts[1]), "sample": int(parts[3]), "capture": int(parts[5]),
            "vertices": int(len(cap.mesh.vertices)),
            "dc_mesh_exact": exact, "dc_mesh_raster": a.dc_mesh, "dc_surface": a.dc_surface,
            "dc_agreement_points": a.dc_surface - exact, "raster_error_points": a.dc_mesh - exact,
            "dc_percent": exact, "nodes": d["nodes"], "order": d["order"],
            "drape_height_mm": d["drape_height_mm"], "hem_top_mm": 1000 * d["hem_top_z_m"],
            "area_ratio_mesh": d["area_ratio_mesh"], "mean_node_amplitude_mm": d["mean_node_amplitude_mm"],
            "mean_node_severity": d["mean_node_severity"], "measure_seconds": d["seconds"],
        })
        log(f"{cap.name}: DC {exact:.2f} % (surface {a.dc_surface:+.2f} - mesh = {a.dc_surface - exact:+.3f}), "
            f"{d['nodes']} nodes")
    return rows


def fabric_summary(rows: list[dict]) -> dict:
    s = summarise(rows)
    agree = np.abs([r["dc_agreement_points"] for r in rows])
    raster = np.abs([r["raster_error_points"] for r in rows])
    within = []
    for sample in sorted({r["sample"] for r in rows}):
        vals = [r["dc_percent"] for r in rows if r["sample"] == sample]
        if len(vals) > 1:
            within.append(np.std(vals, ddof=1))
    s.update({
        "agreement_max_abs_points": float(agree.max()), "agreement_mean_points": float(np.mean([r["dc_agreement_points"] for r in rows])),
        "agreement_fraction_within_0p5": float(np.mean(agree <= 0.5)),
        "raster_max_abs_error_points": float(raster.max()),
        "within_specimen_dc_sd": float(np.mean(within)) if within else None,
        "area_ratio_mesh_mean": float(np.mean([r["area_ratio_mesh"] for r in rows])),
        "drape_height_mm_mean": float(np.mean([r["drape_height_mm"] for r in rows])),
        "order_range": [int(min(r["order"] for r in rows)), int(max(r["order"] for r in rows))],
    })
    return s


def kezif_check(data: Path) -> dict:
    table = np.loadtxt(data / "kezif_sections.csv", delimiter=",", skiprows=1)
    sections = [(table[:, 0], table[:, j] / 1000.0) for j in range(1, 5)]
    a = analyse_sections(KEZIF_LEVELS, sections, SampleMeta(), name="kezif").to_dict()
    b = analyse_sections(KEZIF_LEVELS, sections, SampleMeta(), name="kezif", extrapolate_hem=False).to_dict()
    return {"nodes": a["nodes"], "shadow_area_mm2": a["shadow_area_mm2"], "reported_mm2": KEZIF_AREA_MM2,
            "relative_error": a["shadow_area_mm2"] / KEZIF_AREA_MM2 - 1,
            "hem_extrapolated_to_z_m": a["hem_extrapolated_to_z_m"],
            "lowest_level_only_mm2": b["shadow_area_mm2"], "order": a["order"]}


def hem_continuation_check(data: Path, every: int, log) -> dict:
    """Section-only measurement on the real meshes at the kezif levels (15-25 mm below the top), where
    those levels are closed: the shadow from the continued surface vs the mesh's exact shadow."""
    errors = []
    for path in sorted((data / "cusick_bdp").glob("fabric_*.npz")):
        ss = load_sample_set(path, check=False)
        for cap in ss.captures[:: max(every, 4)]:
            secs = slice_levels(cap.mesh, KEZIF_LEVELS, curtain=False)
            if not all(s.closed for s in secs):
                continue
            a = analyse_sections(KEZIF_LEVELS, [(s.phi, s.r) for s in secs], ss.meta)
            truth = shadow_area_mesh(cap.mesh, "exact")
            errors.append({"name": cap.name, "relative_error": float(polar(a) / truth - 1)})
        log(f"hem continuation check: {path.name} done ({len(errors)} usable captures so far)")
    rel = np.array([e["relative_error"] for e in errors])
    return {"captures": len(errors), "mean_relative_error": float(rel.mean()) if len(rel) else None,
            "max_abs_relative_error": float(np.abs(rel).max()) if len(rel) else None,
            "fraction_within_3pct": float(np.mean(np.abs(rel) <= 0.03)) if len(rel) else None, "per_capture": errors}


def polar(analysis) -> float:
    from scanner_io.metrics import polar_area
    return polar_area(analysis.envelope_r)


def _fmt(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def write_markdown(path: Path, report: dict, png: str) -> None:
    lines = ["# Cusick drape measurement over the real captures", "",
             f"Generated by `benchmarks/cusick_report.py` on {report['generated']} ({report['seconds']:.0f} s). "
             "Data: ../shared/data/cusick_bdp (Gong, Mao and Wang, CVPR 2024). DC from the exact union of the "
             "mesh's projected triangles; agreement = DC(reconstructed surface) - DC(mesh shadow).", "",
             "| fabric | captures | DC mean % | DC SD | within-specimen SD | nodes (count: captures) | "
             "DC by nodes | agreement max abs | within 0.5 | raster max err | area ratio | order |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for fab, s in report["fabrics"].items():
        nodes = ", ".join(f"{k}: {v}" for k, v in s["nodes_counts"].items())
        by = ", ".join(f"{k}: {v['dc_percent_mean']:.1f}" for k, v in s["dc_by_nodes"].items())
        lines.append(f"| {fab} | {s['captures']} | {s['dc_percent_mean']:.1f} | {s['dc_percent_sd']:.2f} | "
                     f"{_fmt(s['within_specimen_dc_sd'])} | {nodes} | {by} | {s['agreement_max_abs_points']:.3f} | "
                     f"{100 * s['agreement_fraction_within_0p5']:.0f} % | {s['raster_max_abs_error_points']:.3f} | "
                     f"{s['area_ratio_mesh_mean']:.3f} | {s['order_range'][0]}-{s['order_range'][1]} |")
    t = report["total"]
    lines += ["", f"**All captures: {t['captures']}; mesh-vs-surface DC agreement within 0.5 points for "
              f"{100 * t['fraction_within_0p5']:.1f} % (goal >= 95 %); max |difference| {t['max_abs_points']:.3f}, "
              f"mean difference {t['mean_points']:+.3f} points. Raster shadow vs exact union: max |error| "
              f"{t['raster_max_abs_error_points']:.3f} points.**", ""]
    k = report["kezif"]
    lines += ["## kezif sections (4 levels, 15-25 mm below the top)", "",
              f"- nodes: {k['nodes']} (reported: 6)",
              f"- shadow area: {k['shadow_area_mm2']:.0f} mm^2 vs reported {k['reported_mm2']:.0f} mm^2 "
              f"({100 * k['relative_error']:+.1f} %; goal within 3 %); hem continued to z = "
              f"{1000 * k['hem_extrapolated_to_z_m']:.1f} mm",
              f"- the lowest level alone would give {k['lowest_level_only_mm2']:.0f} mm^2 "
              f"({100 * (k['lowest_level_only_mm2'] / k['reported_mm2'] - 1):+.1f} %)", ""]
    h = report["hem_continuation_check"]
    if h["captures"]:
        lines += ["## Hem continuation on the real meshes (sections at the kezif levels only)", "",
                  f"{h['captures']} captures whose 15-25 mm levels are closed: shadow from the continued surface vs "
                  f"the mesh's exact shadow, mean {100 * h['mean_relative_error']:+.2f} %, max |error| "
                  f"{100 * h['max_abs_relative_error']:.2f} %, within 3 %: {100 * h['fraction_within_3pct']:.0f} %.", ""]
    lines += [f"![plots]({png})", ""]
    atomic_write_text(path, "\n".join(lines))


def write_plot(path: Path, rows: list[dict], fabrics: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    ax = axes[0, 0]
    fabs = sorted({r["fabric"] for r in rows})
    for f in fabs:
        dc = [r["dc_percent"] for r in rows if r["fabric"] == f]
        ax.scatter(np.full(len(dc), f) + np.random.default_rng(f).uniform(-0.15, 0.15, len(dc)), dc, s=6)
        ax.errorbar(f + 0.3, np.mean(dc), yerr=np.std(dc, ddof=1), fmt="ks", ms=3)
    ax.set_xlabel("fabric")
    ax.set_ylabel("DC (%)")
    ax.set_title("DC per capture (dots), mean +- SD (squares)")
    ax = axes[0, 1]
    all_nodes = sorted({r["nodes"] for r in rows})
    grid = np.array([[sum(1 for r in rows if r["fabric"] == f and r["nodes"] == n) for f in fabs] for n in all_nodes])
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="Blues",
                   extent=[fabs[0] - 0.5, fabs[-1] + 0.5, all_nodes[0] - 0.5, all_nodes[-1] + 0.5])
    fig.colorbar(im, ax=ax, label="captures")
    ax.set_xlabel("fabric")
    ax.set_ylabel("nodes")
    ax.set_title("node-count distribution per fabric")
    ax = axes[1, 0]
    agree = np.array([r["dc_agreement_points"] for r in rows])
    ax.hist(agree, bins=60)
    for x in (-0.5, 0.5):
        ax.axvline(x, color="r", ls="--")
    ax.set_xlabel("DC(surface) - DC(mesh shadow) (points)")
    ax.set_title(f"agreement: {100 * np.mean(np.abs(agree) <= 0.5):.1f} % within 0.5 points")
    ax = axes[1, 1]
    ax.scatter([r["dc_mesh_exact"] for r in rows], [r["dc_surface"] for r in rows], s=5)
    lim = [0, 100]
    ax.plot(lim, lim, "k-", lw=0.5)
    ax.set_xlabel("DC from mesh shadow (%)")
    ax.set_ylabel("DC from reconstructed surface (%)")
    ax.set_xlim(10, 85)
    ax.set_ylim(10, 85)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=90))
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--every", type=int, default=1, help="measure every K-th capture (1 = all)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()

    def log(msg):
        sys.stderr.write(f"[{time.perf_counter() - t0:6.0f} s] {msg}\n")
        sys.stderr.flush()

    rows = []
    for path in sorted((args.data / "cusick_bdp").glob("fabric_*.npz")):
        rows += measure_fabric(path, args.every, log)
    fabrics = {str(f): fabric_summary([r for r in rows if r["fabric"] == f]) for f in sorted({r["fabric"] for r in rows})}
    agree = np.abs([r["dc_agreement_points"] for r in rows])
    report = {
        "generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "total": {"captures": len(rows), "fraction_within_0p5": float(np.mean(agree <= 0.5)),
                  "max_abs_points": float(agree.max()),
                  "mean_points": float(np.mean([r["dc_agreement_points"] for r in rows])),
                  "raster_max_abs_error_points": float(np.max(np.abs([r["raster_error_points"] for r in rows])))},
        "fabrics": fabrics,
        "kezif": kezif_check(args.data),
        "hem_continuation_check": hem_continuation_check(args.data, args.every, log),
        "captures": rows,
    }
    report["seconds"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.every == 1 else f"_every{args.every}"
    atomic_write_json(args.out / f"cusick_measure{suffix}.json", report)
    write_markdown(args.out / f"cusick_measure{suffix}.md", report, f"cusick_measure{suffix}.png")
    write_plot(args.out / f"cusick_measure{suffix}.png", rows, fabrics)
    for ext in ("json", "md", "png"):
        readable(args.out / f"cusick_measure{suffix}.{ext}")
    log(f"done: {len(rows)} captures, agreement within 0.5 for {100 * report['total']['fraction_within_0p5']:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
