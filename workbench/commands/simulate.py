"""``workbench simulate``: drape one fabric on the Cusick tester in the Warp cloth simulator (DESIGN §5)."""

from __future__ import annotations

import math
import time

from scanner_io.errors import InputError


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate a Cusick drape for given cloth parameters",
                       description="Simulate the Cusick drape test (30 cm sample on an 18 cm pedestal by default) "
                                   "to static equilibrium and measure the result like a scanned drape.")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--bending-length", type=float, metavar="M",
                   help="bending length c = (B/(w g))^(1/3) in metres (density defaults to 0.2 kg/m²)")
    g.add_argument("--bending-rigidity", type=float, metavar="NM", help="bending rigidity B in N·m (needs --density)")
    p.add_argument("--density", type=float, metavar="KGM2", help="areal density w in kg/m²")
    p.add_argument("--anisotropy", type=float, metavar="R", default=1.0, help="bending ratio B_warp/B_weft")
    p.add_argument("--axis-deg", type=float, metavar="A", default=0.0, help="warp direction (degrees from +x)")
    p.add_argument("--sample-diameter", type=float, metavar="M", default=0.30)
    p.add_argument("--pedestal-diameter", type=float, metavar="M", default=0.18)
    p.add_argument("--seed", type=int, default=0, help="seed of the symmetry-breaking perturbation")
    p.add_argument("--out", metavar="MESH", help="write the equilibrium mesh (OBJ, PLY, STL, GLB)")
    p.add_argument("--json", metavar="OUT", required=True, help="write the result JSON here ('-' = stdout)")
    p.add_argument("--spacing", type=float, metavar="M", default=None, help="grid spacing (default 0.006 m)")
    p.add_argument("--device", default="cpu", help="Warp device: cpu or cuda")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--dt", type=float, default=None, help="time step in s (default: 90 %% of the stability limit)")
    p.add_argument("--offset-mm", type=float, nargs=2, metavar=("DX", "DY"), default=(0.0, 0.0),
                   help="placement offset of the sample centre from the pedestal axis")
    p.add_argument("--softening", type=float, default=0.0, help="nonlinear-bending softening (0 = linear)")
    p.add_argument("--shear-ratio", type=float, default=1.0, help="scale of the shear stiffness")
    from sim.params import BEND_FORMS, CLAMP_ORDER_NAMES, CLAMP_ORDERS, SHEAR_MODELS, model_settings

    defaults = model_settings()
    p.add_argument("--shear-model", choices=SHEAR_MODELS, default=None,
                   help=f"in-plane shear term (default {defaults['shear_model']}; springs: the paper's diagonal springs)")
    p.add_argument("--bend-form", choices=BEND_FORMS, default=None,
                   help=f"bending energy's large-angle form (default {defaults['bend_form']}; chord: the earlier one)")
    p.add_argument("--clamp-order", type=int, choices=CLAMP_ORDERS, default=None,
                   help=f"how the clamp is put between grid nodes (default {defaults['clamp_order']}; "
                        + "; ".join(f"{k}: {v}" for k, v in CLAMP_ORDER_NAMES.items()).replace("%", "%%") + ")")
    return p


def _positive(value, name):
    if value is None:
        return None
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive number, got {value}")
    return value


def run(args):
    from sim.solver import quiet_warp

    quiet_warp()  # Warp's start-up banner goes to stdout, which may be carrying the JSON (--json -)
    from sim.builder import DEFAULT_SPACING
    from sim.drape import DEFAULT_MAX_STEPS, simulate_drapes
    from sim.params import DEFAULT_DENSITY, ClothParams
    from sim.solver import InstabilityError

    for flag, value in (("--sample-diameter", args.sample_diameter), ("--pedestal-diameter", args.pedestal_diameter)):
        if math.isfinite(value) and value > 2.0:  # else the grid check reports "more than 16 million nodes"
            raise InputError(f"{flag} {value:g} m: give diameters in metres (a Cusick sample is 0.30 m)")
    common = dict(bending_ratio=_positive(args.anisotropy, "--anisotropy"), bending_axis_deg=args.axis_deg,
                  sample_diameter=_positive(args.sample_diameter, "--sample-diameter"),
                  pedestal_diameter=_positive(args.pedestal_diameter, "--pedestal-diameter"),
                  offset_x=args.offset_mm[0] * 1e-3, offset_y=args.offset_mm[1] * 1e-3,
                  softening=args.softening, shear_ratio=args.shear_ratio,
                  **{k: v for k, v in (("shear_model", args.shear_model), ("bend_form", args.bend_form),
                                       ("clamp_order", args.clamp_order)) if v})
    if args.bending_length is not None:
        density = _positive(args.density, "--density") or DEFAULT_DENSITY
        params = ClothParams.from_bending_length(_positive(args.bending_length, "--bending-length"), density, **common)
    else:
        if args.density is None:
            raise InputError("--bending-rigidity needs --density (kg/m²); or give --bending-length instead")
        params = ClothParams(bending_rigidity=_positive(args.bending_rigidity, "--bending-rigidity"),
                             areal_density=_positive(args.density, "--density"), **common)
    params.validate()
    if args.out and not args.out.lower().endswith((".obj", ".ply", ".stl", ".glb")):
        raise InputError(f"--out {args.out}: use a .obj, .ply, .stl or .glb file name")
    from workbench.cli import check_output_file

    check_output_file(args.out, "--out")  # before the simulation, not after it
    if args.max_steps is not None and args.max_steps < 1:
        # 0 used to mean the default budget (``or``) and a negative budget ran no step at all
        raise InputError(f"--max-steps must be at least 1, got {args.max_steps}")
    device = args.device
    if device.startswith("cuda"):
        import warp as wp

        if not wp.is_cuda_available():
            raise InputError("--device cuda: no CUDA device is available here; use --device cpu")
    elif device != "cpu":
        raise InputError(f"--device {device}: use cpu or cuda")
    t0 = time.perf_counter()
    try:
        batch = simulate_drapes([params], [args.seed], spacing=_positive(args.spacing, "--spacing") or DEFAULT_SPACING,
                                device=device, max_steps=args.max_steps or DEFAULT_MAX_STEPS,
                                dt=_positive(args.dt, "--dt"), progress=True)
    except InstabilityError as exc:
        raise InputError(str(exc)) from exc
    drape = batch.drapes[0]
    if args.out:
        _write_mesh(drape.trimesh(), args.out)
    m = drape.metrics
    return {
        "dc_percent": m["dc_percent"], "nodes": m["nodes"], "converged": drape.converged, "steps": drape.steps,
        "seconds": time.perf_counter() - t0, "simulation_seconds": batch.seconds,
        "simulation_cpu_seconds": batch.cpu_seconds,
        # on two cores a drape's nodes are stepped on two threads (sim.bands): CPU seconds then exceed the wall's
        "simulation_banded_fraction": batch.banded_fraction,
        "compile_seconds": batch.compile_seconds, "measure_seconds": batch.measure_seconds,
        "sim_time_s": drape.sim_time_s, "final_speed_m_s": drape.speed, "final_residual": drape.residual,
        "max_strain": drape.strain, "particles": batch.particles_per_drape, "spacing_m": batch.spacing,
        "device": device, "seed": args.seed, "params": params.to_dict(), "capture": m,
    }


def _write_mesh(mesh, out: str) -> None:
    from pathlib import Path

    from scanner_io.atomic import atomic_write

    path = Path(out)
    if not path.parent.exists():
        raise InputError(f"cannot write {out}: folder {path.parent} does not exist")
    try:
        atomic_write(path, lambda tmp: mesh.export(str(tmp), file_type=path.suffix[1:].lower()))
    except OSError as exc:
        raise InputError(f"cannot write {out}: {exc.strerror or exc}") from None
