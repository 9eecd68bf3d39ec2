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

import json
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


def _cached_scan(mesh, tag: str, scale: float, seed: int, views: int, level_plan: str = "rig") -> Path:
    from scanner_io.pipeline import render_virtual_scan
    from scanner_io.rig import load_rig

    root = Path(os.environ.get("DRAPE_BENCH_CACHE", Path(tempfile.gettempdir()) / "drape-bench-scan"))
    out = root / (f"{tag}_s{scale}_seed{seed}_v{views}" + ("" if level_plan == "rig" else f"_{level_plan}"))
    if (out / "scan.json").is_file():
        return out
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    _say(f"rendering {out.name} (once; cached for later runs)")
    render_virtual_scan(mesh, out, load_rig().scaled(scale), seed=seed, checker_views=views,
                        progress=lambda m: _say(m), level_plan=level_plan)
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


ACCURACY_DRAPES = ((1, 0), (5, 0), (8, 0), (5, 40), (6, 0))


def accuracy(fabrics=ACCURACY_DRAPES, scale: float = 0.25, seed: int = 0, views: int = 8,
             methods=("paper", "improved", "improved_nodist"), plans=("rig", "hem_band", "hem")) -> dict:
    """The ablation: each method's section rms (mm), DC error (points) and nodes, per drape, with the rig's
    fixed levels; and with the level plans that start with the hem pre-pass ('hem_band', 'hem'; improved
    calibration only)."""
    from scanner_io.measure import analyse_mesh
    from scanner_io.pipeline import process_scan

    work = Path(tempfile.mkdtemp(prefix="drape-bench-ablation-"))
    results = []
    try:
        for fabric, capture in fabrics:
            mesh = load_capture(fabric, capture)
            ref = analyse_mesh(mesh)
            runs = [("rig", m) for m in methods] if "rig" in plans else []
            runs += [(p, "improved") for p in plans if p != "rig"]
            for plan, method in runs:
                scan = _cached_scan(mesh, f"fabric{fabric:02d}_c{capture}", scale, seed, views, plan)
                v = _variant(scan, work / f"{fabric}_{capture}_{method}_{plan}")
                t0 = time.perf_counter()
                # the hem plan's dense levels go with a hem curtain on fine angular bins (levelplan.levels_to_hem)
                bins = 2880 if plan == "hem" else 720
                metrics = process_scan(v, progress=lambda m: None, method=method, curtain_bins=bins)
                cap = metrics["captures"][0]
                levels = section_errors(v, mesh)
                record = json.loads((v / "scan.json").read_text())
                row = {"fabric": fabric, "capture": capture, "method": method, "level_plan": plan, "curtain_bins": bins,
                       "levels_scanned": len(record["levels"]), "prepass": record.get("prepass"),
                       "section_rms_mm_median": float(np.median([lv["rms_mm"] for lv in levels])),
                       "section_rms_mm_max": float(np.max([lv["rms_mm"] for lv in levels])),
                       "dc_percent": cap["dc_percent"], "dc_percent_surface": cap.get("dc_percent_surface"),
                       "dc_percent_mesh": ref.dc_mesh, "dc_error": cap["dc_percent"] - ref.dc_mesh,
                       "nodes": cap["nodes"], "nodes_mesh": len(ref.nodes), "levels": levels,
                       "seconds": time.perf_counter() - t0}
                _say(f"fabric {fabric} capture {capture} {method} {plan} ({row['levels_scanned']} levels): section rms {row['section_rms_mm_median']:.3f} mm, "
                     f"DC {row['dc_percent']:.2f} vs {ref.dc_mesh:.2f}, nodes {row['nodes']} vs {row['nodes_mesh']}")
                results.append(row)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    results.sort(key=lambda r: (ACCURACY_DRAPES.index((r["fabric"], r["capture"]))
                                if (r["fabric"], r["capture"]) in ACCURACY_DRAPES else 99, r["level_plan"] != "rig"))
    return {"scale": scale, "resolution": [int(6000 * scale), int(4000 * scale)], "distortion_k1": -0.1,
            "seed": seed, "rows": results}


def _with_format(scan_dir: Path, fmt: str) -> Path:
    """The cached scan ``scan_dir`` with every frame stored as ``fmt`` (converted once, losslessly, into a
    sibling folder; the pixels are checked to be identical)."""
    from scanner_io import scanfolder as sf
    from scanner_io.pipeline import read_image, write_frame

    frames = sorted((scan_dir / sf.IMAGES).iterdir())
    if all(p.suffix == "." + fmt for p in frames):
        return scan_dir
    out = scan_dir.with_name(f"{scan_dir.name}_{fmt}")
    if (out / sf.SCAN_JSON).is_file():
        return out
    if out.exists():
        shutil.rmtree(out)
    (out / sf.IMAGES).mkdir(parents=True)
    _say(f"storing {len(frames)} frames of {scan_dir.name} as {fmt}")
    for p in frames:
        img = read_image(p)
        target = out / sf.IMAGES / f"{p.stem}.{fmt}"
        write_frame(target, img)
        if not np.array_equal(read_image(target), img):
            raise RuntimeError(f"{target}: {fmt} did not store the frame losslessly")
    shutil.copy(scan_dir / sf.SCAN_JSON, out / sf.SCAN_JSON)  # last: marks the copy complete
    return out


def _clock():
    return time.perf_counter(), time.process_time()


def _since(start) -> dict:
    """Wall and CPU seconds (this process, all threads) since ``start``."""
    return {"wall_s": time.perf_counter() - start[0], "cpu_s": time.process_time() - start[1]}


def timing(scale: float = 1.0, seed: int = 0, views: int = 4, fabric: int = 1, capture: int = 0,
           formats=("pgm", "png")) -> dict:
    """Process a 4-camera x 10-level scan folder, its frames stored in each of ``formats``, and time its
    stages (wall and CPU); also frame decoding alone and the stripe stage on frames in memory."""
    from concurrent.futures import ThreadPoolExecutor

    from scanner_io import scanfolder as sf
    from scanner_io.measure import analyse_mesh
    from scanner_io.merge import merge_views
    from scanner_io.pipeline import _read_record, calibrate_scan, camera_azimuths, process_scan, read_image
    from scanner_io.rig import rig_from_dict
    from scanner_io.stripes import FrameProblem, check_frame, stripe_points

    mesh = load_capture(fabric, capture)
    ref = analyse_mesh(mesh)
    scan = _cached_scan(mesh, f"fabric{fabric:02d}_c{capture}", scale, seed, views)
    work = Path(tempfile.mkdtemp(prefix="drape-bench-timing-"))
    result = {"load_average_start": list(os.getloadavg()), "formats": {}}
    try:
        for fmt in formats:
            v = _variant(_with_format(scan, fmt), work / f"scan_{fmt}")
            record = _read_record(v)
            rig = rig_from_dict(record["rig"])
            keys = [(lv["index"], cam.index, on) for lv in record["levels"] for cam in rig.cameras for on in (True, False)]
            paths = [sf.level_image(v, k, c, on) for k, c, on in keys]
            size = sum(sf.find_frame(p).stat().st_size for p in paths)
            for p in paths:  # warm the page cache alike for every format (a scan just written is in it)
                sf.find_frame(p).read_bytes()
            start = _clock()
            for p in paths:
                read_image(p, rig.cameras[0].resolution)
            decode_1 = _since(start)
            start = _clock()
            with ThreadPoolExecutor(2) as pool:
                list(pool.map(lambda p: read_image(p, rig.cameras[0].resolution), paths))
            decode_2 = _since(start)
            load = os.getloadavg()
            start = _clock()
            metrics = process_scan(v, progress=lambda m: None)
            total = _since(start)
            sec, cpu = metrics["scan"]["seconds"], metrics["scan"]["cpu_seconds"]
            levels = section_errors(v, mesh)
            cap = metrics["captures"][0]
            row = {"frame_bytes_total": size, "frames": len(paths),
                   "decode_1_thread": decode_1, "decode_2_threads": decode_2,
                   "process_scan_total": total,
                   "calibration": {"wall_s": sec["calibration"], "cpu_s": cpu["calibration"]},
                   "stripes_merge_with_decode": {"wall_s": sec["stripes_and_merge"], "cpu_s": cpu["stripes_and_merge"]},
                   "load_average_at_process_scan": list(load)}
            row["frames_to_metrics"] = {k: total[k] - row["calibration"][k] for k in ("wall_s", "cpu_s")}
            row["geometry_core_and_writing"] = {k: row["frames_to_metrics"][k] - row["stripes_merge_with_decode"][k]
                                                for k in ("wall_s", "cpu_s")}
            row["accuracy"] = {"section_rms_mm_median": float(np.median([lv["rms_mm"] for lv in levels])),
                               "dc_percent": cap["dc_percent"], "dc_percent_mesh": ref.dc_mesh,
                               "nodes": cap["nodes"], "nodes_mesh": len(ref.nodes)}
            _say(f"{fmt}: frames -> metrics {row['frames_to_metrics']['wall_s']:.1f} s wall, "
                 f"{row['frames_to_metrics']['cpu_s']:.1f} s CPU; decoding {decode_1['cpu_s']:.1f} s CPU; "
                 f"calibration {sec['calibration']:.1f} s (load {load[0]:.1f})")
            result["formats"][fmt] = row
        # the stripe stage on frames already in memory (as a camera backend hands them over)
        calibs, _, _ = calibrate_scan(v, rig, record, "improved", progress=lambda m: None)
        frames = {key: read_image(p, rig.cameras[0].resolution) for key, p in zip(keys, paths)}

        def one(key):
            k, c = key
            try:
                check_frame(frames[(k, c, True)], "bench")
                sp = stripe_points(frames[(k, c, True)], frames[(k, c, False)])
            except FrameProblem:  # a level below the cloth: nothing lit (process_scan warns about it)
                return k, c, np.zeros((0, 2))
            return k, c, calibs[c].image_to_plane(sp.uv)

        pairs = [(lv["index"], cam.index) for lv in record["levels"] for cam in rig.cameras]
        start = _clock()
        with ThreadPoolExecutor(2) as pool:
            out = list(pool.map(one, pairs))
        az = camera_azimuths(rig)
        for lv in record["levels"]:
            merge_views([(xy, c) for k, c, xy in out if k == lv["index"]], az)
        in_memory = _since(start)
        w, h = rig.cameras[0].resolution
    finally:
        shutil.rmtree(work, ignore_errors=True)
    result.update({"cameras": len(rig.cameras), "levels": len(record["levels"]), "frame_px": [w, h],
                   "megapixels": w * h / 1e6, "frames": 2 * len(pairs),
                   "stripes_merge_in_memory_2_threads": in_memory, "goal_seconds": 20.0,
                   "load_average_end": list(os.getloadavg())})
    best = result["formats"][formats[0]]["frames_to_metrics"]
    result["goal_met_cpu"] = best["cpu_s"] < 20.0
    result["goal_met_wall"] = best["wall_s"] < 20.0
    return result


def run(args) -> dict:
    quick = bool(getattr(args, "quick", False))
    seed = int(getattr(args, "seed", 0))
    out = {"timing": timing(scale=0.25 if quick else 1.0, seed=seed, views=3)}
    t = out["timing"]
    for fmt, row in t["formats"].items():
        _say(f"timing ({fmt} frames): frames to metrics {row['frames_to_metrics']['wall_s']:.1f} s wall, "
             f"{row['frames_to_metrics']['cpu_s']:.1f} s CPU; calibration {row['calibration']['wall_s']:.1f} s")
    _say(f"stripes + merge from memory: {t['stripes_merge_in_memory_2_threads']['wall_s']:.1f} s wall, "
         f"{t['stripes_merge_in_memory_2_threads']['cpu_s']:.1f} s CPU")
    out["accuracy"] = accuracy(fabrics=((1, 0),) if quick else ACCURACY_DRAPES, scale=0.25, seed=seed)
    return out


def markdown_report(result: dict) -> str:
    """The committed tables (benchmarks/results/imaging_accuracy.md) from a ``run`` result."""
    lines = ["# Imaging on the virtual rig: accuracy and calibration ablation", ""]
    acc = result.get("accuracy")
    if acc:
        w, h = acc["resolution"]
        lines += [f"Scans of real cusick_bdp drapes on the virtual rig at {w} x {h} px per camera "
                  f"(a quarter of the rig's 24 MP per side), rig noise model, lens distortion k1 = "
                  f"{acc['distortion_k1']}, seed {acc['seed']}. Level plans: `rig` = the rig's 10 levels from -3 to "
                  f"-60 mm, hem curtain on 720 bins; `hem_band` = a coarse pre-pass (600 x 400 px frames every 2 mm) "
                  f"finds the hem band, then the rig's levels down to the hem's lowest point plus 5 levels across the "
                  f"band, 720 bins; `hem` = the same pre-pass, then 20 levels evenly from -3 mm down to the hem's "
                  f"lowest point, hem curtain on 2880 bins (scanner_io/levelplan.py, process_scan(curtain_bins)). "
                  f"Section rms: distance of every merged stripe point to the exact "
                  f"mesh slice (trimesh cut), rms per level, median over the levels that hold cloth. DC error: "
                  f"scan's dc_percent minus the DC of the mesh's own shadow (scanner_io.metrics.shadow_area_mesh).", "",
                  "| drape | levels | calibration | section rms (mm), median | worst level (mm) | DC scan | DC mesh | DC error | nodes scan / mesh |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in acc["rows"]:
            lines.append(f"| fabric {r['fabric']:02d} capture {r['capture']} | {r.get('level_plan', 'rig')} "
                         f"({r.get('levels_scanned', 10)}, {r.get('curtain_bins', 720)} bins) | {r['method']} | "
                         f"{r['section_rms_mm_median']:.3f} | {r['section_rms_mm_max']:.3f} | {r['dc_percent']:.2f} | "
                         f"{r['dc_percent_mesh']:.2f} | {r['dc_error']:+.2f} | {r['nodes']} / {r['nodes_mesh']} |")
        lines += ["", "Methods: `paper` = corner regression (Eq. 4) + 4-point homography with p8 = 1 (Eq. 3) in raw "
                  "pixels; `improved` = checkerboard lens calibration (OpenCV), undistorted edge points, normalised "
                  "DLT refined over all edge points; `improved_nodist` = the improved method without the "
                  "distortion step.", ""]
    t = result.get("timing")
    if t and "formats" in t:
        load = ", ".join(f"{x:.1f}" for x in t["load_average_start"])
        lines += ["# Processing time", "",
                  f"{t['cameras']} cameras x {t['levels']} levels of {t['frame_px'][0]} x {t['frame_px'][1]} px "
                  f"({t['megapixels']:.1f} MP) frames, laser-on and laser-off ({t['frames']} frames) read from a scan "
                  f"folder, on {result.get('machine', {}).get('cpu_model', 'this CPU')} "
                  f"({result.get('machine', {}).get('cpu_count', '?')} cores, shared: load average {load} at the "
                  f"start). CPU time is this process's, all threads: what the work costs on an idle machine; wall "
                  f"time is what it took on the shared one.", "",
                  "| frames stored as | MB on disk | decoding 80 frames, CPU (1 thread) | frames to metrics, CPU | frames to metrics, wall | load at the run | calibration, wall / CPU |",
                  "|---|---|---|---|---|---|---|"]
        for fmt, row in t["formats"].items():
            f2m = row["frames_to_metrics"]
            lines.append(f"| {fmt} | {row['frame_bytes_total'] / 1e6:.0f} | {row['decode_1_thread']['cpu_s']:.1f} s "
                         f"({row['decode_1_thread']['wall_s']:.1f} s wall) | **{f2m['cpu_s']:.1f} s** | "
                         f"{f2m['wall_s']:.1f} s | {row['load_average_at_process_scan'][0]:.1f} | "
                         f"{row['calibration']['wall_s']:.1f} s / {row['calibration']['cpu_s']:.1f} s |")
        mem = t["stripes_merge_in_memory_2_threads"]
        lines += ["", f"'Frames to metrics' is `process_scan` less its calibration: reading and checking the 80 frames, "
                  f"stripes, plane mapping, merge, the geometry core and writing sections.npz, surface.ply and "
                  f"metrics.json. The stripe stage alone on frames already in memory: {mem['cpu_s']:.1f} s CPU "
                  f"({mem['wall_s']:.1f} s wall, 2 threads). Goal: 20 s.", ""]
        first = next(iter(t["formats"].values()))
        a = first["accuracy"]
        lines += [f"Accuracy of this full-resolution scan: section rms {a['section_rms_mm_median']:.3f} mm "
                  f"(median over levels), DC {a['dc_percent']:.2f} vs mesh {a['dc_percent_mesh']:.2f}, "
                  f"nodes {a['nodes']} vs {a['nodes_mesh']}.", ""]
    return "\n".join(lines) + "\n"
