"""The ``workbench`` command line (DESIGN §5: a public contract, keep it exact)."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from scanner_io.atomic import json_default
from scanner_io.errors import InputError

# Sub-command modules under workbench/commands, in the order ``--help`` lists them.
COMMANDS = (
    "bench", "measure",
    "serve",
    "scan", "emulate-frame",
    "simulate", "fit", "discover", "db",
    "tryon",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one ``error: ...`` line with exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sys.stderr.write(f"error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="workbench",
        description="Drape workbench: scan a Cusick drape, measure it, simulate it and fit cloth parameters.",
    )
    parser.add_argument("--debug", action="store_true", help="show the Python traceback on failure")
    from workbench import __version__

    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"workbench.commands.{name.replace('-', '_')}")
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def _clean_nonfinite(value):
    """JSON has no NaN/inf; write null so that other tools can read the file."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean_nonfinite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean_nonfinite(v) for v in value]
    return value


def json_text(result) -> str:
    """The CLI's JSON rules: numpy values as numbers and lists, NaN/inf as null, indented."""
    return json.dumps(_clean_nonfinite(json.loads(json.dumps(result, default=json_default))), indent=2)


def _nearest_existing(path: Path) -> Path:
    """The nearest part of ``path`` (itself or a parent) that exists."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    return existing


def _probe_write(folder: Path) -> None:
    """OSError unless ``folder`` takes a new file: a probe file, not os.access, which says yes to root for
    folders that refuse every write (a read-only mount)."""
    fd, probe = tempfile.mkstemp(prefix=".probe.", dir=folder)
    os.close(fd)
    os.unlink(probe)


def check_output_file(out: str | None, flag: str = "--json") -> None:
    """Refuse, before any work, an output file that could not be written: an existing folder, a path under a
    file, or a folder that takes no new file (read-only, no permission). A fit or a discovery takes a minute;
    finding this only when the result is written threw that minute away. Missing folders on the way are
    fine: every writer makes them (scanner_io.atomic), as the folder outputs (scan --out, --report) do, so
    the nearest folder that exists is what must take a file. Nothing is created here. ``-`` (stdout) and
    ``None`` (not asked for) pass."""
    if out is None or out == "-":
        return
    path = Path(out)
    if path.is_dir():
        raise InputError(f"{flag} {out} is a folder; give a file name")
    existing = _nearest_existing(path.parent)
    if not existing.is_dir():
        raise InputError(f"cannot write {out}: {existing} is a file, not a folder")
    try:
        _probe_write(existing)
    except OSError as exc:
        raise InputError(f"cannot write {out}: {exc.strerror or exc}") from None


def check_output_folder(folder: str | None, flag: str) -> None:
    """Refuse, before any work, an output folder that could not be made or would take no new file: the
    nearest part of its path that exists must be a folder that takes a file (missing parents are made, as for
    an output file). Nothing is created here."""
    if folder is None:
        return
    path = Path(folder)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {folder} is a file, not a folder")
    existing = _nearest_existing(path)
    if not existing.is_dir():
        raise InputError(f"cannot make {flag} folder {folder}: {existing} is a file")
    try:
        _probe_write(existing)
    except OSError as exc:
        raise InputError(f"cannot write {flag} folder {folder}: {exc.strerror or exc}") from None


def write_json(result, out: str) -> None:
    """Write ``result`` to ``out`` (``-`` is stdout) atomically: a reader never sees half a file, and a
    failed write leaves no temporary file behind."""
    from scanner_io.atomic import atomic_write_text

    text = json_text(result)
    if out == "-":
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
        return
    check_output_file(out)
    try:
        atomic_write_text(Path(out), text + "\n")
    except OSError as exc:
        raise InputError(f"cannot write {out}: {exc.strerror or exc}") from None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_output_file(getattr(args, "json", None))  # before the work, not after it
        result = args._run(args)
        out = getattr(args, "json", None)
        if out is not None and result is not None:
            write_json(result, out)
        return 0
    except InputError as exc:
        if args.debug:
            raise
        sys.stderr.write(f"error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        return 130
    except Exception as exc:  # a bug, not bad input: still no traceback unless asked for
        if args.debug:
            raise
        sys.stderr.write(f"error: internal failure ({type(exc).__name__}: {exc}); rerun with --debug for details\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
