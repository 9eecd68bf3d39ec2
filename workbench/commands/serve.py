"""``workbench serve``: the browser workbench (viser). Opens on the virtual rig, with no hardware.

By default it listens on 127.0.0.1 only; ``--host 0.0.0.0`` exposes it to the network deliberately.
Files open only from the ``--data`` folders (default: the shipped assets folder).
"""

from __future__ import annotations

import socket
from pathlib import Path

from scanner_io.errors import InputError

ASSETS = Path(__file__).resolve().parents[2] / "assets"


def add_parser(sub):
    p = sub.add_parser("serve", help="the browser workbench: scan, reconstruct, fit, discover",
                       description=__doc__)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    p.add_argument("--rig", choices=("virtual", "serial"), default="virtual",
                   help="virtual rig (default, no hardware) or a serial frame")
    p.add_argument("--frame-port", metavar="PATH_OR_URL", help="serial port of the frame (with --rig serial)")
    p.add_argument("--camera", metavar="SPEC[,SPEC...]", default="virtual",
                   help="camera specs: virtual, folder:DIR, opencv:INDEX, gphoto2:SERIAL (default virtual)")
    p.add_argument("--rig-file", metavar="JSON", help="rig description (default: the shipped virtual rig)")
    p.add_argument("--scale", type=float, default=0.25, metavar="F",
                   help="virtual cameras: resolution scale for calibration and scans (default 0.25 keeps the "
                        "workbench interactive on a CPU; 1 = full 24 MP, as workbench scan)")
    p.add_argument("--data", metavar="DIR", action="append",
                   help="folder the browser may open files from (repeatable; default: the assets folder)")
    p.add_argument("--catalogue", metavar="DB",
                   help="scan catalogue (SQLite): scans are recorded there and listed in 'Open scan' (default: "
                        "workbench scan's, $WORKBENCH_CATALOGUE or ~/.local/share/drape-workbench/catalogue.sqlite)")
    p.add_argument("--work-dir", metavar="DIR", default="workbench-session",
                   help="where scans and exports are written (default ./workbench-session)")
    p.add_argument("--seed", type=int, default=0, help="random seed (virtual rig noise, fitting)")
    return p


def _check_port(host: str, port: int) -> None:
    if not 0 < port < 65536:
        raise InputError(f"--port {port} is not a TCP port (1-65535)")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise InputError(f"cannot listen on {host}:{port} ({exc.strerror}): choose another --port or --host")


def run(args):
    from workbench.app.server import serve  # noqa: PLC0415 - viser is only imported for this command
    from workbench.controller import Controller  # noqa: PLC0415

    if not 0 < args.scale <= 1:  # as workbench scan: 0 or NaN served a workbench whose every scan failed
        raise InputError(f"--scale must be in (0, 1], got {args.scale}")
    if args.rig == "serial" and not args.frame_port:
        raise InputError("--rig serial needs --frame-port PATH_OR_URL (the frame's serial port)")
    data = args.data or ([ASSETS] if ASSETS.is_dir() else [])
    options = {"cameras": args.camera, "scale": args.scale}
    if args.frame_port:
        options["port"] = args.frame_port
    if args.rig_file:
        options["rig_file"] = args.rig_file
    catalogue = args.catalogue
    if catalogue is None:
        try:
            from workbench.catalogue import default_path  # noqa: PLC0415

            catalogue = default_path()
        except ImportError:
            catalogue = None
    controller = Controller(rig=args.rig, rig_options=options, data_dirs=data, work_dir=args.work_dir,
                            seed=args.seed, catalogue=catalogue)
    _check_port(args.host, args.port)
    serve(controller, host=args.host, port=args.port)
    return None
