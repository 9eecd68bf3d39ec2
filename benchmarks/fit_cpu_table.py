"""Fit real fabrics on this CPU, one `workbench fit` process per fabric under `/usr/bin/time -v`, and collect
the fits in the form `python -m sim.fitting.report --fits` reads (the form of benchmarks/gpu/fit_timing.py).

    python benchmarks/fit_cpu_table.py OUT.json --fabrics 1 3 5 7 9        # one shard; run another beside it
    python benchmarks/fit_cpu_table.py OUT.json --merge A.json B.json      # one file for the report
    python -m sim.fitting.report --fits OUT.json                           # the table and plots

A separate process per fabric gives each fit its own CPU time (the figure the issue's time goal is read on) and
keeps one fabric's failure from losing the others: each finished fit is written at once.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cusick_bdp"


def _time_field(report: str, label: str) -> float | None:
    m = re.search(rf"{re.escape(label)}:\s*([0-9:.]+)", report)
    if not m:
        return None
    parts = [float(p) for p in m.group(1).split(":")]
    value = 0.0
    for p in parts:  # h:mm:ss or m:ss or s
        value = value * 60 + p
    return value


def fit_one(path: Path, extra: list[str]) -> dict:
    """One `workbench fit` in its own process; its fit JSON and /usr/bin/time figures."""
    with tempfile.TemporaryDirectory() as tmp:
        out, rep = Path(tmp) / "fit.json", Path(tmp) / "time.txt"
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        cmd = ["/usr/bin/time", "-v", "-o", str(rep), sys.executable, "-m", "workbench", "fit", str(path),
               "--json", str(out), *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            return {"error": proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"], "wall_s": wall}
        report = rep.read_text()
        fit = json.loads(out.read_text())
        user, sys_s = _time_field(report, "User time (seconds)"), _time_field(report, "System time (seconds)")
        return {"wall_s": wall, "process_cpu_s": (user or 0) + (sys_s or 0), "simulations": fit.get("simulations"),
                "fit": fit, "time_user_s": user, "time_sys_s": sys_s,
                "time_wall_s": _time_field(report, "Elapsed (wall clock) time (h:mm:ss or m:ss)"),
                "load_average_1min_at_start": load}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("json")
    ap.add_argument("--fabrics", type=int, nargs="*", default=list(range(1, 11)))
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--fit-args", default="", help="extra 'workbench fit' options, one string")
    ap.add_argument("--merge", nargs="*", default=None, help="merge these shard files into JSON instead of fitting")
    args = ap.parse_args(argv)
    out = Path(args.json)
    if args.merge is not None:
        shards = [json.loads(Path(p).read_text()) for p in args.merge]
        merged = {k: v for k, v in shards[0].items() if k != "fits"}
        merged["fits"] = dict(sorted((k, v) for s in shards for k, v in s["fits"].items()))
        out.write_text(json.dumps(merged, indent=1, default=float))
        return 0
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    result = {"device": "cpu", "card": "cpu (this 2-core shared box)", "commit": commit,
              "command": f"workbench fit FABRIC --json OUT {args.fit_args} (under /usr/bin/time -v)".replace("  ", " "),
              "fits": {}}
    for n in args.fabrics:
        name = f"fabric_{n:02d}"
        sys.stderr.write(f"fit_cpu_table: {name}\n")
        result["fits"][name] = fit_one(Path(args.data) / f"{name}.npz", args.fit_args.split())
        out.write_text(json.dumps(result, indent=1, default=float))
        r = result["fits"][name]
        sys.stderr.write(f"fit_cpu_table: {name} {r.get('process_cpu_s', 0):.0f} s CPU, {r['wall_s']:.0f} s wall"
                         f"{' ERROR ' + str(r['error']) if 'error' in r else ''}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
