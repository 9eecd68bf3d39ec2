"""``workbench tryon --params FIT.json [--garment skirt|a-line|dress] --out MESH``: virtual fitting (DESIGN §5, issue #9).

Settles a garment cut from a flat pattern on a parametric mannequin with the fitted cloth parameters and
writes the settled garment and the body (GLB: two meshes; PLY/OBJ/STL: one mesh, garment vertices first).
``--json OUT`` reports the fit metrics: penetration depth, strain, hem circumference and node count."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from scanner_io.errors import InputError

MESH_SUFFIXES = (".glb", ".ply", ".obj", ".stl")


def add_parser(sub):
    # light modules only (numpy): every CLI call builds every parser, so no Warp import here
    from sim.tryon.garment import DEFAULT_LENGTH, DEFAULT_SPACING, GARMENTS
    from sim.tryon.model import DEFAULT_MEMBRANE

    p = sub.add_parser("tryon", help="drape a garment on a mannequin with fitted cloth parameters",
                       description=__doc__)
    p.add_argument("--params", required=True, metavar="FIT.json",
                   help="cloth parameters: the JSON of 'workbench fit' (or its export block)")
    p.add_argument("--garment", default="skirt", choices=GARMENTS,
                   help="skirt = full-circle skirt; a-line = front and back panels sewn at the sides; "
                        "dress = sleeveless shift dress, front and back panels sewn at sides and shoulders")
    p.add_argument("--body", default="", metavar="height=M,bust=M,waist=M,hip=M",
                   help="body measurements in metres (girths are circumferences; default 1.68/0.90/0.70/0.96)")
    p.add_argument("--out", required=True, metavar="MESH", help="write the settled garment and body (.glb, .ply)")
    p.add_argument("--json", metavar="OUT", help="write metrics JSON here ('-' = stdout)")
    p.add_argument("--length", type=float, default=DEFAULT_LENGTH, metavar="M", help="length from the waist to the hem (for the dress too)")
    p.add_argument("--spacing", type=float, default=DEFAULT_SPACING, metavar="M", help="garment mesh spacing")
    p.add_argument("--membrane-stiffness", type=float, default=DEFAULT_MEMBRANE, metavar="N/M",
                   help="in-plane stiffness E·t (not measured by a drape test; default %(default)s N/m)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="step budget of each settle stage (the circular skirt settles in two; default 12000)")
    p.add_argument("--device", default="cpu", help="Warp device: cpu or cuda")
    p.add_argument("--seed", type=int, default=0, help="seed of the symmetry-breaking placement waviness")
    return p


def _positive(value: float, name: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive number, got {value}")
    return value


def run(args):
    from sim.solver import quiet_warp

    quiet_warp()
    from sim.fitting.export import load_cloth_params
    from sim.solver import InstabilityError
    from sim.tryon.body import BodyError, BodyMeasurements
    from sim.tryon.settle import DEFAULT_MAX_STEPS
    from sim.tryon.tryon import run_tryon, write_scene

    out = Path(args.out)
    if out.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"--out {args.out}: use a .glb, .ply, .obj or .stl file name")
    from workbench.cli import check_output_file

    check_output_file(args.out, "--out")  # a missing or read-only folder, or a folder named like a file
    params = load_cloth_params(args.params)
    try:
        body = BodyMeasurements.parse(args.body)
    except BodyError as exc:
        raise InputError(f"--body: {exc}") from None
    device = args.device
    if device.startswith("cuda"):
        import warp as wp

        if not wp.is_cuda_available():
            raise InputError("--device cuda: no CUDA device is available here; use --device cpu")
    elif device != "cpu":
        raise InputError(f"--device {device}: use cpu or cuda")
    max_steps = args.max_steps if args.max_steps is not None else DEFAULT_MAX_STEPS
    if max_steps < 2:
        raise InputError("--max-steps must be at least 2")
    try:
        result = run_tryon(params, garment=args.garment, body=body, length=_positive(args.length, "--length"),
                           spacing=_positive(args.spacing, "--spacing"), seed=args.seed, device=device,
                           max_steps=max_steps,
                           membrane_stiffness=_positive(args.membrane_stiffness, "--membrane-stiffness"),
                           progress=True)
    except InstabilityError as exc:
        raise InputError(str(exc)) from exc
    except ValueError as exc:  # pattern/garment geometry that cannot be made (e.g. a skirt longer than the legs)
        raise InputError(str(exc)) from None
    write_scene(result, str(out))
    summary = result.summary()
    if not summary.get("converged", True):
        # exit 0 (the garment was written), but say so: the JSON's "converged": false alone was easy to miss
        sys.stderr.write(f"tryon: warning: not settled within {max_steps} steps per stage (final speed "
                         f"{summary.get('final_speed_m_s', float('nan')):.2g} m/s); {out} is not an equilibrium, "
                         f"raise --max-steps\n")
    summary["out"] = str(out)
    summary["params_file"] = str(args.params)
    return summary if args.json is not None else None
