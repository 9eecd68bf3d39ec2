"""Session-13 audit of the ``workbench`` command line (docs/audit_session13.md).

Runs the DESIGN §5 commands with bad inputs (and the quick good ones) as a first-time user would, one process at
a time under ``nice -n 5``, and records for each: exit code, the stderr lines, whether a traceback showed, whether
``--json -`` printed valid JSON, and the child's CPU time. Fixtures (a PNG, empty and truncated files, NaN and
one-level sections, a drape off its pedestal, a read-only folder) are made under --work.

    PYTHONPATH=$PWD python benchmarks/audit_cli13.py --work /tmp/audit15 --scan /tmp/audit15/scan \
        --out benchmarks/results/audit_session13_bad.jsonl [--only NAME_SUBSTRING]

The read-only folder is a read-only tmpfs mounted at WORK/ro beforehand (as root, chmod does not stop a write):
``mkdir -p WORK/ro && mount -t tmpfs -o ro tmpfs WORK/ro``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = Path("/work/shared/data/cusick_bdp")
PY = sys.executable


def make_fixtures(work: Path, scan: Path | None) -> dict:
    """Bad inputs of every kind the brief lists; returns name -> path."""
    import cv2
    import trimesh

    fx = work / "fixtures"
    fx.mkdir(parents=True, exist_ok=True)
    for made in ("no_dir", "no_dir_scan"):  # folders that must not exist (an earlier run's scan made one)
        shutil.rmtree(work / made, ignore_errors=True)
    f = {}
    f["png"] = fx / "picture.png"
    cv2.imwrite(str(f["png"]), np.zeros((8, 8), np.uint8))
    f["png_as_ply"] = fx / "picture_as.ply"
    shutil.copy(f["png"], f["png_as_ply"])
    f["png_as_npz"] = fx / "picture_as.npz"
    shutil.copy(f["png"], f["png_as_npz"])
    f["png_as_json"] = fx / "picture_as.json"
    shutil.copy(f["png"], f["png_as_json"])
    for ext in ("ply", "npz", "json", "obj"):
        f[f"empty_{ext}"] = fx / f"empty.{ext}"
        f[f"empty_{ext}"].write_bytes(b"")
    raw = (DATA / "fabric_01.npz").read_bytes()
    f["trunc_npz"] = fx / "fabric_trunc.npz"
    f["trunc_npz"].write_bytes(raw[: len(raw) // 2])
    ply = (REPO / "assets" / "demo_drape.ply").read_bytes()
    f["trunc_ply"] = fx / "drape_trunc.ply"
    f["trunc_ply"].write_bytes(ply[: len(ply) // 2])
    demo = trimesh.load(REPO / "assets" / "demo_drape.ply", process=False)
    off = demo.copy()
    off.vertices[:, 0] += 0.12  # 12 cm off the pedestal axis
    f["off_pedestal"] = fx / "off_pedestal.ply"
    off.export(f["off_pedestal"])
    lifted = demo.copy()
    lifted.vertices[:, 2] += 0.05  # hangs from 5 cm above the pedestal top
    f["lifted"] = fx / "lifted.ply"
    lifted.export(f["lifted"])
    # a flat 30 cm disc at z = 0: a sample lying flat, "not draped" (DC 100 %)
    disc = trimesh.creation.cylinder(radius=0.15, height=1e-3, sections=96)
    top = disc.vertices[:, 2] > 0
    keep = np.all(top[disc.faces], axis=1)
    flat = trimesh.Trimesh(disc.vertices, disc.faces[keep], process=True)
    flat.remove_unreferenced_vertices()
    flat.vertices[:, 2] = 0.0
    f["flat_disc"] = fx / "flat_disc.ply"
    flat.export(f["flat_disc"])
    nan = demo.copy()
    v = nan.vertices.copy()
    v[:] = np.nan
    f["nan_mesh"] = fx / "nan_mesh.ply"
    trimesh.Trimesh(v, demo.faces, process=False).export(f["nan_mesh"])
    # npz in the shared format but with NaN vertices
    d = dict(np.load(DATA / "fabric_01.npz"))
    d["vertices"] = np.full_like(d["vertices"], np.nan)
    f["nan_npz"] = fx / "fabric_nan.npz"
    np.savez(f["nan_npz"], **d)
    f["plain_dir"] = fx / "empty_folder"
    f["plain_dir"].mkdir(exist_ok=True)
    f["json_dir"] = fx / "a_folder.json"
    f["json_dir"].mkdir(exist_ok=True)
    f["glb_dir"] = fx / "a_folder.glb"
    f["glb_dir"].mkdir(exist_ok=True)
    f["ro"] = work / "ro"
    if scan is not None and (scan / "sections.npz").is_file():
        f.update(_section_fixtures(fx, scan))
    return {k: str(v) for k, v in f.items() if v is not None}


def _section_fixtures(fx: Path, scan: Path) -> dict:
    """Scan folders whose sections.npz is all NaN, or holds a single level."""
    out = {}
    sec = dict(np.load(scan / "sections.npz", allow_pickle=False))
    for kind in ("nan_sections", "one_level"):
        dst = fx / kind
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(scan, dst, ignore=shutil.ignore_patterns("images"))
        d = {k: v.copy() for k, v in sec.items()}
        if kind == "nan_sections":
            for k, v in d.items():
                if v.dtype.kind == "f" and not (k.lower().endswith("z_m") or k.endswith("phi")):
                    v[...] = np.nan
        else:
            d = _keep_first_level(d)
        np.savez(dst / "sections.npz", **d)
        out[kind] = dst
    return out


def _keep_first_level(d: dict) -> dict:
    """sections.npz (scanner_io.pipeline.write_sections): per-level rows along axis 0 and ``LKK_*`` point
    arrays; keep level 0 only."""
    n = len(d["z_m"])
    out = {}
    for k, v in d.items():
        if re.match(r"L\d\d_", k):
            if k.startswith("L00_"):
                out[k] = v
        elif v.ndim and len(v) == n and k != "profile_phi":
            out[k] = v[:1]
        else:
            out[k] = v
    return out


def run_case(name: str, argv: list[str], expect: int = 2, timeout: float = 600, stdin: str | None = None,
             env: dict | None = None) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    try:
        proc = subprocess.run(["nice", "-n", "5", PY, "-m", "workbench", *argv], capture_output=True, text=True,
                              timeout=timeout, cwd=REPO, env=full_env, input=stdin)
        rc, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, out, err = "timeout", exc.stdout or "", exc.stderr or ""
        out = out.decode() if isinstance(out, bytes) else out
        err = err.decode() if isinstance(err, bytes) else err
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    lines = [l for l in err.splitlines() if l.strip()]
    json_ok = None
    if "--json" in argv and argv[argv.index("--json") + 1] == "-" and rc == 0:
        try:
            json.loads(out)
            json_ok = True
        except ValueError:
            json_ok = False
    error_lines = [l for l in lines if l.startswith("error:")]
    record = {
        "name": name, "argv": argv, "rc": rc, "expect_rc": expect,
        "ok": rc == expect and (expect == 0 or (len(error_lines) == 1 and lines[-1].startswith("error:")
                                                 and "Traceback" not in err)),
        "traceback": "Traceback" in err, "stderr_lines": len(lines), "error_lines": error_lines,
        "stderr_tail": lines[-3:], "stdout_bytes": len(out), "stdout_json_valid": json_ok,
        "cpu_s": round((after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime), 2),
        "wall_s": round(time.perf_counter() - t0, 2), "load_avg": os.getloadavg()[0],
    }
    return record


REQUIRED = {  # DESIGN §5's fields, as paths into the JSON ("captures.0.levels.0.a" etc.)
    "measure": ["captures.0.name", "captures.0.dc_percent", "captures.0.nodes", "captures.0.drape_height_mm",
                "captures.0.levels.0.z_m", "captures.0.levels.0.a", "captures.0.levels.0.b",
                "summary.dc_percent_mean", "summary.dc_percent_sd", "summary.nodes_counts"],
    "simulate": ["dc_percent", "nodes", "converged", "steps", "seconds"],
    "fit": ["model", "params.bending_length_m", "quality.rms_radial_mm", "quality.dc_percent_measured",
            "quality.dc_percent_sim", "quality.nodes_measured", "quality.nodes_sim", "simulations", "seconds"],
    "discover": ["baseline.rms_radial_mm", "candidates.0.cause", "candidates.0.params", "candidates.0.rms_radial_mm",
                 "candidates.0.gain", "candidates.0.significant", "verdict.cause", "verdict.params", "verdict.gain"],
}


def missing_fields(command: str, data) -> list[str]:
    """The §5 fields of ``command`` that ``data`` lacks."""
    missing = []
    for path in REQUIRED.get(command, []):
        node = data
        for part in path.split("."):
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            elif isinstance(node, dict) and part in node:
                node = node[part]
            else:
                missing.append(path)
                break
    return missing


def good_case(name: str, argv: list[str], files: tuple = (), timeout: float = 600) -> dict:
    """Run a good command; check exit 0, the JSON on stdout, its §5 fields and that each output file opens."""
    import trimesh

    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(["nice", "-n", "5", PY, "-m", "workbench", *argv], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    rec = {"name": name, "argv": argv, "rc": proc.returncode, "expect_rc": 0,
           "cpu_s": round((after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime), 2),
           "wall_s": round(time.perf_counter() - t0, 2), "load_avg": os.getloadavg()[0],
           "stderr_lines": len(proc.stderr.splitlines()), "stderr_head": proc.stderr.splitlines()[:3],
           "stderr_tail": proc.stderr.splitlines()[-3:], "traceback": "Traceback" in proc.stderr}
    data = None
    if "--json" in argv and argv[argv.index("--json") + 1] == "-":
        try:
            data = json.loads(proc.stdout)
        except ValueError as exc:
            rec["stdout_json_error"] = str(exc)[:200]
    elif "--json" in argv:
        try:
            data = json.loads(Path(argv[argv.index("--json") + 1]).read_text())
        except (OSError, ValueError) as exc:
            rec["json_file_error"] = str(exc)[:200]
    rec["json_valid"] = data is not None
    rec["missing_fields"] = missing_fields(argv[0], data) if data is not None else None
    opened = {}
    for path in files:
        try:
            loaded = trimesh.load(path, process=False)
            opened[path] = (f"{type(loaded).__name__}: " +
                            (f"{len(loaded.vertices)} vertices" if hasattr(loaded, "vertices") else
                             f"{len(loaded.geometry)} meshes, "
                             f"{sum(len(g.vertices) for g in loaded.geometry.values())} vertices"))
        except Exception as exc:  # noqa: BLE001 - report any failure to open
            opened[path] = f"FAILED {type(exc).__name__}: {exc}"
    rec["files"] = opened
    rec["ok"] = (proc.returncode == 0 and rec["json_valid"] and not rec["missing_fields"]
                 and all(not v.startswith("FAILED") for v in opened.values()))
    if data is not None and name.startswith("measure"):
        rec["summary"] = data.get("summary")
    elif data is not None:
        rec["result"] = {k: data.get(k) for k in ("dc_percent", "nodes", "converged", "steps", "seconds", "model",
                                                  "quality", "simulations", "verdict", "params") if k in data}
        quality = rec["result"].get("quality")
        if isinstance(quality, dict):  # keep the result file small: no per-angle example, no floor table
            rec["result"]["quality"] = {k: v for k, v in quality.items() if k not in ("sections_example", "rms_floor")}
    return rec


def good_cases(work: Path, scan: Path) -> list[tuple]:
    """(name, argv, files to open) of the documented good invocations (the quick and light ones)."""
    fab = str(DATA / "fabric_01.npz")
    w = str(work)
    return [
        ("measure/scan", ["measure", str(scan), "--json", "-"], ()),
        ("measure/fabric_01", ["measure", fab, "--json", f"{w}/measure_good.json"], ()),
        ("measure/obj", ["measure", str(DATA / "obj" / "Fabric_3_Sample_1_Capture_1.obj"), "--json", "-",
                         "--surface", f"{w}/surface.glb"], (f"{w}/surface.glb",)),
        ("simulate/bending-length", ["simulate", "--bending-length", "0.03", "--out", f"{w}/sim_c.ply", "--json", "-"],
         (f"{w}/sim_c.ply",)),
        ("simulate/rigidity+density+aniso", ["simulate", "--bending-rigidity", "2e-5", "--density", "0.2",
                                             "--anisotropy", "2", "--axis-deg", "30", "--out", f"{w}/sim_b.glb",
                                             "--json", "-"], (f"{w}/sim_b.glb",)),
        ("fit/fabric_05", ["fit", str(DATA / "fabric_05.npz"), "--json", f"{w}/fit_good.json",
                           "--export", f"{w}/fit_export.json"], ()),
        ("db/info", ["db", "info", "--json", "-"], ()),
        ("tryon/skirt-export", ["tryon", "--params", f"{w}/fit_export.json", "--out", f"{w}/tryon.glb",
                                "--max-steps", "300", "--json", "-"], (f"{w}/tryon.glb",)),
        ("tryon/skirt-fitjson-ply", ["tryon", "--params", f"{w}/fit_good.json", "--out", f"{w}/tryon.ply",
                                     "--max-steps", "300", "--json", "-"], (f"{w}/tryon.ply",)),
        ("bench/measure-quick", ["bench", "measure", "--quick", "--json", "-"], ()),
        ("discover/fabric_01", ["discover", fab, "--json", f"{w}/discover_good.json",
                                "--report", f"{w}/disc_report"], ()),
    ]


def bad_cases(f: dict, work: Path) -> list[tuple]:
    """(name, argv) of bad inputs; every one must exit 2 with one 'error:' line."""
    fab = str(DATA / "fabric_01.npz")
    demo = str(REPO / "assets" / "demo_drape.ply")
    t = str(work / "out")
    c = []
    # measure
    for key in ("png", "png_as_ply", "png_as_npz", "empty_ply", "empty_npz", "empty_obj", "trunc_npz",
                "trunc_ply", "off_pedestal", "lifted", "flat_disc", "nan_mesh", "nan_npz", "plain_dir",
                "nan_sections", "one_level"):
        if key in f:
            c.append((f"measure/{key}", ["measure", f[key], "--json", "-"]))
    c.append(("measure/missing", ["measure", str(work / "nope.ply"), "--json", "-"]))
    for v in ("0", "-3", "nan", "1"):
        c.append((f"measure/levels={v}", ["measure", demo, "--levels", v, "--json", "-"]))
    for v in ("-1", "nan", "100"):
        c.append((f"measure/order={v}", ["measure", demo, "--order", v, "--json", "-"]))
    for v in ("-1", "nan", "inf"):
        c.append((f"measure/smoothing={v}", ["measure", demo, "--smoothing", v, "--json", "-"]))
    c.append(("measure/shadow=nonsense", ["measure", demo, "--shadow", "fast", "--json", "-"]))
    c.append(("measure/json-missing-dir", ["measure", demo, "--json", str(work / "no_dir" / "m.json")]))
    c.append(("measure/json-readonly", ["measure", demo, "--json", str(Path(f["ro"]) / "m.json")]))
    c.append(("measure/json-is-dir", ["measure", demo, "--json", f["json_dir"]]))
    c.append(("measure/surface-readonly", ["measure", demo, "--surface", str(Path(f["ro"]) / "s.ply"), "--json", "-"]))
    c.append(("measure/surface-bad-ext", ["measure", demo, "--surface", str(work / "s.png"), "--json", "-"]))
    c.append(("measure/report-readonly", ["measure", demo, "--report", str(Path(f["ro"]) / "rep"), "--json", "-"]))
    # simulate (bad numbers for every numeric flag)
    base = ["simulate", "--bending-length", "0.03", "--max-steps", "50", "--json", "-"]
    for v in ("0", "-0.01", "nan", "inf"):
        c.append((f"simulate/bending-length={v}", ["simulate", "--bending-length", v, "--json", "-"]))
        c.append((f"simulate/bending-rigidity={v}", ["simulate", "--bending-rigidity", v, "--density", "0.2",
                                                      "--json", "-"]))
        c.append((f"simulate/density={v}", ["simulate", "--bending-rigidity", "1e-5", "--density", v, "--json", "-"]))
        for flag in ("--anisotropy", "--sample-diameter", "--pedestal-diameter", "--spacing", "--dt"):
            c.append((f"simulate/{flag[2:]}={v}", [*base, flag, v]))
    for v in ("nan", "inf"):
        c.append((f"simulate/axis-deg={v}", [*base, "--axis-deg", v]))
        c.append((f"simulate/offset-mm={v}", [*base, "--offset-mm", v, "0"]))
    for v in ("-1", "nan"):
        c.append((f"simulate/softening={v}", [*base, "--softening", v]))
    for v in ("0", "-1", "nan"):
        c.append((f"simulate/shear-ratio={v}", [*base, "--shear-ratio", v]))
    for v in ("0", "-5"):
        c.append((f"simulate/max-steps={v}", ["simulate", "--bending-length", "0.03", "--max-steps", v, "--json", "-"]))
    c.append(("simulate/pedestal>=sample", [*base, "--sample-diameter", "0.18", "--pedestal-diameter", "0.30"]))
    c.append(("simulate/sample-in-mm", [*base, "--sample-diameter", "300", "--pedestal-diameter", "180"]))
    c.append(("simulate/rigidity-no-density", ["simulate", "--bending-rigidity", "1e-5", "--json", "-"]))
    c.append(("simulate/both", ["simulate", "--bending-length", "0.03", "--bending-rigidity", "1e-5", "--json", "-"]))
    c.append(("simulate/neither", ["simulate", "--json", "-"]))
    c.append(("simulate/no-json", ["simulate", "--bending-length", "0.03"]))
    c.append(("simulate/device=gpu", [*base, "--device", "gpu"]))
    c.append(("simulate/device=cuda", [*base, "--device", "cuda"]))
    c.append(("simulate/bend-form=nonsense", [*base, "--bend-form", "cubic"]))
    c.append(("simulate/out-bad-ext", [*base, "--out", str(work / "m.png")]))
    c.append(("simulate/out-missing-dir", [*base, "--out", str(work / "no_dir" / "m.ply")]))
    c.append(("simulate/out-readonly", [*base, "--out", str(Path(f["ro"]) / "m.ply")]))
    c.append(("simulate/json-readonly", ["simulate", "--bending-length", "0.03", "--max-steps", "50", "--json",
                                         str(Path(f["ro"]) / "s.json")]))
    c.append(("simulate/json-is-dir", ["simulate", "--bending-length", "0.03", "--max-steps", "50", "--json",
                                       f["json_dir"]]))
    c.append(("simulate/bending-length=abc", ["simulate", "--bending-length", "abc", "--json", "-"]))
    c.append(("simulate/seed=abc", [*base, "--seed", "abc"]))
    c.append(("simulate/huge-bending-length", ["simulate", "--bending-length", "5", "--max-steps", "50",
                                               "--json", "-"]))
    # fit (bad input only: each must be refused before any simulation)
    for key in ("png", "png_as_npz", "empty_npz", "empty_json", "png_as_json", "trunc_npz", "off_pedestal",
                "nan_npz", "flat_disc", "plain_dir", "nan_sections", "one_level"):
        if key in f:
            c.append((f"fit/{key}", ["fit", f[key], "--json", "-"]))
    c.append(("fit/missing", ["fit", str(work / "nope.npz"), "--json", "-"]))
    for v in ("0", "-0.1", "nan"):
        c.append((f"fit/density={v}", ["fit", fab, "--density", v, "--json", "-"]))
        c.append((f"fit/shadow-weight={v}" if v != "0" else "fit/mean-weight=-1",
                  ["fit", fab, *(["--shadow-weight", v] if v != "0" else ["--mean-weight", "-1"]), "--json", "-"]))
        c.append((f"fit/max-simulations={v}", ["fit", fab, "--max-simulations", v, "--json", "-"]))
    for flag in ("--rounds", "--final-seeds", "--seeds-per-candidate", "--max-captures"):
        c.append((f"fit/{flag[2:]}=-1", ["fit", fab, flag, "-1", "--json", "-"]))
    c.append(("fit/mean-weight=nan", ["fit", fab, "--mean-weight", "nan", "--json", "-"]))
    c.append(("fit/axis-deg=nan", ["fit", fab, "--axis-deg", "nan", "--json", "-"]))
    c.append(("fit/fine-spacing=-1", ["fit", fab, "--fine-spacing", "-1", "--json", "-"]))
    c.append(("fit/model=nonsense", ["fit", fab, "--model", "cubic", "--json", "-"]))
    c.append(("fit/db-missing", ["fit", fab, "--db", str(work / "nope.sqlite"), "--json", "-"]))
    c.append(("fit/db-png", ["fit", fab, "--db", f["png"], "--json", "-"]))
    c.append(("fit/db-empty", ["fit", fab, "--db", f["empty_npz"], "--json", "-"]))
    c.append(("fit/json-readonly", ["fit", fab, "--json", str(Path(f["ro"]) / "f.json")]))
    c.append(("fit/json-is-dir", ["fit", fab, "--json", f["json_dir"]]))
    c.append(("fit/json-missing-dir", ["fit", fab, "--json", str(work / "no_dir" / "f.json")]))
    c.append(("fit/export-readonly", ["fit", fab, "--export", str(Path(f["ro"]) / "e.json"), "--json", "-"]))
    c.append(("fit/device=gpu", ["fit", fab, "--device", "gpu", "--json", "-"]))
    # discover (bad input only)
    for key in ("png", "empty_npz", "trunc_npz", "off_pedestal", "nan_npz", "one_level"):
        if key in f:
            c.append((f"discover/{key}", ["discover", f[key], "--json", "-"]))
    c.append(("discover/missing", ["discover", str(work / "nope.npz"), "--json", "-"]))
    c.append(("discover/one-capture", ["discover", demo, "--json", "-"]))
    c.append(("discover/json-readonly", ["discover", fab, "--json", str(Path(f["ro"]) / "d.json")]))
    c.append(("discover/json-is-dir", ["discover", fab, "--json", f["json_dir"]]))
    c.append(("discover/report-readonly", ["discover", fab, "--report", str(Path(f["ro"]) / "rep"), "--json", "-"]))
    c.append(("discover/base-fit-png", ["discover", fab, "--base-fit", f["png_as_json"], "--json", "-"]))
    c.append(("discover/base-fit-missing", ["discover", fab, "--base-fit", str(work / "nope.json"), "--json", "-"]))
    # db
    c.append(("db/info-missing", ["db", "info", str(work / "nope.sqlite")]))
    c.append(("db/info-png", ["db", "info", f["png"]]))
    c.append(("db/info-empty", ["db", "info", f["empty_npz"]]))
    c.append(("db/info-json-readonly", ["db", "info", "--json", str(Path(f["ro"]) / "i.json")]))
    c.append(("db/info-json-is-dir", ["db", "info", "--json", f["json_dir"]]))
    c.append(("db/nonsense", ["db", "rebuild"]))
    c.append(("db/none", ["db"]))
    c.append(("db/build-out-readonly", ["db", "build", "--out", str(Path(f["ro"]) / "x.sqlite"),
                                             "--sets", "1", "--seeds-per-set", "1", "--max-steps", "50"]))
    # tryon (every case with a small step budget: one that is wrongly accepted ends in seconds)
    t_ok = str(work / "t.glb")
    for key in ("png", "empty_json", "png_as_json", "json_dir"):
        c.append((f"tryon/params-{key}", ["tryon", "--params", f[key], "--out", t_ok]))
    c.append(("tryon/params-missing", ["tryon", "--params", str(work / "nope.json"), "--out", t_ok]))
    c.append(("tryon/params-measure-json", ["tryon", "--params", str(work / "measure_good.json"), "--out", t_ok]))
    ex = str(work / "fit_export.json")
    c.append(("tryon/garment=nonsense", ["tryon", "--params", ex, "--garment", "trousers", "--out", t_ok]))
    c.append(("tryon/out-bad-ext", ["tryon", "--params", ex, "--out", str(work / "t.png")]))
    c.append(("tryon/out-missing-dir", ["tryon", "--params", ex, "--out", str(work / "no_dir" / "t.glb")]))
    c.append(("tryon/out-readonly", ["tryon", "--params", ex, "--out", str(Path(f["ro"]) / "t.glb"),
                                     "--max-steps", "20"]))
    c.append(("tryon/out-is-dir", ["tryon", "--params", ex, "--out", f["glb_dir"], "--max-steps", "20"]))
    c.append(("tryon/json-readonly", ["tryon", "--params", ex, "--out", t_ok, "--max-steps", "20", "--json",
                                      str(Path(f["ro"]) / "t.json")]))
    c.append(("tryon/json-is-dir", ["tryon", "--params", ex, "--out", t_ok, "--max-steps", "20",
                                    "--json", f["json_dir"]]))
    for flag in ("--length", "--spacing", "--membrane-stiffness"):
        for v in ("0", "-1", "nan"):
            c.append((f"tryon/{flag[2:]}={v}", ["tryon", "--params", ex, "--out", t_ok, flag, v]))
    for v in ("0", "-1"):
        c.append((f"tryon/max-steps={v}", ["tryon", "--params", ex, "--out", t_ok, "--max-steps", v]))
    for v in ("height=-1", "waist=nan", "bust=0.9,bust=1.0", "nonsense", "height=1.68,hip=0.1"):
        c.append((f"tryon/body={v}", ["tryon", "--params", ex, "--out", t_ok, "--body", v]))
    c.append(("tryon/length-too-long", ["tryon", "--params", ex, "--out", t_ok, "--length", "3"]))
    c.append(("tryon/device=gpu", ["tryon", "--params", ex, "--out", t_ok, "--device", "gpu"]))
    # scan
    c = [(n, a + ["--max-steps", "20"]) if a[0] == "tryon" and "--max-steps" not in a else (n, a) for n, a in c]
    # scan
    c.append(("scan/out-readonly", ["scan", "--out", str(Path(f["ro"]) / "s"), "--levels", "2", "--scale", "0.1"]))
    c.append(("scan/out-is-file", ["scan", "--out", f["png"], "--levels", "2", "--scale", "0.1"]))
    c.append(("scan/out-existing-scan", ["scan", "--out", str(work / "scan"), "--levels", "2", "--scale", "0.1"]))
    c.append(("scan/out-missing-parent", ["scan", "--out", str(work / "no_dir_scan" / "deeper" / "s"), "--levels", "2",
                                          "--scale", "0.1", "--no-process"]))
    for key in ("png", "empty_ply", "trunc_ply", "off_pedestal", "nan_mesh"):
        c.append((f"scan/drape-mesh-{key}", ["scan", "--out", str(work / f"s_{key}"), "--drape-mesh", f[key],
                                            "--levels", "2", "--scale", "0.1"]))
    c.append(("scan/drape-mesh-missing", ["scan", "--out", str(work / "s_missing"), "--drape-mesh",
                                          str(work / "nope.ply"), "--levels", "2", "--scale", "0.1"]))
    for v in ("0", "-1"):
        c.append((f"scan/levels={v}", ["scan", "--out", str(work / f"s_lv{v}"), "--levels", v, "--scale", "0.1"]))
    for v in ("0", "-0.5", "nan", "2"):
        c.append((f"scan/scale={v}", ["scan", "--out", str(work / f"s_sc{v}"), "--levels", "2", "--scale", v]))
    for v in ("0", "-1", "nan"):
        c.append((f"scan/exposure={v}", ["scan", "--out", str(work / f"s_ex{v}"), "--levels", "2", "--scale", "0.1",
                                         "--exposure", v]))
        c.append((f"scan/density={v}", ["scan", "--out", str(work / f"s_de{v}"), "--levels", "2", "--scale", "0.1",
                                        "--density", v]))
        c.append((f"scan/timeout={v}", ["scan", "--out", str(work / f"s_to{v}"), "--levels", "2", "--scale", "0.1",
                                        "--timeout", v]))
    c.append(("scan/levels-z-above-pedestal", ["scan", "--out", str(work / "s_lz"), "--levels-z", "0.05,0.1",
                                               "--scale", "0.1"]))
    c.append(("scan/levels-z-nan", ["scan", "--out", str(work / "s_lzn"), "--levels-z", "nan,-0.02", "--scale", "0.1"]))
    c.append(("scan/levels-z-text", ["scan", "--out", str(work / "s_lzt"), "--levels-z", "a,b", "--scale", "0.1"]))
    c.append(("scan/rig=nonsense", ["scan", "--out", str(work / "s_rig"), "--rig", "usb"]))
    c.append(("scan/camera=nonsense", ["scan", "--out", str(work / "s_cam"), "--camera", "webcam", "--scale", "0.1"]))
    c.append(("scan/serial-no-port", ["scan", "--out", str(work / "s_ser"), "--rig", "serial", "--camera", "virtual"]))
    c.append(("scan/serial-bad-port", ["scan", "--out", str(work / "s_ser2"), "--rig", "serial", "--port",
                                       str(work / "no_such_tty"), "--camera", "virtual", "--levels", "2",
                                       "--scale", "0.1"]))
    c.append(("scan/resume-nothing", ["scan", "--out", str(work / "s_res"), "--resume"]))
    c.append(("scan/rig-file-png", ["scan", "--out", str(work / "s_rf"), "--rig-file", f["png"], "--levels", "2"]))
    c.append(("scan/json-is-dir", ["scan", "--out", str(work / "s_jd"), "--levels", "2", "--scale", "0.1",
                                   "--no-process", "--json", f["json_dir"]]))
    c.append(("scan/json-readonly", ["scan", "--out", str(work / "s_jr"), "--levels", "2", "--scale", "0.1",
                                     "--no-process", "--json", str(Path(f["ro"]) / "s.json")]))
    # bench
    c.append(("bench/nonsense", ["bench", "speed", "--json", "-"]))
    c.append(("bench/json-readonly", ["bench", "measure", "--quick", "--json", str(Path(f["ro"]) / "b.json")]))
    c.append(("bench/json-is-dir", ["bench", "measure", "--quick", "--json", f["json_dir"]]))
    c.append(("bench/device=gpu", ["bench", "sim", "--quick", "--device", "gpu", "--json", "-"]))
    # serve (refused before serving)
    for v in ("0", "-1", "70000", "abc"):
        c.append((f"serve/port={v}", ["serve", "--port", v]))
    c.append(("serve/rig=nonsense", ["serve", "--rig", "usb"]))
    c.append(("serve/host-nonsense", ["serve", "--host", "999.1.1.1", "--port", "18099"]))
    c.append(("serve/scale=0", ["serve", "--scale", "0", "--port", "18098"]))
    c.append(("serve/data-missing", ["serve", "--data", str(work / "nope"), "--port", "18097"]))
    c.append(("serve/serial-no-port", ["serve", "--rig", "serial", "--port", "18096"]))
    # the top level
    c.append(("top/no-command", []))
    c.append(("top/unknown-command", ["scna"]))
    return c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/audit15")
    ap.add_argument("--scan", default=None, help="a finished scan folder (for the sections fixtures)")
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "audit_session13_bad.jsonl"))
    ap.add_argument("--only", default=None, help="run only cases whose name contains this (several: comma-separated)")
    ap.add_argument("--timeout", type=float, default=120)
    ap.add_argument("--good", default=None, help="run the good cases whose name contains this ('all' = every one)")
    args = ap.parse_args()
    work = Path(args.work)
    if args.good:
        scan = Path(args.scan or work / "scan")
        with open(args.out, "a") as fh:
            for name, argv, files in good_cases(work, scan):
                if args.good != "all" and args.good not in name:
                    continue
                rec = good_case(name, argv, files)
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                print(("ok " if rec["ok"] else "BAD ") + json.dumps(rec)[:1500], flush=True)
        return
    fixtures = make_fixtures(work, Path(args.scan) if args.scan else None)
    cases = bad_cases(fixtures, work)
    if args.only:
        cases = [c for c in cases if any(part in c[0] for part in args.only.split(","))]
    with open(args.out, "a") as fh:
        for name, argv in cases:
            # a serve case that is not refused serves until killed: a short limit
            rec = run_case(name, argv, expect=2, timeout=25 if name.startswith("serve/") else args.timeout)
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            flag = "ok " if rec["ok"] else "BAD"
            print(f"{flag} {name}: rc={rec['rc']} lines={rec['stderr_lines']} tb={rec['traceback']} "
                  f"cpu={rec['cpu_s']}s | {rec['stderr_tail'][-1][:160] if rec['stderr_tail'] else ''}", flush=True)


if __name__ == "__main__":
    main()
