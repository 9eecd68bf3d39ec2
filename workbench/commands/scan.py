"""``workbench scan``: scan a drape into a scan folder (DESIGN §5).

    workbench scan --out DIR [--rig virtual] [--drape-mesh MESH] [--levels N] [--seed S]
    workbench scan --out DIR --rig serial --port PATH_OR_URL --camera SPEC[,SPEC...] [--resume]

Level plans (--level-plan): hem (default) runs a coarse pre-pass first (2 mm steps, preview frames) to
find the hem, then scans N levels (--levels, default 20) evenly from the top level down to the hem's lowest
point, processed with the hem curtain on 2880 bins; rig scans the rig's fixed levels (or N of them spread
over the rig's range), 720 bins. --levels-z gives explicit heights (a fixed plan). A resumed scan keeps its
stored plan. Frames are stored as binary PGM.

Cost on the virtual rig: the resolution is what costs time. The defaults (--scale 1: four 24 MP cameras;
20 levels after a 30-height pre-pass; about 200 frames at ~9 s each to render, docs/hardware.md) take tens
of minutes (an estimate, not timed; 10 levels at --scale 0.5 took 429 s). At --scale 0.25 (1500x1000 px)
the default 20 levels take 25 s of CPU (DC 43.26 % against the demo mesh's 43.3 %); the quick run,
--scale 0.25 --levels 8, 18 s (DC 42.85 %); 6 levels take 17 s but read 1.2 points low (fewer levels sample
the hem coarsely and the DC reads low, which the JSON's "warnings" and stderr then say).

Exit codes: 0 done, 2 bad input (nothing moved), 3 the hardware failed mid-scan (ALARM, lost response,
disconnect, camera): the finished levels are kept and ``--resume`` continues the scan.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from scanner_io.errors import InputError

HARDWARE_FAULT_EXIT = 3
DEFAULT_DRAPE = Path(__file__).resolve().parents[2] / "assets" / "demo_drape.ply"


def add_parser(sub):
    p = sub.add_parser("scan", help="scan a drape on the virtual rig or a real/emulated frame",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, metavar="DIR", help="scan folder to create (or to resume)")
    p.add_argument("--rig", choices=("virtual", "serial"), default="virtual",
                   help="virtual: in-process frame and virtual cameras; serial: a GRBL frame on --port")
    p.add_argument("--rig-file", metavar="JSON", help="rig description (default assets/rig_virtual.json)")
    p.add_argument("--drape-mesh", metavar="MESH", help="drape the virtual cameras photograph "
                                                        "(default assets/demo_drape.ply)")
    p.add_argument("--levels", type=int, metavar="N", help="number of levels: with the hem plan from the top "
                                                         "level down to the hem (default 20), with the rig "
                                                         "plan spread over the rig's range; each level is 8 "
                                                         "frames (4 cameras, laser on and off); at --scale 0.25 "
                                                         "20 levels take 25 s of CPU, 8 (the quick run) 18 s; "
                                                         "6 read the DC about a point low")
    p.add_argument("--level-plan", choices=("hem", "rig"), default=None,
                   help="hem (default): pre-pass to find the hem, then levels down to it; rig: the rig's "
                        "fixed levels")
    p.add_argument("--levels-z", metavar="Z,Z,...", help="explicit level heights in metres (pedestal frame)")
    p.add_argument("--seed", type=int, help="seed of the virtual rig's noise (default 0)")
    p.add_argument("--port", metavar="PATH_OR_URL", help="frame serial port or pyserial URL (--rig serial)")
    p.add_argument("--baud", type=int, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--camera", metavar="SPEC[,SPEC...]",
                   help="cameras: virtual, folder:DIR, opencv:INDEX, gphoto2:SERIAL (default virtual)")
    p.add_argument("--exposure", type=float, metavar="S", help="exposure time in seconds for every camera")
    p.add_argument("--resume", action="store_true", help="continue an interrupted scan in --out")
    p.add_argument("--sample", metavar="NAME", help="sample name for the catalogue (default: folder name)")
    p.add_argument("--density", type=float, metavar="KGM2", help="areal density of the sample (kg/m^2)")
    p.add_argument("--catalogue", metavar="SQLITE", help="scan catalogue (default $WORKBENCH_CATALOGUE or "
                                                        "~/.local/share/drape-workbench/catalogue.sqlite)")
    p.add_argument("--scale", type=float, default=1.0, metavar="F",
                   help="virtual cameras: scale the resolution by F (default 1: 24 MP per camera, ~9 s a "
                        "frame to render, tens of minutes for a default scan; 0.25 (1500x1000 px): 25 s of "
                        "CPU at 20 levels, and --scale 0.25 --levels 8 is the quick run, 18 s)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="frame response timeout (s)")
    p.add_argument("--no-process", action="store_true", help="capture only; do not run the pipeline")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", metavar="OUT", help="write the result as JSON ('-' = stdout)")
    return p


class ProgressBar:
    """A one-line progress bar on stderr (plain lines when stderr is not a terminal)."""

    def __init__(self, stream=sys.stderr, quiet: bool = False):
        self.stream = stream
        self.quiet = quiet
        self.tty = stream.isatty()

    def __call__(self, event: dict) -> None:
        if self.quiet:
            return
        total, done = event.get("total") or 0, event.get("done") or 0
        message = event.get("message") or ""
        if total:
            width = 24
            filled = int(round(width * done / total))
            text = f"scan [{'#' * filled + '-' * (width - filled)}] {done}/{total} {event.get('stage')}: {message}"
        else:  # before the plan has its levels (calibration, homing, the hem pre-pass): no "0/0" bar
            text = f"scan: {event.get('stage')}: {message}"
        text = text.rstrip(": ")
        if self.tty:
            # a warning keeps its own line: the next event's carriage return used to erase it
            warning = message.startswith("warning:")
            keep = event.get("stage") in ("done", "error") or warning
            self.stream.write("\r\x1b[2K" + (text if warning else text[:200]) + ("\n" if keep else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def _log(msg: str) -> None:
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def _levels_z(text: str | None):
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--levels-z must be heights in metres separated by commas, got '{text}'") from None


def run(args):
    from scanner_io import cameras as cam_mod
    from scanner_io import levelplan
    from scanner_io import scanfolder as sf
    from scanner_io.cameras import CameraError
    from scanner_io.frame import FrameError, FrameGeometry, GrblFrame, VirtualFrame
    from scanner_io.rig import load_rig, rig_from_dict
    from workbench import runner as runner_mod
    from workbench.catalogue import Catalogue, default_path

    out = Path(args.out)
    if args.rig == "serial":
        if not args.port:
            raise InputError("--rig serial needs --port PATH_OR_URL (the frame's serial port)")
        if not args.camera:
            raise InputError("--rig serial needs --camera SPEC[,SPEC...] (virtual, folder:DIR, opencv:INDEX, "
                             "gphoto2:SERIAL)")
    elif args.port:
        raise InputError("--port is only used with --rig serial")
    specs = cam_mod.parse_camera_specs(args.camera or "virtual")
    if not 0 < args.scale <= 1:  # written so that NaN fails too
        raise InputError(f"--scale must be in (0, 1], got {args.scale}")
    for flag, value in (("--exposure", args.exposure), ("--density", args.density), ("--timeout", args.timeout)):
        # 0 used to pass as "not given", and a negative or NaN density went into scan.json and the catalogue
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{flag} must be a positive number, got {value}")
    levels_z = _levels_z(args.levels_z)
    if args.levels is not None and levels_z is not None:
        raise InputError("give --levels or --levels-z, not both")
    if args.level_plan == "hem" and levels_z is not None:
        raise InputError("give --level-plan hem or --levels-z, not both (explicit heights are a fixed plan)")

    runner_mod.check_out_folder(out, args.resume)     # before anything slow (mesh, cameras, frame)
    from workbench.cli import check_output_folder

    check_output_folder(str(out), "--out")
    previous = sf.read_scan_json(out) if args.resume else None
    if previous is not None and args.level_plan and args.level_plan != previous.get("level_plan", "rig"):
        raise InputError(f"--resume: the scan in {out} uses the {previous.get('level_plan', 'rig')} level plan; "
                         f"leave out --level-plan to continue it as planned")
    level_plan = (previous.get("level_plan", "rig") if previous is not None else args.level_plan) or "hem"
    if previous is None and args.level_plan is None and args.levels == 1:
        # One level is the top level under either plan (the GUI's Capture): nothing for a pre-pass to find.
        level_plan = "rig"
    hem_levels = levelplan.HEM_PLAN_LEVELS
    if previous is not None:
        # Resume with exactly what the scan started with: its rig (resolution included), mesh and seed.
        rig = rig_from_dict(previous["rig"], source=f"{out / sf.SCAN_JSON} (rig)")
        seed = previous.get("seed", 0) if args.seed is None else args.seed
        mesh_path = args.drape_mesh or previous.get("drape_mesh") or None
    else:
        rig = load_rig(args.rig_file)
        if args.scale != 1.0:
            rig = rig.scaled(args.scale)
        seed = 0 if args.seed is None else args.seed
        mesh_path = args.drape_mesh
    if level_plan == "hem" and levels_z is None:
        # levels are planned after the pre-pass, on the frame; --levels N is how many
        if args.levels is not None:
            if previous is not None:
                raise InputError("--resume: a hem-plan scan keeps its stored levels; leave out --levels")
            hem_levels = args.levels
        runner_mod.check_level_plan("hem", hem_levels)
    elif args.levels is not None:
        levels_z = runner_mod.plan_levels(rig, n=args.levels)
    elif levels_z is None and previous is None:
        levels_z = runner_mod.plan_levels(rig)
    geometry = FrameGeometry.from_rig(rig)
    if levels_z is not None:
        geometry.check_levels(levels_z)

    virtual_rig = None
    if any(kind == "virtual" for kind, _ in specs):
        from scanner_io.meshio import load_mesh
        from scanner_io.render import VirtualRig

        if mesh_path is None:
            if not DEFAULT_DRAPE.is_file():
                raise InputError(f"no drape mesh for the virtual cameras: pass --drape-mesh MESH "
                                 f"({DEFAULT_DRAPE} is missing)")
            mesh_path = str(DEFAULT_DRAPE)
        virtual_rig = VirtualRig(rig, load_mesh(mesh_path), seed=seed)

    catalogue_path = Path(args.catalogue) if args.catalogue else default_path()
    extra_locks = []
    if args.rig == "serial":
        frame = GrblFrame(args.port, geometry, baudrate=args.baud, timeout_s=args.timeout, log=_log)
        extra_locks.append(runner_mod.ScanLock(runner_mod.frame_lock_path(args.port, catalogue_path.parent),
                                               f"frame {args.port}"))
    else:
        frame = VirtualFrame(geometry)
    cameras = cam_mod.open_cameras(args.camera or "virtual", rig, frame=frame, virtual_rig=virtual_rig,
                                   exposure_s=args.exposure)
    sample = {"name": args.sample, "areal_density_kg_m2": args.density}
    progress = ProgressBar(quiet=args.quiet)
    with Catalogue(catalogue_path) as catalogue:
        runner = runner_mod.ScanRunner(
            out, rig=rig, frame=frame, cameras=cameras, levels_z=levels_z, seed=seed, sample=sample,
            resume=args.resume, catalogue=catalogue, progress=progress, process=not args.no_process,
            drape_mesh=str(Path(mesh_path).resolve()) if mesh_path else None, extra_locks=extra_locks,
            frame_kind=args.rig, log=_log, level_plan=level_plan, hem_levels=hem_levels)
        try:
            result = runner.run()
        except (FrameError, CameraError) as exc:
            record = runner.record or {}
            done = sum(1 for lv in record.get("levels", []) if lv.get("status") == sf.LEVEL_CAPTURED)
            state = exc.describe_state() if isinstance(exc, FrameError) else "camera failure"
            if args.json:
                from workbench.cli import write_json

                write_json({"scan_dir": str(out), "id": record.get("id"), "status": record.get("status"),
                            "error": str(exc), "frame_state": frame.state_dict(),
                            "levels_captured": done, "levels_total": len(record.get("levels", []))}, args.json)
            sys.stderr.write(f"error: {exc} ({state}); {done}/{len(record.get('levels', []))} levels kept in "
                             f"{out}; fix the cause and rerun with --resume\n")
            raise SystemExit(HARDWARE_FAULT_EXIT)
        finally:
            for cam in cameras:
                cam.close()
    result["catalogue"] = str(catalogue_path)
    if args.quiet:  # --quiet drops the progress bar, which is where the processing's warnings are printed
        for warning in (result.get("metrics") or {}).get("scan", {}).get("warnings", []):
            sys.stderr.write(f"scan: warning: {warning}\n")
    return result
