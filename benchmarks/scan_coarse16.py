"""Session-14 study: what makes a coarse virtual scan's DC low, the level count or the camera resolution?

Runs ``workbench scan`` of the shipped demo drape (hem plan) at a few (--levels, --scale) pairs, one process at
a time under ``nice -n 5``, and records per run: DC, nodes, drape height, each level's z and angular coverage,
the child's CPU seconds (getrusage) and the load average. The demo mesh itself measures DC 43.3 %, 9 nodes
(``workbench measure assets/demo_drape.ply``). Results: benchmarks/results/scan_coarse16.jsonl;
docs/audit_session13.md, "Session 14".

    PYTHONPATH=$PWD python benchmarks/scan_coarse16.py --out benchmarks/results/scan_coarse16.jsonl \
        --runs 4:0.25 6:0.25 10:0.25 6:0.1 6:0.5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def child_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_scan(levels: int, scale: float, work: Path) -> dict:
    """One scan of the demo drape; the record of what it measured and what it cost."""
    out = work / f"scan_L{levels}_s{scale:g}"
    shutil.rmtree(out, ignore_errors=True)
    result_json = work / f"scan_L{levels}_s{scale:g}.json"
    argv = ["scan", "--out", str(out), "--levels", str(levels), "--scale", f"{scale:g}", "--quiet",
            "--catalogue", str(work / "catalogue.sqlite"), "--json", str(result_json)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cpu0, wall0 = child_cpu_seconds(), time.perf_counter()
    proc = subprocess.run(["nice", "-n", "5", sys.executable, "-m", "workbench", *argv], env=env,
                          capture_output=True, text=True)
    record = {"levels": levels, "scale": scale, "argv": argv, "exit": proc.returncode,
              "cpu_s": round(child_cpu_seconds() - cpu0, 1), "wall_s": round(time.perf_counter() - wall0, 1),
              "load_average": " ".join(f"{v:.2f}" for v in os.getloadavg()),
              "stderr_tail": proc.stderr.splitlines()[-3:]}
    if proc.returncode != 0:
        return record
    result = json.loads(result_json.read_text())
    metrics = result["metrics"]
    capture = metrics["captures"][0]
    record.update(dc_percent=round(capture["dc_percent"], 2), nodes=capture["nodes"],
                  drape_height_mm=round(capture["drape_height_mm"], 1),
                  warnings=metrics["scan"].get("warnings", []) + result.get("warnings", []),
                  level_z_mm=[round(1000 * lv["z_m"], 1) for lv in metrics["scan"]["levels"]],
                  level_coverage=[round(lv["coverage"], 3) for lv in metrics["scan"]["levels"]],
                  level_curtain=[round(lv.get("curtain_fraction", float("nan")), 3)
                                 for lv in metrics["scan"]["levels"]])
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="JSONL file to append one record per run to")
    parser.add_argument("--runs", nargs="+", required=True, metavar="LEVELS:SCALE")
    parser.add_argument("--work", default=None, help="scratch folder (default: a temporary one)")
    args = parser.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="scan_coarse16_"))
    work.mkdir(parents=True, exist_ok=True)
    for spec in args.runs:
        levels, scale = spec.split(":")
        record = run_scan(int(levels), float(scale), work)
        print(json.dumps(record), flush=True)
        with open(args.out, "a") as handle:
            handle.write(json.dumps(record) + "\n")


if __name__ == "__main__":
    main()
