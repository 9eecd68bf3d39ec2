"""Process a scan folder: calibration -> stripe points -> plane points -> merged sections -> Fourier
series, surface and drape metrics (DESIGN §1, §4).

``process_scan(scan_dir)`` reads what the scan runner wrote (``workbench/runner.py``)::

    DIR/scan.json   {"rig": <rig description, as RigDescription.to_dict()>,
                     "levels": [{"index": k, "z_m": z, "status": "captured", ...}, ...],
                     "sample": {"name", "sample_diameter_m", "pedestal_diameter_m", "areal_density_kg_m2",
                                "warp_angle_deg"},          # every field optional
                     "checkerboard_views": N, ...}           # 0: no lens calibration possible
                     "level_plan": "hem"|"rig", "curtain_bins": 2880|720, ...} # optional: the bins of the plan
    DIR/images/     L{k:02d}_cam{c}_laser-{on,off}.pgm, calib_cam{c}.pgm, checker_cam{c}_{j:02d}.pgm
                    (or .png: whichever the folder holds)

and writes, atomically, ``calibration.json`` (per camera: intrinsics, distortion, homography, reprojection
and edge errors, for the chosen method and for the paper's method), ``sections.npz`` (see
:func:`write_sections`), ``surface.ply`` and ``metrics.json`` (the ``measure`` capture fields plus the
scan's coverage and warnings). It returns the metrics dict.

Frames that cannot give points (black, saturated, no laser in view) are warnings that say which coverage
was lost; a missing, corrupt or wrongly sized file, or a calibration element that cannot be found, is an
:class:`InputError`.

``render_virtual_scan(mesh, out_dir, rig, seed)`` writes a complete scan folder straight from the
:class:`VirtualRig`, without the frame or the runner (for development, tests and the benchmark).
"""

from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from scanner_io import scanfolder as sf
from scanner_io.atomic import atomic_write, atomic_write_bytes, atomic_write_json
from scanner_io.calibration import METHODS, CameraCalibration, calibrate_camera, calibrate_lens
from scanner_io.errors import InputError
from scanner_io.merge import MergedSection, curtain_profiles, merge_views, resample_profiles
from scanner_io.rig import RigDescription, load_rig, rig_from_dict
from scanner_io.stripes import FrameProblem, check_frame, stripe_points

Progress = Callable[[str], None] | None

# The largest fall of angular coverage between two adjacent levels of the surface above which the hem is
# sampled too coarsely for the DC. Measured on the demo drape (mesh: DC 43.3 %; benchmarks/scan_coarse16.py,
# docs/audit_session13.md "Session 14"), hem plan at --scale 0.25: 4 / 5 / 6 levels fall by 0.73 / 0.63 / 0.54
# between the two lowest levels and read DC 4.1 / 2.3 / 1.2 points low; 8 / 10 / 12 / 20 levels fall by
# 0.42 / 0.33 / 0.28 / 0.16 and read 0.45 / 0.38 / 0.36 / 0.04 low. The resolution costs less: 6 levels at
# --scale 0.1 / 0.25 / 0.5 read 1.6 / 1.2 / 1.1 low.
COARSE_COVERAGE_STEP = 0.5


def coarse_levels_warning(z_m: list[float], coverage: list[float]) -> tuple[float, str | None]:
    """(largest coverage fall between adjacent levels, a warning or None) for the surface's levels.

    The DC is the shadow of the surface between the levels; where the hem's node tips fall from most of the
    turn to a few tips between two levels, the surface cuts across them and the shadow comes out small."""
    order = np.argsort(-np.asarray(z_m, dtype=float))
    z, c = np.asarray(z_m, dtype=float)[order], np.asarray(coverage, dtype=float)[order]
    if len(c) < 2:
        return 0.0, None
    falls = c[:-1] - c[1:]
    k = int(np.argmax(falls))
    step = float(falls[k])
    if step <= COARSE_COVERAGE_STEP:
        return step, None
    return step, (f"the levels sample the hem coarsely: coverage falls from {100 * c[k]:.0f} % to {100 * c[k + 1]:.0f} % "
                  f"between z = {1000 * z[k]:.1f} and {1000 * z[k + 1]:.1f} mm (over {100 * COARSE_COVERAGE_STEP:.0f} % "
                  f"between two levels), so dc_percent reads low (the demo drape: 1.2 points at 6 levels, 4.1 at 4); "
                  f"scan more levels (--levels 8 or more)")


def _say(progress: Progress, message: str) -> None:
    if progress is None:
        sys.stderr.write(message + "\n")
        sys.stderr.flush()
    else:
        try:
            progress(message)
        except TypeError:  # the runner passes callbacks that take an event dict
            progress({"stage": "process", "message": message})


# --------------------------------------------------------------------------------------------------
# images


def read_image(path: Path, expected_wh: tuple[int, int] | None = None) -> np.ndarray:
    """Read a grey frame (binary PGM or PNG, 8/16 bit; colour is converted), checking that it exists,
    decodes and has the rig's size. ``path`` names the frame; the stored file may be its .pgm or .png
    variant (:func:`scanner_io.scanfolder.find_frame`)."""
    path = sf.find_frame(path)
    if not path.is_file():
        raise InputError(f"missing image {path.with_suffix('')}.{{{','.join(sf.FRAME_FORMATS)}}}")
    if path.suffix == ".pgm":
        img = sf.read_pgm(path)  # a fifth of OpenCV's PGM decoding time: header, then one read
    else:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"image {path} is corrupt or not an image file")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if expected_wh is not None and (img.shape[1], img.shape[0]) != tuple(expected_wh):
        raise InputError(f"image {path} is {img.shape[1]}x{img.shape[0]} px, but the rig's camera takes "
                         f"{expected_wh[0]}x{expected_wh[1]}")
    return img


def write_frame(path: Path, img: np.ndarray) -> None:
    """Store a frame atomically in the format its extension names (scanfolder.FRAME_FORMATS)."""
    atomic_write_bytes(path, sf.encode_frame(img, Path(path).suffix.lstrip(".")))


# --------------------------------------------------------------------------------------------------
# virtual scan folder


def render_virtual_scan(mesh, out_dir, rig: RigDescription | None = None, seed: int = 0, levels_z=None,
                        checker_views: int | None = None, progress: Progress = None, sample: dict | None = None,
                        workers: int = 2, frame_format: str = "pgm", level_plan: str = "rig") -> Path:
    """Render a complete scan folder of ``mesh`` on the virtual rig (no frame, no runner). Frames are
    stored as ``frame_format`` ('pgm': fast to read; 'png': half the size). ``level_plan``: 'rig' scans
    the rig's levels (or ``levels_z``); 'hem' first runs the coarse pre-pass that finds the hem and scans
    20 levels evenly down to its lowest point; 'hem_band' keeps the planned levels and adds 5 across the
    hem band (scanner_io/levelplan.py; the pre-pass is recorded in scan.json under ``prepass``)."""
    from scanner_io import levelplan

    if frame_format not in sf.FRAME_FORMATS:
        raise InputError(f"unknown frame format '{frame_format}' (use one of {', '.join(sf.FRAME_FORMATS)})")
    if level_plan not in ("rig", "hem", "hem_band"):
        raise InputError(f"unknown level plan '{level_plan}' (use 'rig', 'hem' or 'hem_band')")
    from scanner_io.render import VirtualRig

    rig = rig or load_rig()
    if levels_z is not None:
        rig = rig.with_levels(levels_z)
    pre = None
    if level_plan != "rig":
        pre = levelplan.virtual_prepass(mesh, rig, seed=seed)
        plan = levelplan.levels_to_hem if level_plan == "hem" else levelplan.refine_levels
        rig = rig.with_levels(plan(rig.levels_z, pre))
        _say(progress, f"pre-pass: hem band {1000 * pre.full_z:.1f} .. {1000 * (pre.hem_low_z or 0):.1f} mm, "
                       f"{len(rig.levels_z)} levels ({pre.seconds['cpu']:.1f} s CPU)")
    out = Path(out_dir)
    (out / sf.IMAGES).mkdir(parents=True, exist_ok=True)
    vr = VirtualRig(rig, mesh, seed=seed)
    views = int(rig.checkerboard.get("views", 10) if checker_views is None else checker_views)
    jobs = []
    for c in range(len(rig.cameras)):
        jobs.append((sf.calibration_image(out, c, frame_format), lambda c=c: vr.render_calibration(c)))
        for j in range(views):
            jobs.append((sf.checkerboard_image(out, c, j, frame_format),
                         lambda c=c, j=j: vr.render_checkerboard(c, j)))
    for k, z in enumerate(rig.levels_z):
        for c in range(len(rig.cameras)):
            for on in (False, True):
                jobs.append((sf.level_image(out, k, c, on, frame_format),
                             lambda c=c, z=z, on=on: vr.render_level(c, z, on)))
    for k in rig.levels_z:  # cut the mesh once per level before the threads share the cache
        vr._curve(k)

    def run(job):
        path, render = job
        write_frame(path, render())

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max(1, workers)) as pool:
        for i, _ in enumerate(pool.map(run, jobs)):
            if (i + 1) % 20 == 0 or i + 1 == len(jobs):
                _say(progress, f"render: {i + 1}/{len(jobs)} frames ({time.perf_counter() - t0:.0f} s)")
    meta = {"name": out.resolve().name, "sample_diameter_m": rig.sample_diameter_m,
            "pedestal_diameter_m": rig.pedestal_diameter_m, "areal_density_kg_m2": None, "warp_angle_deg": 0.0}
    meta.update(sample or {})
    record = {"format": getattr(sf, "SCAN_FORMAT", "drape-scan/1"), "status": "captured", "seed": int(seed),
              "sample": meta, "rig": rig.to_dict(),
              "cameras": [{"index": c.index, "serial": c.serial, "spec": "virtual"} for c in rig.cameras],
              "levels": [{"index": k, "z_m": float(z), "z_confirmed_m": float(z), "status": "captured"}
                         for k, z in enumerate(rig.levels_z)],
              "calibration_images": True, "checkerboard_views": views, "frame_format": frame_format,
              "level_plan": level_plan, "rendered_by": "render_virtual_scan"}
    if pre is not None:
        record["prepass"] = pre.to_dict()
    atomic_write_json(out / sf.SCAN_JSON, record)
    return out


# --------------------------------------------------------------------------------------------------
# processing


def _read_record(scan_dir: Path) -> dict:
    path = scan_dir / sf.SCAN_JSON
    if not path.is_file():
        raise InputError(f"{scan_dir} is not a scan folder (no {sf.SCAN_JSON})")
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(record, dict) or "rig" not in record or "levels" not in record:
        raise InputError(f"{path} lacks 'rig' or 'levels'; was it written by a scan?")
    return record


def calibrate_scan(scan_dir: Path, rig: RigDescription, record: dict, method: str = "improved",
                   progress: Progress = None) -> tuple[list[CameraCalibration], dict, list[str]]:
    """Calibrate every camera from the scan folder's calibration frames.

    Returns (calibrations for ``method``, the JSON document for calibration.json, warnings). The paper's
    method is always computed as well and stored beside it, for comparison.
    """
    if method not in METHODS:
        raise InputError(f"unknown calibration method '{method}' (choose from {', '.join(METHODS)})")
    warnings: list[str] = []
    views = int(record.get("checkerboard_views", 0) or 0)
    if views == 0:
        views = sf.count_frames(scan_dir / sf.IMAGES, "checker_cam0_*")
    used = method
    if method == "improved" and views < 3:
        used = "improved_nodist"
        warnings.append(f"only {views} checkerboard views: lens distortion is not calibrated "
                        f"(sections may be off by up to a few mm at the image edges)")
    calibs, doc = [], {"method": used, "cameras": []}
    for cam in rig.cameras:
        elem = read_image(sf.calibration_image(scan_dir, cam.index), cam.resolution)
        lens = None
        if used == "improved":
            boards = [read_image(sf.checkerboard_image(scan_dir, cam.index, j), cam.resolution) for j in range(views)]
            lens = calibrate_lens(boards, tuple(rig.checkerboard.get("inner_corners", (9, 6))),
                                  float(rig.checkerboard.get("square_m", 0.02)), cam.resolution)
        cal = calibrate_camera(cam, rig.calibration_element, elem, used, lens=lens)
        paper = calibrate_camera(cam, rig.calibration_element, elem, "paper")
        entry = cal.to_dict()
        entry["index"] = cam.index
        entry["resolution"] = list(cam.resolution)
        entry["paper"] = paper.to_dict()
        doc["cameras"].append(entry)
        calibs.append(cal)
        _say(progress, f"calibration: camera {cam.index} ({cam.serial}) {used}: edge rms "
                       f"{cal.info.get('edge_rms_px', float('nan')):.3f} px"
                       + (f", checkerboard rms {cal.info['checkerboard_rms_px']:.3f} px" if "checkerboard_rms_px" in cal.info else ""))
    return calibs, doc, warnings


def camera_azimuths(rig: RigDescription) -> dict[int, float]:
    return {c.index: float(np.arctan2(c.position[1], c.position[0])) for c in rig.cameras}


def extract_level(scan_dir: Path, rig: RigDescription, calibs: list[CameraCalibration], level: dict,
                  workers: int = 2) -> tuple[MergedSection, list[str], dict]:
    """Stripe points of every camera at one level, mapped into the plane and merged."""
    k, z = int(level["index"]), float(level.get("z_confirmed_m") or level["z_m"])
    warnings: list[str] = []
    r_max = 0.5 * rig.sample_diameter_m + 0.01

    def one(cam):
        on = read_image(sf.level_image(scan_dir, k, cam.index, True), cam.resolution)
        off = read_image(sf.level_image(scan_dir, k, cam.index, False), cam.resolution)
        name = f"level {k} (z = {1000 * z:.1f} mm) camera {cam.index}"
        try:
            check_frame(on, name + " laser-on")  # a dark laser-off frame is normal: only the on frame
            sp = stripe_points(on, off, name=name)
        except FrameProblem as exc:
            return cam.index, None, str(exc)
        return cam.index, calibs[cam.index].image_to_plane(sp.uv), None

    with ThreadPoolExecutor(max(1, workers)) as pool:
        results = list(pool.map(one, rig.cameras))
    views, stats, problems = [], {}, []
    for c, xy, problem in results:
        if problem is not None:
            problems.append(problem)
            stats[c] = 0
            continue
        views.append((xy, c))
        stats[c] = len(xy)
    merged = merge_views(views, camera_azimuths(rig), z=z, r_max=r_max)
    if len(problems) == len(rig.cameras) and all("no laser stripe" in p for p in problems):
        # every camera dark at once: the drape ends above this level (or the laser did not fire)
        warnings.append(f"level {k} (z = {1000 * z:.1f} mm): no camera sees the laser; the drape ends above "
                        f"this level, or the laser was off")
        return merged, warnings, stats
    total = len(merged.xy) + merged.dropped_disagreeing
    if total and merged.dropped_disagreeing > 0.05 * total:
        # overlapping views should agree to ~0.1 mm; many that do not mean a camera moved since calibration
        warnings.append(f"level {k} (z = {1000 * z:.1f} mm): {100 * merged.dropped_disagreeing / total:.0f} % of the "
                        f"points disagree with an overlapping camera by more than 1.5 mm and were dropped; has a "
                        f"camera moved since calibration? (points per camera: {stats})")
    for problem in problems:
        # the neighbouring cameras overlap this one's view, so say what is actually left
        warnings.append(f"{problem}; this view is lost, the level's coverage without it is "
                        f"{100 * merged.coverage:.0f} %")
    return merged, warnings, stats


def write_sections(path: Path, merged: list[MergedSection], analysis=None, profiles=None) -> None:
    """sections.npz: ``z_m`` (L,), ``coverage`` (L,), ``L{k:02d}_xy`` (N, 2) m and ``L{k:02d}_camera``
    (N,) for each level k (in the order of ``z_m``): the merged stripe points as measured (open arcs below
    the hem). When measured: ``a``/``b`` (M, n+1) Fourier coefficients (Eq. 5, metres) of the levels in
    ``fourier_z_m`` (M,), and the closed outer profiles the Fourier series were fitted to,
    ``profile_z_m`` (M,), ``profile_phi`` (B,), ``profile_r`` (M, B) m and ``profile_curtain`` (M, B)
    bool (True where the hem's curtain closes an open arc; see merge.curtain_profiles)."""
    arrays = {"z_m": np.array([m.z for m in merged]), "coverage": np.array([m.coverage for m in merged])}
    if profiles is not None:
        z_p, phi_p, r_p, f_p = profiles
        arrays.update(profile_z_m=np.asarray(z_p, float), profile_phi=phi_p, profile_r=r_p, profile_curtain=f_p)
    for k, m in enumerate(merged):
        arrays[f"L{k:02d}_xy"] = m.xy
        arrays[f"L{k:02d}_camera"] = m.camera
    if analysis is not None:
        arrays["fourier_z_m"] = np.array([s.z for s in analysis.sections])
        arrays["a"] = np.array([s.a for s in analysis.series])
        arrays["b"] = np.array([s.b for s in analysis.series])

    def write(tmp: Path):
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)

    atomic_write(path, write)


def curtain_bins_for(record: dict) -> int:
    """The hem curtain's bins for a scan record: its own ``curtain_bins`` (the scan runner stores them),
    else 2880 for the ``hem`` plan (20 levels to the hem) and 720 for fixed levels: the bin width belongs
    with the level plan (benchmarks/results/imaging_accuracy.md)."""
    bins = record.get("curtain_bins")
    if bins is None:
        bins = 2880 if record.get("level_plan") == "hem" else 720
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins <= 0 or bins % 720:
        raise InputError(f"scan.json: curtain_bins must be a positive multiple of 720, got {bins!r}")
    return int(bins)


def process_scan(scan_dir, progress: Progress = None, method: str = "improved", workers: int = 2,
                 curtain_bins: int | None = None) -> dict:
    """Process a captured scan folder; writes calibration.json, sections.npz, surface.ply, metrics.json.

    ``curtain_bins``: angular bins for the hem curtain (a multiple of 720). Finer bins place the hem's
    crossings of the levels closer to where they are (at 0.5-degree bins a jagged hem makes runs of 1-3
    bins, and the run-end rule then overestimates the flare); the profiles are resampled to 720 bins
    after, with gaps up to 3 fine bins (too few points per bin) closed by interpolation first. ``None``:
    the bins that go with the scan's level plan (:func:`curtain_bins_for`)."""
    from scanner_io.measure import analyse_sections, summarise
    from scanner_io.meshio import SampleMeta

    t0, c0 = time.perf_counter(), time.process_time()
    scan_dir = Path(scan_dir)
    record = _read_record(scan_dir)
    if curtain_bins is None:
        curtain_bins = curtain_bins_for(record)
    if not isinstance(curtain_bins, (int, np.integer)) or curtain_bins <= 0 or curtain_bins % 720:
        raise InputError(f"curtain_bins must be a positive multiple of 720, got {curtain_bins!r}")
    rig = rig_from_dict(record["rig"], source=f"{scan_dir / sf.SCAN_JSON} rig")
    calibs, cal_doc, warnings = calibrate_scan(scan_dir, rig, record, method, progress)
    atomic_write_json(scan_dir / sf.CALIBRATION_JSON, cal_doc)
    t_cal, c_cal = time.perf_counter() - t0, time.process_time() - c0
    levels = [lv for lv in record["levels"] if lv.get("status") == "captured"]
    skipped = [lv for lv in record["levels"] if lv.get("status") != "captured"]
    for lv in skipped:
        warnings.append(f"level {lv.get('index')} (z = {1000 * float(lv.get('z_m', 0)):.1f} mm) was not captured "
                        f"({lv.get('status')}); it is missing from the surface")
    if not levels:
        raise InputError(f"{scan_dir}: no captured levels to process")
    merged: list[MergedSection] = []
    per_level = []
    t1, c1 = time.perf_counter(), time.process_time()
    for i, lv in enumerate(levels):
        m, warn, stats = extract_level(scan_dir, rig, calibs, lv, workers)
        warnings.extend(warn)
        merged.append(m)
        per_level.append({"index": int(lv["index"]), "z_m": m.z, "points": int(len(m.xy)),
                          "coverage": m.coverage, "coverage_deg": 360.0 * m.coverage, "points_per_camera": stats})
        _say(progress, f"level {i + 1}/{len(levels)}: z = {1000 * m.z:.1f} mm, {len(m.xy)} points, "
                       f"coverage {100 * m.coverage:.0f} %")
    t_stripes, c_stripes = time.perf_counter() - t1, time.process_time() - c1
    # Levels for the surface: from the top down to the first level below the cloth. That empty level
    # still says something (the hem ends above it everywhere), so it is kept, closed by the curtain, as
    # the outline of all that hangs above it; further empty levels would be copies of it.
    below = sorted([m for m in merged if m.z < 0], key=lambda m: -m.z)
    lit = [i for i, m in enumerate(below) if len(m.xy) > 0]
    usable = below[: lit[-1] + 2] if lit else []
    if not lit or len(below[lit[0]].xy) < 20:
        usable = []
    for m in merged:
        if m not in usable:
            warnings.append(f"level z = {1000 * m.z:.1f} mm is below the cloth (or above the pedestal top) and is "
                            f"left out of the surface")
    if len(usable) < 2:
        raise InputError(f"{scan_dir}: only {len(usable)} level(s) gave a section; need at least 2 for a surface")
    s = record.get("sample", {}) or {}
    meta = SampleMeta(sample_diameter_m=float(s.get("sample_diameter_m") or rig.sample_diameter_m),
                      pedestal_diameter_m=float(s.get("pedestal_diameter_m") or rig.pedestal_diameter_m),
                      areal_density_kg_m2=s.get("areal_density_kg_m2"),
                      warp_angle_deg=float(s.get("warp_angle_deg") or 0.0))
    # open arcs below the hem are closed by the hem's curtain, as the geometry core closes mesh sections
    phi_c, r_c, filled = curtain_profiles(usable, bins=curtain_bins, hem_extrapolation="measured",
                                          max_gap_bins=3 if curtain_bins > 720 else 0)
    if curtain_bins > 720:
        phi_c, r_c, filled = resample_profiles(r_c, filled, curtain_bins // 720)
    sections = []
    for m, rr, ff in zip(usable, r_c, filled):
        ok = np.isfinite(rr)
        if ok.sum() < 20:
            raise InputError(f"{scan_dir}: level z = {1000 * m.z:.1f} mm covers only {ok.sum()} of {len(rr)} "
                             f"angles even with the levels above; the scan's views are missing")
        sections.append((phi_c[ok], rr[ok]))
        for p in per_level:
            if abs(p["z_m"] - m.z) < 1e-9:
                p["curtain_fraction"] = float(ff.mean())
    analysis = analyse_sections([m.z for m in usable], sections, meta, curtain=filled,
                                name=str(s.get("name") or scan_dir.resolve().name))
    write_sections(scan_dir / sf.SECTIONS_NPZ, merged, analysis, ([m.z for m in usable], phi_c, r_c, filled))
    atomic_write(scan_dir / sf.SURFACE_PLY, lambda tmp: analysis.surface.to_trimesh().export(str(tmp), file_type="ply"))
    capture = analysis.to_dict()
    # dc_percent is the geometry core's, from the surface outline, as for any other INPUT (DESIGN §1: the
    # same code from "section" on). An envelope of the raw profiles was used here before the core's outline
    # rule was fixed; on fabrics 5 and 8 of cusick_bdp the two now agree within 0.01 points.
    seen = np.isfinite(r_c).any(axis=0).mean()
    if seen < 1.0:
        warnings.append(f"the levels cover only {100 * seen:.0f} % of the turn; dc_percent interpolates the rest")
    coverage_step, coarse = coarse_levels_warning([m.z for m in usable], [m.coverage for m in usable])
    if coarse:
        warnings.append(coarse)
    metrics = {"captures": [capture], "summary": summarise([capture]),
               "scan": {"calibration_method": cal_doc["method"], "levels": per_level,
                        "level_plan": record.get("level_plan", "rig"), "curtain_bins": curtain_bins,
                        "coverage_median": float(np.median([p["coverage"] for p in per_level])),
                        "coverage_step_max": coverage_step,  # > COARSE_COVERAGE_STEP: the coarse-levels warning
                        "warnings": warnings,
                        "seconds": {"calibration": t_cal, "stripes_and_merge": t_stripes,
                                    "total": time.perf_counter() - t0},
                        # CPU time of this process (all threads): what the stages cost on an idle machine
                        "cpu_seconds": {"calibration": c_cal, "stripes_and_merge": c_stripes,
                                        "total": time.process_time() - c0}}}
    atomic_write_json(scan_dir / sf.METRICS_JSON, metrics)
    for w in warnings:
        _say(progress, f"warning: {w}")
    return metrics


