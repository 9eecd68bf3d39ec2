"""``workbench emulate-frame``: a GRBL 1.1 drape frame on a pseudo-terminal, for scans without hardware.

Prints the port path on the first line of stdout, then serves until interrupted (Ctrl-C / SIGTERM).
Point a scan at it:  workbench scan --out DIR --rig serial --port PATH --camera virtual

Faults for testing a scan's error handling (line numbers count the lines the emulator receives, from 1):
  --drop-response N[,N...]   execute line N but lose its 'ok'
  --error-at-line N[:CODE]   answer line N with error:CODE (default 20) instead of executing it
  --alarm-at-line N          ALARM halfway through the move line N starts (or right after it)
  --alarm-at-time S          ALARM S seconds after start;  --alarm-code C (default 1, hard limit)
  --disconnect-at-line N / --disconnect-at-time S   close the pty (an unplugged cable); --reopen opens a
                             fresh one behind --link
  --latency S                a slow device: every answer S seconds late
  --not-grbl                 answer like another firmware (no GRBL banner)
"""

from __future__ import annotations

import argparse
import signal
import sys

from scanner_io.errors import InputError


def _int_list(text: str) -> set[int]:
    try:
        return {int(v) for v in text.split(",") if v.strip()}
    except ValueError:
        raise InputError(f"--drop-response takes line numbers separated by commas, got '{text}'") from None


def add_parser(sub):
    p = sub.add_parser("emulate-frame", help="run a GRBL 1.1 frame emulator on a pseudo-terminal",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the pty (stable name)")
    p.add_argument("--rig-file", metavar="JSON", help="take the Z travel and drive from this rig description")
    p.add_argument("--travel-mm", type=float, help="Z max travel ($132) in mm (default: from the rig)")
    p.add_argument("--time-scale", type=float, default=1.0, metavar="X",
                   help="run the simulated clock X times faster than real time (default 1: realistic)")
    p.add_argument("--start-z-mm", type=float, help="physical Z at power-up, mm below the home switch")
    p.add_argument("--no-homing", action="store_true", help="$22=0: start Idle, $H not available")
    p.add_argument("--drop-response", metavar="N[,N...]")
    p.add_argument("--error-at-line", metavar="N[:CODE]")
    p.add_argument("--alarm-at-line", type=int, metavar="N")
    p.add_argument("--alarm-at-time", type=float, metavar="S")
    p.add_argument("--alarm-code", type=int, default=1, metavar="C")
    p.add_argument("--disconnect-at-line", type=int, metavar="N")
    p.add_argument("--disconnect-at-time", type=float, metavar="S")
    p.add_argument("--reopen", action="store_true", help="after a disconnect, open a fresh pty behind --link")
    p.add_argument("--latency", type=float, default=0.0, metavar="S")
    p.add_argument("--not-grbl", action="store_true")
    p.add_argument("--verbose", action="store_true", help="log every line and fault to stderr")
    return p


def make_faults(args):
    from scanner_io.frame.emulator import Faults

    errors = {}
    if args.error_at_line:
        line, _, code = args.error_at_line.partition(":")
        try:
            errors[int(line)] = int(code) if code else 20
        except ValueError:
            raise InputError(f"--error-at-line takes N or N:CODE, got '{args.error_at_line}'") from None
    if args.latency < 0:
        raise InputError("--latency must not be negative")
    if args.reopen and not args.link:
        raise InputError("--reopen needs --link PATH (a reopened pty gets a new name)")
    return Faults(drop_response_lines=_int_list(args.drop_response) if args.drop_response else set(),
                  error_at_line=errors, alarm_at_line=args.alarm_at_line, alarm_at_time_s=args.alarm_at_time,
                  alarm_code=args.alarm_code, disconnect_at_line=args.disconnect_at_line,
                  disconnect_at_time_s=args.disconnect_at_time, reopen_after_disconnect=args.reopen,
                  latency_s=args.latency, not_grbl=args.not_grbl)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run(args):
    from scanner_io.frame.emulator import GrblEmulator, main_loop
    from scanner_io.frame.geometry import FrameGeometry
    from scanner_io.rig import load_rig

    if args.time_scale <= 0:
        raise InputError(f"--time-scale must be positive, got {args.time_scale}")
    settings = FrameGeometry.from_rig(load_rig(args.rig_file)).emulator_settings()
    if args.travel_mm is not None:
        if args.travel_mm <= 0:
            raise InputError("--travel-mm must be positive")
        settings[132] = float(args.travel_mm)
    if args.no_homing:
        settings[22] = 0
    log = (lambda msg: (sys.stderr.write(f"emulator: {msg}\n"), sys.stderr.flush())) if args.verbose else None
    emulator = GrblEmulator(settings=settings, faults=make_faults(args), time_scale=args.time_scale,
                            link=args.link, start_z_mm=args.start_z_mm, log=log)
    # SIGTERM ends the emulator as cleanly as Ctrl-C does.
    signal.signal(signal.SIGTERM, _interrupt)
    main_loop(emulator)
    return {"lines_received": len(emulator.received)}
