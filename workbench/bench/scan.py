"""``workbench bench scan``: imaging on the virtual rig -- processing time and accuracy.

Timing: a scan of 4 cameras x 10 levels of 24-MP frames (laser-on and laser-off) is rendered once into a
cache folder (``DRAPE_BENCH_CACHE`` or the system temp folder; rendering is not what is timed), then
``process_scan`` is timed by stage: calibration, stripes + plane mapping + merge (PNG decoding included),
and the geometry core (sections, surface, metrics). The stripe stage is also timed on frames already in
memory, as a camera backend hands them over. ``--quick`` uses a quarter of the resolution per side.

Accuracy (the ablation): drapes from the shared cusick_bdp data are scanned at a quarter of the
resolution with the rig's noise and k1 = -0.1 and processed with each calibration method (``paper``,
``improved``, ``improved_nodist``); each reports the section rms error against the exact mesh slice
(median over levels), the DC error against the mesh's own shadow, and the node counts.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _say(msg: str) -> None:
    sys.stderr.write(f"[bench scan] {msg}\n")
    sys.stderr.flush()


def _shared_data() -> Path:
    return Path(os.environ.get("DRAPE_SHARED_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))


def load_capture(fabric: int, capture: int):
    import trimesh

    d = np.load(_shared_data() / "cusick_bdp" / f"fabric_{fabric:02d}.npz")
    v = d["vertices"][d["v_start"][capture]:d["v_start"][capture + 1]].astype(float)
    f = d["faces"][d["f_start"][capture]:d["f_start"][capture + 1]]
    return trimesh.Trimesh(v, f, process=False)


def _cached_scan(mesh, tag: str, scale: float, seed: int, views: int) -> Path:
    from scanner_io.pipeline import render_virtual_scan
    from scanner_io.rig import load_rig

    root = Path(os.environ.get("DRAPE_BENCH_CACHE", Path(tempfile.gettempdir()) / "drape-bench-scan"))
    out = root / f"{tag}_s{scale}_seed{seed}_v{views}"
    if (out / "scan.json").is_file():
        return out
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    _say(f"rendering {out.name} (once; cached for later runs)")
    render_virtual_scan(mesh, out, load_rig().scaled(scale), seed=seed, checker_views=views,
                        progress=lambda m: _say(m))
    _say(f"rendered in {time.perf_counter() - t0:.0f} s")
    return out


def _variant(scan_dir: Path, dest: Path) -> Path:
    """A scan folder sharing ``scan_dir``'s images through links (processing writes only beside them)."""
    from scanner_io import scanfolder as sf

    if dest.exists():
        shutil.rmtree(dest)
    (dest / sf.IMAGES).mkdir(parents=True)
    shutil.copy(scan_dir / sf.SCAN_JSON, dest / sf.SCAN_JSON)
    for p in (scan_dir / sf.IMAGES).iterdir():
        os.symlink(p.resolve(), dest / sf.IMAGES / p.name)
    return dest


def section_errors(scan_dir: Path, mesh) -> list[dict]:
    """Per level: rms / p99 distance (mm) of the merged points to the exact mesh slice, coverages."""
    from scanner_io import scanfolder as sf
    from scanner_io.merge import distance_to_segments
    from scanner_io.sections import slice_mesh

    sec = np.load(scan_dir / sf.SECTIONS_NPZ)
    rows = []
    for k, z in enumerate(sec["z_m"]):
        xy = sec[f"L{k:02d}_xy"]
        truth = slice_mesh(mesh, float(z), curtain=False)
        if len(xy) == 0 or len(truth.segments) == 0:
            continue
        d = distance_to_segments(xy, truth.segments)
        rows.append({"z_m": float(z), "points": int(len(xy)), "rms_mm": float(1e3 * np.sqrt(np.mean(d ** 2))),
                     "p99_mm": float(1e3 * np.percentile(d, 99)), "coverage": float(sec["coverage"][k]),
                     "coverage_exact_slice": float(truth.coverage)})
    return rows


def accuracy(fabrics=((1, 0), (5, 0), (8, 0)), scale: float = 0.25, seed: int = 0, views: int = 8,
             methods=("paper", "improved", "improved_nodist")) -> dict:
    """The ablation: each method's section rms (mm), DC error (points) and nodes, per drape."""
    from scanner_io.measure import analyse_mesh
    from scanner_io.pipeline import process_scan

    work = Path(tempfile.mkdtemp(prefix="drape-bench-ablation-"))
    results = []
    try:
        for fabric, capture in fabrics:
            mesh = load_capture(fabric, capture)
            ref = analyse_mesh(mesh)
            scan = _cached_scan(mesh, f"fabric{fabric:02d}_c{capture}", scale, seed, views)
            for method in methods:
                v = _variant(scan, work / f"{fabric}_{capture}_{method}")
                t0 = time.perf_counter()
                metrics = process_scan(v, progress=lambda m: None, method=method)
                cap = metrics["captures"][0]
                levels = section_errors(v, mesh)
                row = {"fabric": fabric, "capture": capture, "method": method,
                       "section_rms_mm_median": float(np.median([lv["rms_mm"] for lv in levels])),
                       "section_rms_mm_max": float(np.max([lv["rms_mm"] for lv in levels])),
                       "dc_percent": cap["dc_percent"], "dc_percent_surface": cap.get("dc_percent_surface"),
                       "dc_percent_mesh": ref.dc_mesh, "dc_error": cap["dc_percent"] - ref.dc_mesh,
                       "nodes": cap["nodes"], "nodes_mesh": len(ref.nodes), "levels": levels,
                       "seconds": time.perf_counter() - t0}
                _say(f"fabric {fabric} capture {capture} {method}: section rms {row['section_rms_mm_median']:.3f} mm, "
                     f"DC {row['dc_percent']:.2f} vs {ref.dc_mesh:.2f}, nodes {row['nodes']} vs {row['nodes_mesh']}")
                results.append(row)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"scale": scale, "resolution": [int(6000 * scale), int(4000 * scale)], "distortion_k1": -0.1,
            "seed": seed, "rows": results}


def timing(scale: float = 1.0, seed: int = 0, views: int = 4, fabric: int = 1, capture: int = 0) -> dict:
    """Process a 4-camera x 10-level scan and time its stages."""
    from concurrent.futures import ThreadPoolExecutor

    from scanner_io import scanfolder as sf
    from scanner_io.pipeline import (calibrate_scan, camera_azimuths, process_scan, read_image, _read_record)
    from scanner_io.merge import merge_views
    from scanner_io.rig import rig_from_dict
    from scanner_io.stripes import FrameProblem, stripe_points

    mesh = load_capture(fabric, capture)
    scan = _cached_scan(mesh, f"fabric{fabric:02d}_c{capture}", scale, seed, views)
    work = Path(tempfile.mkdtemp(prefix="drape-bench-timing-"))
    try:
        v = _variant(scan, work / "scan")
        t0 = time.perf_counter()
        metrics = process_scan(v, progress=lambda m: None)
        total = time.perf_counter() - t0
        sec = metrics["scan"]["seconds"]
        levels = section_errors(v, mesh)
        from scanner_io.measure import analyse_mesh

        ref = analyse_mesh(mesh)
        acc = {"section_rms_mm_median": float(np.median([lv["rms_mm"] for lv in levels])),
               "dc_percent": metrics["captures"][0]["dc_percent"], "dc_percent_mesh": ref.dc_mesh,
               "nodes": metrics["captures"][0]["nodes"], "nodes_mesh": len(ref.nodes), "levels": levels}
        record = _read_record(v)
        rig = rig_from_dict(record["rig"])
        calibs, _, _ = calibrate_scan(v, rig, record, "improved", progress=lambda m: None)
        frames = {}
        t1 = time.perf_counter()
        for lv in record["levels"]:
            for cam in rig.cameras:
                for on in (True, False):
                    frames[(lv["index"], cam.index, on)] = read_image(sf.level_image(v, lv["index"], cam.index, on),
                                                                     cam.resolution)
        decode_1thread = time.perf_counter() - t1

        def one(key):
            k, c = key
            try:
                sp = stripe_points(frames[(k, c, True)], frames[(k, c, False)])
            except FrameProblem:  # a level below the cloth: nothing lit (process_scan warns about it)
                return k, c, np.zeros((0, 2))
            return k, c, calibs[c].image_to_plane(sp.uv)

        keys = [(lv["index"], cam.index) for lv in record["levels"] for cam in rig.cameras]
        t2 = time.perf_counter()
        with ThreadPoolExecutor(2) as pool:
            out = list(pool.map(one, keys))
        az = camera_azimuths(rig)
        for lv in record["levels"]:
            merge_views([(xy, c) for k, c, xy in out if k == lv["index"]], az)
        in_memory = time.perf_counter() - t2
        w, h = rig.cameras[0].resolution
    finally:
        shutil.rmtree(work, ignore_errors=True)
    result = {"cameras": len(rig.cameras), "levels": len(record["levels"]), "frame_px": [w, h],
              "megapixels": w * h / 1e6, "frames": 2 * len(keys),
              "seconds_process_scan_total": total, "seconds_calibration": sec["calibration"],
              "seconds_stripes_merge_with_png_decode": sec["stripes_and_merge"],
              "seconds_geometry_core": total - sec["calibration"] - sec["stripes_and_merge"],
              "seconds_png_decode_single_thread": decode_1thread,
              "seconds_stripes_merge_in_memory_2_threads": in_memory,
              "goal_seconds": 20.0, "accuracy": acc}
    result["goal_met_excluding_calibration"] = (total - sec["calibration"]) < 20.0
    return result


def run(args) -> dict:
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0))
    out = {"timing": timing(scale=0.25 if quick else 1.0, seed=seed, views=3)}
    t = out["timing"]
    _say(f"timing: process_scan {t['seconds_process_scan_total']:.1f} s (calibration {t['seconds_calibration']:.1f} s, "
         f"stripes+merge {t['seconds_stripes_merge_with_png_decode']:.1f} s with PNG decoding, "
         f"{t['seconds_stripes_merge_in_memory_2_threads']:.1f} s from memory)")
    out["accuracy"] = accuracy(fabrics=((1, 0),) if quick else ((1, 0), (5, 0), (8, 0)), scale=0.25, seed=seed)
    return out


def markdown_report(result: dict) -> str:
    """The committed tables (benchmarks/results/imaging_accuracy.md) from a ``run`` result."""
    lines = ["# Imaging on the virtual rig: accuracy and calibration ablation", ""]
    acc = result.get("accuracy")
    if acc:
        w, h = acc["resolution"]
        lines += [f"Scans of real cusick_bdp drapes on the virtual rig at {w} x {h} px per camera "
                  f"(a quarter of the rig's 24 MP per side), rig noise model, lens distortion k1 = "
                  f"{acc['distortion_k1']}, seed {acc['seed']}, 10 levels from -3 to -60 mm. Section rms: "
                  f"distance of every merged stripe point to the exact mesh slice (trimesh cut), rms per level, "
                  f"median over the levels that hold cloth. DC error: scan's dc_percent minus the DC of the "
                  f"mesh's own shadow (scanner_io.metrics.shadow_area_mesh).", "",
                  "| drape | calibration | section rms (mm), median | worst level (mm) | DC scan | DC mesh | DC error | nodes scan / mesh |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in acc["rows"]:
            lines.append(f"| fabric {r['fabric']:02d} capture {r['capture']} | {r['method']} | "
                         f"{r['section_rms_mm_median']:.3f} | {r['section_rms_mm_max']:.3f} | {r['dc_percent']:.2f} | "
                         f"{r['dc_percent_mesh']:.2f} | {r['dc_error']:+.2f} | {r['nodes']} / {r['nodes_mesh']} |")
        lines += ["", "Methods: `paper` = corner regression (Eq. 4) + 4-point homography with p8 = 1 (Eq. 3) in raw "
                  "pixels; `improved` = checkerboard lens calibration (OpenCV), undistorted edge points, normalised "
                  "DLT refined over all edge points; `improved_nodist` = the improved method without the "
                  "distortion step.", ""]
    t = result.get("timing")
    if t:
        lines += ["# Processing time", "",
                  f"{t['cameras']} cameras x {t['levels']} levels of {t['frame_px'][0]} x {t['frame_px'][1]} px "
                  f"({t['megapixels']:.1f} MP) frames, laser-on and laser-off ({t['frames']} frames), on "
                  f"{result.get('machine', {}).get('cpu_model', 'this CPU')} "
                  f"({result.get('machine', {}).get('cpu_count', '?')} cores, shared).", "",
                  "| stage | seconds |", "|---|---|",
                  f"| calibration (4 cameras, element + checkerboard views) | {t['seconds_calibration']:.1f} |",
                  f"| stripes + plane mapping + merge, PNG decoding included | {t['seconds_stripes_merge_with_png_decode']:.1f} |",
                  f"| geometry core (Fourier, surface, metrics) and writing | {t['seconds_geometry_core']:.1f} |",
                  f"| **process_scan total** | **{t['seconds_process_scan_total']:.1f}** |",
                  f"| PNG decoding alone (1 thread, {t['frames']} frames) | {t['seconds_png_decode_single_thread']:.1f} |",
                  f"| stripes + mapping + merge on frames in memory (2 threads) | {t['seconds_stripes_merge_in_memory_2_threads']:.1f} |",
                  ""]
        if "accuracy" in t:
            a = t["accuracy"]
            lines += [f"Accuracy of this full-resolution scan: section rms {a['section_rms_mm_median']:.3f} mm "
                      f"(median over levels), DC {a['dc_percent']:.2f} vs mesh {a['dc_percent_mesh']:.2f}, "
                      f"nodes {a['nodes']} vs {a['nodes_mesh']}.", ""]
    return "\n".join(lines) + "\n"
