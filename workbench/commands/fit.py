"""``workbench fit INPUT --json OUT [--seed S]``: cloth parameters from the captures of one fabric (DESIGN §5)."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

from scanner_io.errors import InputError


def add_parser(sub):
    p = sub.add_parser("fit", help="fit cloth-simulation parameters to a measured drape (all its captures)",
                       description="Fit the bending length (and warp/weft ratio) of a fabric to all captures of "
                                   "its drape: expert-database start, then batched simulations. INPUT is a mesh, "
                                   "a sample-set folder, a fabric_NN.npz, a scan folder or a 'workbench measure' "
                                   "JSON.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("--json", metavar="OUT", required=True, help="write the fit JSON here ('-' = stdout)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulations' perturbations")
    p.add_argument("--db", metavar="SQLITE", help="expert database (default: the shipped assets/expert_db.sqlite)")
    p.add_argument("--model", default="auto", choices=("auto", "isotropic", "orthotropic"),
                   help="isotropic bending, or orthotropic (warp/weft ratio); auto tests the locked 2nd harmonic")
    p.add_argument("--density", type=float, metavar="KGM2",
                   help="areal density, if known (then B is reported; else only the bending length)")
    p.add_argument("--axis-deg", type=float, default=None,
                   help="warp direction in the pedestal frame, if known (default: estimated from the drape)")
    p.add_argument("--start", default="surrogate", choices=("surrogate", "knn", "eq10"),
                   help="database start-point lookup (default surrogate; eq10 is the paper's)")
    p.add_argument("--optimiser", default="star", choices=("star", "brent"))
    p.add_argument("--mean-weight", type=float, default=10.0,
                   help="weight of the mean-radius term against the harmonics (default 10; 1 = Eq. 9)")
    p.add_argument("--shadow-weight", type=float, default=400.0,
                   help="weight of the drape-coefficient (shadow radius) term (default 400; 0 = off)")
    p.add_argument("--seeds-per-candidate", type=int, default=2)
    p.add_argument("--final-seeds", type=int, default=4, help="seeds of the verification batch at the optimum")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--no-warm-start", dest="warm_start", action="store_false",
                   help="drop every search candidate from the flat sample (default: rounds after the first start "
                        "from the nearest earlier drape of the same seed; the verification always drops from flat)")
    p.add_argument("--max-simulations", type=int, default=30, help="simulation budget of the search (default 30)")
    p.add_argument("--refine-below", type=float, default=2.0, metavar="C_OVER_H",
                   help="resolution rule: where the bending length falls below this many grid spacings, the final "
                        "rounds and the verification run on a finer grid (default 2; 0 = never)")
    p.add_argument("--fine-spacing", type=float, default=None, metavar="M",
                   help="grid of the refined rounds (default 2/3 of the database's, i.e. 4 mm)")
    p.add_argument("--no-node-stage", dest="node_stage", action="store_false",
                   help="skip the node-count stage (default: where the fitted drape's modal node count misses the "
                        "measured mode by more than 1, a lower shear stiffness, with softening if needed, is tried "
                        "with the bending length re-searched; own budget 20 drapes; docs/fitting.md)")
    p.add_argument("--max-captures", type=int, default=24,
                   help="use at most this many captures, evenly spread (default 24; 0 = all)")
    p.add_argument("--device", default="cpu", help="Warp device: cpu or cuda")
    p.add_argument("--export", metavar="PARAMS_JSON", help="also write the simulator parameter block here")
    return p


def _positive(value, name):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive number, got {value}")
    return value


def stated_density(meta) -> float | None:
    """The areal density the INPUT states (meta.json, a scan's --density, a measure JSON's meta), or None
    where SampleMeta filled in DESIGN's default (``areal_density_assumed``) or the input says null."""
    return None if meta.areal_density_assumed else meta.areal_density_kg_m2


def load_captures(path: Path, levels_z_m, max_captures: int = 0, progress: bool = True):
    """(captures, meta) of INPUT: a measure JSON as given, anything else measured at the fit levels."""
    from scanner_io.meshio import SampleMeta, load_sample_set
    from sim.fitting.capture import check_capture, measure_at_levels, sections_surface_mesh

    if path.suffix.lower() == ".json" and path.is_file():
        try:
            data = json.loads(path.read_text())
        except ValueError as exc:
            raise InputError(f"{path}: not valid JSON ({exc})") from None
        caps = data.get("captures") if isinstance(data, dict) else None
        if not isinstance(caps, list) or not caps:
            raise InputError(f"{path}: a measure JSON needs a non-empty 'captures' list")
        caps = [check_capture(c, c.get("name", f"capture {k}")) for k, c in enumerate(caps)]
        meta = SampleMeta.from_dict(data["meta"], f"{path}: meta") if "meta" in data else SampleMeta.assumed_defaults()
        if "meta" in data and "areal_density_assumed" not in data["meta"]:
            meta.areal_density_assumed = True  # written before measure recorded it: its 0.2 may be the default
        return _spread(caps, max_captures), meta
    sample = load_sample_set(path)
    captures = _spread(sample.captures, max_captures)
    out = []
    t0 = time.perf_counter()
    for k, cap in enumerate(captures):
        # a scan folder has sections, not a mesh (DESIGN §4: a valid INPUT all the same): its surface is measured
        mesh = cap.mesh if cap.mesh is not None else sections_surface_mesh(cap.sections, sample.meta, cap.name)
        out.append(measure_at_levels(mesh, sample.meta, levels_z_m, name=cap.name, check=False))
        if progress:
            sys.stderr.write(f"fit: measured {k + 1}/{len(captures)} captures ({time.perf_counter() - t0:.0f} s)\r")
    if progress:
        sys.stderr.write("\n")
    return out, sample.meta


def _spread(items, n: int):
    if not n or len(items) <= n:
        return list(items)
    idx = sorted({round(i * (len(items) - 1) / (n - 1)) for i in range(n)})
    return [items[i] for i in idx]


def run(args, solve_callback=None, on_evaluation=None):
    """The command; the two observers (FitOptions' fields of the same names) are the GUI's live view."""
    import contextlib

    # Warp logs to stdout, where '--json -' writes the result: send the logs to stderr
    from sim.solver import quiet_warp

    with contextlib.redirect_stdout(sys.stderr):
        quiet_warp()  # Warp's start-up banner and no-CUDA notice, before anything starts it
        return _run(args, solve_callback, on_evaluation)


def _run(args, solve_callback=None, on_evaluation=None):
    from sim.builder import DEFAULT_SPACING
    from sim.fitting.capture import FIT_LEVELS_Z_M
    from sim.fitting.expert_db import DEFAULT_DATABASE, ExpertDatabase, model_mismatch
    from sim.fitting.export import cloth_params_json
    from sim.fitting.fit import FitOptions, fit_captures
    from sim.fitting.start import group_sets

    t0, cpu0 = time.perf_counter(), time.process_time()
    path = Path(args.input)
    if not path.exists():
        raise InputError(f"{path} does not exist (expected a mesh, sample-set folder, fabric_NN.npz, scan folder "
                         "or measure JSON)")
    _positive(args.density, "--density")
    if not (math.isfinite(args.shadow_weight) and args.shadow_weight >= 0):
        raise InputError(f"--shadow-weight must be a number >= 0, got {args.shadow_weight}")
    if not (math.isfinite(args.mean_weight) and args.mean_weight >= 0):
        raise InputError(f"--mean-weight must be a number >= 0, got {args.mean_weight}")
    if args.axis_deg is not None and not math.isfinite(args.axis_deg):
        raise InputError(f"--axis-deg must be a finite angle in degrees, got {args.axis_deg}")
    if args.max_simulations < 1:
        raise InputError(f"--max-simulations must be at least 1, got {args.max_simulations}")
    if args.max_captures < 0:
        raise InputError(f"--max-captures must be 0 (all) or more, got {args.max_captures}")
    from workbench.cli import check_output_file

    check_output_file(args.export, "--export")
    if not (math.isfinite(args.refine_below) and args.refine_below >= 0):
        raise InputError(f"--refine-below must be a number >= 0, got {args.refine_below}")
    if args.fine_spacing is not None and not (math.isfinite(args.fine_spacing) and 0.002 <= args.fine_spacing <= 0.02):
        raise InputError(f"--fine-spacing {args.fine_spacing} m is outside 0.002-0.02 m")
    for name in ("seeds_per_candidate", "final_seeds", "rounds"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be at least 1")
    if args.device != "cpu":
        import warp as wp

        if not (args.device.startswith("cuda") and wp.is_cuda_available()):
            raise InputError(f"--device {args.device}: no such Warp device here; use cpu")
    db_path = Path(args.db) if args.db else DEFAULT_DATABASE
    with ExpertDatabase(db_path) as db:
        db_meta = db.meta()
        search_h = db_meta.get("spacing_m") or DEFAULT_SPACING
        if args.fine_spacing is not None and args.fine_spacing >= search_h:
            raise InputError(f"--fine-spacing {args.fine_spacing} m is not finer than the search grid "
                             f"({search_h} m, the database's)")
        levels = db_meta.get("levels_z_m", list(FIT_LEVELS_Z_M))
        # the input first: a bad one is refused before the ~1100 stored drapes are unpacked (seconds)
        captures, meta = load_captures(path, levels, args.max_captures)
        density = args.density or stated_density(meta)
        db_model_note = model_mismatch(db_meta)
        if db_model_note:  # after the input's checks: a bad input is refused with its own error alone
            sys.stderr.write(f"fit: warning: {db_model_note}\n")
        rows = db.drapes()
    cap_levels = [float(l["z_m"]) for l in captures[0]["levels"]]
    same = len(cap_levels) == len(levels) and max(abs(a - b) for a, b in zip(cap_levels, levels)) < 1e-6
    sets = group_sets(rows) if same else None
    if not same:
        sys.stderr.write("fit: the input's levels differ from the database's; starting from a default guess\n")
    options = FitOptions(seeds_per_candidate=args.seeds_per_candidate, final_seeds=args.final_seeds,
                         rounds=args.rounds, max_simulations=args.max_simulations, optimiser=args.optimiser, mean_weight=args.mean_weight,
                         shadow_weight=args.shadow_weight, warm_start=args.warm_start, spacing=db_meta.get("spacing_m"),
                         max_steps=db_meta.get("max_steps"), device=args.device, seed=args.seed,
                         refine_below_c_over_h=args.refine_below, fine_spacing=args.fine_spacing,
                         node_stage=args.node_stage)
    options.solve_callback, options.on_evaluation = solve_callback, on_evaluation
    meta_d = meta if density is None else dataclasses.replace(meta, areal_density_kg_m2=density)
    result = fit_captures(captures, meta_d, sets, options, model=args.model, start_method=args.start,
                          axis_deg=args.axis_deg)
    p = result["params"]
    c = p["bending_length_m"]
    unc = result["uncertainty"]
    g = 9.81
    p["bending_length_sd_m"] = unc["bending_length_m"]["capture_spread_sd"]
    p["bending_length_se_m"] = unc["bending_length_m"]["standard_error"]
    if "bending_ratio" in unc:
        p["bending_ratio_sd"] = unc["bending_ratio"]["capture_spread_sd"]
        p["bending_ratio_se"] = unc["bending_ratio"]["standard_error"]
    p["bending_length_p16_m"] = unc["bending_length_m"]["capture_p16"]
    p["bending_length_p84_m"] = unc["bending_length_m"]["capture_p84"]
    p["bending_rigidity_per_density_m4_s2"] = g * c**3  # B/w, what the drape fixes
    p["areal_density_kg_m2"] = density
    p["bending_rigidity_Nm"] = density * g * c**3 if density is not None else None
    result["not_measured"] = {
        "stretch_stiffness": "a static drape of a nearly inextensible fabric does not depend on it",
        "damping": "a static equilibrium does not depend on it",
        **({} if density is not None else
           {"bending_rigidity": "needs the areal density (pass --density or give it in meta.json); "
                                "the drape fixes only B/w"}),
    }
    result["input"] = {"path": str(path), "captures_used": len(captures), "levels_z_m": cap_levels,
                       "database": str(db_path), "database_drapes": len(rows),
                       "database_model": db_meta.get("model", "not recorded"),
                       **({"database_model_warning": db_model_note} if db_model_note else {})}
    if "shear_ratio" in p:
        # fitted by the node-count stage: through the node count only, to the ladder's resolution
        result["weakly_determined"] = {"shear_ratio": result["node_stage"]["identifiability"]}
    result["export"] = cloth_params_json(c, p["bending_ratio"], p["bending_axis_deg"], density,
                                         meta.sample_diameter_m, meta.pedestal_diameter_m,
                                         shear_ratio=p.get("shear_ratio"), softening=p.get("softening"))
    result["seconds"] = time.perf_counter() - t0
    result["cpu_seconds"] = time.process_time() - cpu0  # this process (all its threads)
    result["seed"] = args.seed
    if args.export:
        from scanner_io.atomic import atomic_write_json

        atomic_write_json(Path(args.export), result["export"])
    sys.stderr.write(f"fit: c = {1000 * c:.2f} mm, ratio {p['bending_ratio']:.2f}, rms {result['quality']['rms_radial_mm']:.2f} mm, "
                     f"{result['simulations']} simulations, {result['seconds']:.0f} s\n")
    return result
