"""``workbench bench [sim|scan|fit|measure|gui|tryon|all] --json OUT``: benchmarks with committed result files.

Each suite is a module ``workbench/bench/<suite>.py`` with ``run(args) -> dict``; the options below are
shared by all suites. Results carry the machine they ran on, so committed files can be compared honestly.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import platform
import time

SUITES = ("measure", "sim", "scan", "fit", "gui", "tryon")


def _available() -> list[str]:
    return [s for s in SUITES if importlib.util.find_spec(f"workbench.bench.{s}") is not None]


def add_parser(sub):
    p = sub.add_parser("bench", help="run benchmarks and write their results as JSON",
                       description=__doc__)
    p.add_argument("suite", nargs="?", default="all", choices=[*SUITES, "all"],
                   help="which benchmark suite to run (default: all available)")
    p.add_argument("--json", metavar="OUT", default="-", help="write the results here ('-' = stdout)")
    p.add_argument("--quick", action="store_true", help="smaller problem sizes, for a smoke test")
    p.add_argument("--device", default="cpu", help="Warp device for simulation suites: cpu or cuda")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    return p


def machine_info() -> dict:
    info = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version()}
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def write_suite_json(suite: str, result: dict, path: str) -> None:
    """What a suite run on its own (``python -m workbench.bench.SUITE``, e.g. on a GPU box) writes: the same
    envelope as ``workbench bench``, to ``path`` ('-' = stdout)."""
    text = json.dumps({"machine": machine_info(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                       "suites": {suite: result}},
                      indent=2, default=lambda o: o.item() if hasattr(o, "item") else str(o))
    if path == "-":
        print(text)
    else:
        with open(path, "w") as fh:
            fh.write(text + "\n")


def run(args):
    from scanner_io.errors import InputError

    if args.device != "cpu" and not args.device.startswith("cuda"):
        raise InputError(f"--device {args.device}: use cpu or cuda")
    available = _available()
    suites = available if args.suite == "all" else [args.suite]
    if args.suite != "all" and args.suite not in available:
        raise InputError(f"benchmark suite '{args.suite}' is not available yet (have: {', '.join(available) or 'none'})")
    results = {"machine": machine_info(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "suites": {}}
    for name in suites:
        module = importlib.import_module(f"workbench.bench.{name}")
        results["suites"][name] = module.run(args)
    return results
