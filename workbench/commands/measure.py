"""``workbench measure INPUT --json OUT``: drape coefficient, nodes, Fourier levels of one or more drapes.

INPUT is a mesh file (OBJ/PLY/STL/GLB, pedestal frame, metres), a sample-set folder (mesh files plus
meta.json), a shared ``fabric_NN.npz`` or a processed scan folder. The JSON has the DESIGN §5 fields
(``captures[]`` with name, dc_percent, nodes, drape_height_mm, levels[{z_m, a, b}], and ``summary``).
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("measure", help="measure drapes: DC, nodes, Fourier levels, repeatability",
                       description=__doc__)
    p.add_argument("input", metavar="INPUT", help="mesh file, sample-set folder, fabric_NN.npz, sections CSV (scanner_io/sectionscsv.py) or scan folder")
    p.add_argument("--json", metavar="OUT", default=None, help="write the result as JSON here ('-' = stdout)")
    p.add_argument("--levels", type=int, default=10,
                   help="number of levels per capture, evenly spaced down to the lowest point (default 10)")
    p.add_argument("--order", type=int, default=None,
                   help="Fourier order (default: 3 x node count, between 6 and 40)")
    p.add_argument("--smoothing", type=float, default=None,
                   help="roughness penalty of the Fourier fit (default 1e-8; 0 = plain least squares)")
    p.add_argument("--shadow", choices=("raster", "exact"), default="raster",
                   help="mesh shadow: fast rasterisation (default) or exact polygon union")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="write a plot per capture (sections over the Fourier fit, spectrum) and its surface PLY")
    p.add_argument("--surface", metavar="OUT", default=None,
                   help="export the reconstructed surface of a single-capture INPUT (.ply, .obj or .glb)")
    p.add_argument("--seed", type=int, default=0, help="random seed (measuring is deterministic; kept for the contract)")
    return p


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", Path(name).stem) or "capture"


def run(args):
    from scanner_io.errors import InputError
    from scanner_io.fourier import DEFAULT_SMOOTHING
    from scanner_io.measure import analyse_mesh, analyse_sections, summarise
    from scanner_io.meshio import input_warnings, load_sample_set

    if args.levels < 2:
        raise InputError(f"--levels must be at least 2, got {args.levels}")
    if args.order is not None and not 0 <= args.order <= 60:
        raise InputError(f"--order must be between 0 and 60, got {args.order}")
    smoothing = DEFAULT_SMOOTHING if args.smoothing is None else args.smoothing
    if not (math.isfinite(smoothing) and smoothing >= 0):
        raise InputError(f"--smoothing must be a finite number >= 0, got {smoothing}")
    from workbench.cli import check_output_file, check_output_folder

    check_output_file(args.surface, "--surface")
    check_output_folder(args.report, "--report")
    sample_set = load_sample_set(args.input)
    if args.surface and len(sample_set) != 1:
        raise InputError(f"--surface needs a single-capture INPUT ({args.input} has {len(sample_set)}); "
                         f"use --report DIR to write every capture's surface")
    report = Path(args.report) if args.report else None
    if report is not None:
        report.mkdir(parents=True, exist_ok=True)
    many = len(sample_set) > 1
    captures = []
    for k, cap in enumerate(sample_set.captures):
        if cap.mesh is not None:
            analysis = analyse_mesh(cap.mesh, sample_set.meta, levels=args.levels, order=args.order,
                                    smoothing=smoothing, shadow=args.shadow, name=cap.name, check=False)
        else:
            analysis = analyse_sections(None, cap.sections, sample_set.meta, order=args.order,
                                        smoothing=smoothing, name=cap.name)
        result = analysis.to_dict()
        captures.append(result)
        if report is not None:
            from scanner_io.measure_plots import plot_capture
            stem = _safe_name(cap.name)
            plot_capture(analysis, report / f"{stem}.png")
            analysis.surface.export(report / f"{stem}_surface.ply")
        if args.surface:
            analysis.surface.export(args.surface)
        if many:
            sys.stderr.write(f"[{k + 1}/{len(sample_set)}] {cap.name}: DC {result['dc_percent']:.1f} %, "
                             f"{result['nodes']} nodes\n")
    out = {"input": str(args.input), "meta": sample_set.meta.to_dict(), "captures": captures,
           "summary": summarise(captures), "warnings": input_warnings(sample_set)}
    for warning in out["warnings"]:
        sys.stderr.write(f"measure: warning: {warning}\n")
    if report is not None:
        from scanner_io.measure_plots import plot_summary
        plot_summary(captures, report / "summary.png")
        out["report"] = str(report)
    if args.json is None:
        s = out["summary"]
        sys.stderr.write(f"{len(captures)} capture(s): DC {s['dc_percent_mean']:.1f} +- {s['dc_percent_sd']:.1f} %, "
                         f"nodes {s['nodes_counts']} (use --json OUT for the full result)\n")
    return out
