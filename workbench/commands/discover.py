"""``workbench discover INPUT --json OUT [--report DIR] [--seed S]``: what the base simulation gets wrong, the
named cause and the held-out gain of the extended model (DESIGN §5, docs/discovery.md)."""

from __future__ import annotations

import json
import math
import re
import sys
import time
from pathlib import Path

from scanner_io.errors import InputError


def add_parser(sub):
    p = sub.add_parser("discover", help="find what the simulation gets wrong and name the physical cause",
                       description="Residuals of the base (isotropic linear) model per level and harmonic, phase "
                                   "locking across captures, and a leave-one-capture-out comparison of the "
                                   "catalogue's causes. INPUT is a mesh, sample-set folder, fabric_NN.npz, scan "
                                   "folder or 'workbench measure' JSON with at least 3 captures.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("--json", metavar="OUT", required=True, help="write the result JSON here ('-' = stdout)")
    p.add_argument("--report", metavar="DIR", help="also write an HTML report with plots into this folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the response simulations' perturbations")
    p.add_argument("--base-fit", metavar="FIT_JSON", help="'workbench fit' output to take the bending length from")
    p.add_argument("--bending-length", type=float, metavar="M", help="bending length of the base model (m)")
    p.add_argument("--seeds", type=int, default=3, help="drapes per response simulation (default 3)")
    p.add_argument("--spacing", type=float, default=0.01, help="simulation grid spacing in m (default 0.01)")
    p.add_argument("--max-captures", type=int, default=24, help="use at most this many captures (0 = all)")
    p.add_argument("--device", default="cpu", help="Warp device: cpu or cuda")
    return p


# re-drapes of one specimen share its cut, so discovery holds them out together (sim.discovery.select.folds)
SPECIMEN_IN_NAME = re.compile(r"(?:sample|specimen)[_ -]?(\d+)", re.IGNORECASE)


def _spread(items, n: int):
    if not n or len(items) <= n:
        return list(items)
    idx = sorted({round(i * (len(items) - 1) / (n - 1)) for i in range(n)})
    return [items[i] for i in idx]


def load_captures(path: Path, max_captures: int):
    """(captures at the fit levels, meta): a measure JSON as given, anything else measured here."""
    from scanner_io.meshio import SampleMeta, load_sample_set
    from sim.discovery.placement import measure_placed_capture
    from sim.fitting.capture import check_capture, sections_surface_mesh

    if path.suffix.lower() == ".json" and path.is_file():
        try:
            data = json.loads(path.read_text())
        except ValueError as exc:
            raise InputError(f"{path}: not valid JSON ({exc})") from None
        caps = data.get("captures") if isinstance(data, dict) else None
        if not isinstance(caps, list) or not caps:
            raise InputError(f"{path}: a measure JSON needs a non-empty 'captures' list")
        caps = [check_capture(c, c.get("name", f"capture {k}")) for k, c in enumerate(caps)]
        meta = SampleMeta.from_dict(data["meta"]) if isinstance(data.get("meta"), dict) else SampleMeta()
        return _spread(caps, max_captures), meta
    sample = load_sample_set(path)
    out = []
    for cap in _spread(sample.captures, max_captures):
        # a scan folder has sections, not a mesh (DESIGN §4: a valid INPUT all the same): its surface is measured
        mesh = cap.mesh if cap.mesh is not None else sections_surface_mesh(cap.sections, sample.meta, cap.name)
        measured = measure_placed_capture(mesh, sample.meta, cap.name)
        specimen = SPECIMEN_IN_NAME.search(cap.name)  # e.g. the shared npz: Fabric_1_Sample_3_Capture_2.obj
        if specimen:
            measured["specimen"] = int(specimen.group(1))
        out.append(measured)
    return out, sample.meta


def _base_from_fit(path: Path) -> float:
    try:
        data = json.loads(path.read_text())
        c = float(data["params"]["bending_length_m"])
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{path}: not a 'workbench fit' JSON with params.bending_length_m") from None
    if not (math.isfinite(c) and c > 0):
        raise InputError(f"{path}: bending_length_m must be positive, got {c}")
    return c


def run(args):
    import contextlib

    from sim.solver import quiet_warp

    with contextlib.redirect_stdout(sys.stderr):  # Warp logs to stdout, where '--json -' writes
        quiet_warp()  # else its start-up banner (5 lines) and no-CUDA notice opened every discovery's stderr
        return _run(args)


def _run(args):
    from sim.discovery.pipeline import discover_captures
    from sim.discovery.response import SimSettings

    t0 = time.perf_counter()
    path = Path(args.input)
    if not path.exists():
        raise InputError(f"{path} does not exist (expected a mesh, sample-set folder, fabric_NN.npz, scan folder "
                         "or measure JSON)")
    if args.seeds < 1:
        raise InputError("--seeds must be at least 1")
    if args.max_captures < 0:
        raise InputError(f"--max-captures must be 0 (all) or more, got {args.max_captures}")
    if not (0.004 <= args.spacing <= 0.02):
        raise InputError(f"--spacing {args.spacing} m is outside 0.004-0.02 m")
    if args.bending_length is not None and not (math.isfinite(args.bending_length) and 0.003 <= args.bending_length <= 0.1):
        raise InputError(f"--bending-length {args.bending_length} m is outside 0.003-0.1 m")
    if args.report:
        report = Path(args.report)
        if report.exists() and not report.is_dir():
            raise InputError(f"--report {report} exists and is not a folder")
        from workbench.cli import check_output_folder

        check_output_folder(args.report, "--report")
    c, source = args.bending_length, "--bending-length" if args.bending_length else None
    if args.base_fit:
        c, source = _base_from_fit(Path(args.base_fit)), f"workbench fit ({args.base_fit})"
    captures, meta = load_captures(path, args.max_captures)
    seeds = [args.seed * 1000 + k for k in range(args.seeds)]
    result = discover_captures(captures, meta, c, source, seeds,
                               SimSettings(spacing=args.spacing, device=args.device, progress=True))
    base_captures = result.pop("_base_captures")
    result["input"] = {"path": str(path), "captures_used": len(captures)}
    result["seed"] = args.seed
    result["seconds"] = time.perf_counter() - t0
    if args.report:
        from sim.discovery.report import write_report

        result["report"] = str(write_report(Path(args.report), result, captures, base_captures))
    v = result["verdict"]
    sys.stderr.write(f"discover: verdict {v['cause']} {v.get('params', {})}, gain {v['gain']:.2f}, "
                     f"{result['simulations']} simulations, {result['seconds']:.0f} s\n")
    return result
