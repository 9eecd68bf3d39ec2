"""``workbench scan`` end to end on real drapes: the product's own command, not the library.

Each drape of the shared cusick_bdp data is exported as PLY, scanned by ``workbench scan --out DIR
--drape-mesh MESH`` in a subprocess (virtual rig, default level plan: the hem pre-pass, 20 levels, PGM
frames, 2880 curtain bins), and compared with the mesh: DC against the mesh's own shadow, node count
against the mesh's, and the section rms of the merged stripe points against the exact mesh slice (median
over the levels that hold cloth). CPU time of the scan subprocess, wall time and the load average are
recorded beside each row.

    python -m workbench.bench.scan_cli [--scale F] [--level-plan hem|rig] [--drapes 5:0,8:0,1:0]
                                       --json OUT.json [--md OUT.md] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.bench.scan import load_capture, section_errors

REPO = Path(__file__).resolve().parents[2]
DRAPES = ((5, 0), (8, 0), (1, 0))


def _say(msg: str) -> None:
    sys.stderr.write(f"[scan cli] {msg}\n")
    sys.stderr.flush()


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def scan_drape(fabric: int, capture: int, work: Path, scale: float, level_plan: str | None) -> dict:
    """Export one drape, scan it with the CLI, compare the scan with the mesh."""
    from scanner_io.measure import analyse_mesh
    from scanner_io.meshio import load_mesh

    mesh_path = work / f"fabric{fabric:02d}_c{capture}.ply"
    load_capture(fabric, capture).export(str(mesh_path))
    mesh = load_mesh(mesh_path)         # what the virtual cameras photograph
    ref = analyse_mesh(mesh)
    out = work / f"scan_fabric{fabric:02d}_c{capture}"
    cmd = [sys.executable, "-m", "workbench", "scan", "--out", str(out), "--drape-mesh", str(mesh_path),
           "--catalogue", str(work / "catalogue.sqlite"), "--quiet", "--json", str(work / f"{out.name}.json")]
    if scale != 1.0:
        cmd += ["--scale", str(scale)]
    if level_plan:
        cmd += ["--level-plan", level_plan]
    load = os.getloadavg()
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"workbench scan failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    record = json.loads((out / "scan.json").read_text())
    cap = metrics["captures"][0]
    levels = section_errors(out, mesh)
    pre = record.get("prepass") or {}
    row = {"fabric": fabric, "capture": capture, "command": " ".join(["workbench", *cmd[3:]]),
           "resolution_px": record["rig"]["cameras"][0]["resolution"] if "cameras" in record["rig"] else None,
           "level_plan": record.get("level_plan"), "curtain_bins": metrics["scan"].get("curtain_bins"),
           "frame_format": record.get("frame_format"), "levels_scanned": len(record["levels"]),
           "levels_z_m": [lv["z_m"] for lv in record["levels"]],
           "prepass": dict({k: pre.get(k) for k in ("hem_low_z_m", "full_coverage_z_m", "preview_px", "seconds")},
                           heights=len(pre.get("heights_z_m", []))) if pre else None,
           "mesh_z_min_m": float(mesh.vertices[:, 2].min()),
           "section_rms_mm_median": float(np.median([lv["rms_mm"] for lv in levels])),
           "section_rms_mm_max": float(np.max([lv["rms_mm"] for lv in levels])),
           "dc_percent": cap["dc_percent"], "dc_percent_mesh": ref.dc_mesh, "dc_error": cap["dc_percent"] - ref.dc_mesh,
           "nodes": cap["nodes"], "nodes_mesh": len(ref.nodes), "levels": levels,
           "scan_cpu_s": cpu, "scan_wall_s": wall, "load_average_at_start": list(load),
           "process_cpu_s": metrics["scan"]["cpu_seconds"], "warnings": metrics["scan"]["warnings"]}
    _say(f"fabric {fabric} capture {capture}: DC {row['dc_percent']:.2f} vs {ref.dc_mesh:.2f} "
         f"({row['dc_error']:+.2f}), nodes {row['nodes']} / {row['nodes_mesh']}, section rms "
         f"{row['section_rms_mm_median']:.3f} mm, {row['levels_scanned']} levels; {cpu:.0f} s CPU, {wall:.0f} s wall")
    return row


def _prepass_cell(row: dict) -> str:
    pre = row.get("prepass")
    if not pre:
        return "-"
    return f"{pre['heights']}, {pre['seconds']['cpu']:.1f} / {pre['seconds']['wall']:.0f}"


def _table(rows: list[dict]) -> list[str]:
    lines = ["| drape | levels (plan, bins) | hem found / mesh lowest (mm) | pre-pass heights, CPU / wall (s) "
             "| section rms median / worst (mm) | DC scan | DC mesh | DC error | nodes scan / mesh "
             "| scan CPU / wall (s) | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        hem = r["prepass"]["hem_low_z_m"] if r["prepass"] else None
        lines.append(
            f"| fabric {r['fabric']:02d} capture {r['capture']} | {r['levels_scanned']} ({r['level_plan']}, "
            f"{r['curtain_bins']}) | {'-' if hem is None else f'{1000 * hem:.1f}'} / {1000 * r['mesh_z_min_m']:.1f} | "
            f"{_prepass_cell(r)} | "
            f"{r['section_rms_mm_median']:.3f} / {r['section_rms_mm_max']:.3f} | {r['dc_percent']:.2f} | "
            f"{r['dc_percent_mesh']:.2f} | {r['dc_error']:+.2f} | {r['nodes']} / {r['nodes_mesh']} | "
            f"{r['scan_cpu_s']:.0f} / {r['scan_wall_s']:.0f} | {r['load_average_at_start'][0]:.1f} |")
    return lines


def markdown(rows: list[dict], scale: float) -> str:
    res = rows[0].get("resolution_px") if rows else None
    plan = rows[0]["level_plan"] if rows else "hem"
    lines = ["# `workbench scan` end to end on real drapes", "",
             f"The product's command on the virtual rig ({res[0]} x {res[1]} px per camera"
             + ("" if scale == 1.0 else f", i.e. `--scale {scale}` of the command's default 6000 x 4000 px")
             + ", rig noise model, "
             f"lens distortion k1 = -0.1, seed 0), level plan `{plan}` (the default: a pre-pass of preview "
             "frames every 2 mm finds the hem, then 20 levels evenly from -3 mm to the hem's lowest point; "
             "frames stored as PGM; hem curtain on the plan's bins), processed by the same command. DC error: "
             "the scan's dc_percent minus the DC of the mesh's own shadow; nodes against the mesh's "
             "(scanner_io.measure.analyse_mesh); section rms: distance of every merged stripe point to the "
             "exact mesh slice, rms per level, median (and worst) over the levels that hold cloth.", "",
             *_table(rows)]
    within = sum(abs(r["dc_error"]) <= 0.5 for r in rows)
    exact = sum(r["nodes"] == r["nodes_mesh"] for r in rows)
    lines += ["", f"DC within 0.5 points on {within} of {len(rows)}; nodes exact on {exact} of {len(rows)}; "
              f"section rms median at most {max(r['section_rms_mm_median'] for r in rows):.3f} mm.", "",
              "Scan CPU / wall: the whole `workbench scan` subprocess (rendering the virtual frames, pre-pass, "
              "calibration, processing) on the shared 2-core machine; load = 1-minute load average at its start.",
              "", "Reproduce:", "", "```",
              f"python -m workbench.bench.scan_cli --scale {scale} --json benchmarks/results/imaging_cli_accuracy.json "
              "--md benchmarks/results/imaging_cli_accuracy.md", "```", "", "Commands run (one per drape):", ""]
    lines += [f"- `{r['command']}`" for r in rows]
    return "\n".join(lines) + "\n"


def document(doc: dict) -> str:
    """The committed page: the main run, then any extra runs stored beside it in the JSON
    (``higher_resolution``: the same command at a finer --scale; ``rig_plan``: with --level-plan rig)."""
    text = markdown(doc["rows"], doc["scale"])
    extra = doc.get("higher_resolution")
    if extra:
        r0 = extra["rows"][0]
        text += (f"\n## The same command at {r0['resolution_px'][0]} x {r0['resolution_px'][1]} px "
                 f"(`--scale {extra['scale']}`)\n\n" + "\n".join(_table(extra["rows"])) + "\n\n"
                 f"Reproduce: `python -m workbench.bench.scan_cli --scale {extra['scale']} --drapes "
                 + ",".join(f"{r['fabric']}:{r['capture']}" for r in extra["rows"]) + " --json OUT.json`\n")
    rig = doc.get("rig_plan")
    if rig:
        text += ("\n## The same drapes with `--level-plan rig` (the rig's 10 fixed levels, 720 bins: what "
                 "`workbench scan` did before)\n\n" + "\n".join(_table(rig["rows"])) + "\n\n"
                 f"Reproduce: `python -m workbench.bench.scan_cli --scale {rig['scale']} --level-plan rig "
                 "--json OUT.json`\n")
    if extra or rig:
        text += ("\nThe extra sections are separate runs of the commands shown, stored in the same JSON under "
                 "`higher_resolution` and `rig_plan`; `--md-from JSON --md OUT.md` rebuilds this page from it.\n")
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=1.0, help="--scale passed to workbench scan (default 1: 24 MP)")
    ap.add_argument("--level-plan", choices=("hem", "rig"), help="--level-plan (default: the command's own)")
    ap.add_argument("--drapes", default=",".join(f"{f}:{c}" for f, c in DRAPES), help="FABRIC:CAPTURE,...")
    ap.add_argument("--json", required=True)
    ap.add_argument("--md")
    ap.add_argument("--md-from", metavar="JSON", help="only rewrite --md from this JSON (no scans)")
    ap.add_argument("--keep", help="keep the scan folders in this folder (default: a temporary one, removed)")
    args = ap.parse_args(argv)
    if args.md_from:
        Path(args.md).write_text(document(json.loads(Path(args.md_from).read_text())))
        return 0
    drapes = [tuple(int(v) for v in item.split(":")) for item in args.drapes.split(",") if item]
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="drape-scan-cli-"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for fabric, capture in drapes:
            rows.append(scan_drape(fabric, capture, work, args.scale, args.level_plan))
            # write as we go: a long run that is stopped keeps the rows it finished
            Path(args.json).write_text(json.dumps({"scale": args.scale, "rows": rows}, indent=1))
            if args.md:
                Path(args.md).write_text(markdown(rows, args.scale))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
