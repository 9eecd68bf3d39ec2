"""``workbench bench measure``: measuring the 48 captures of one real fabric (goal: under 10 s on 2 cores).

Two timings, each the median of ``repeats`` runs:

- ``sample_set_s``: load ``fabric_01.npz`` and measure all 48 captures in this process, through the same
  functions ``workbench measure`` uses (frame checks included);
- ``cli_s``: the whole ``workbench measure fabric_01.npz --json OUT`` command in a fresh process
  (Python start-up and imports included);

plus ``per_capture_ms``, the median time of ``measure_mesh`` on one ~2.7k-vertex capture (what the
simulator pays per equilibrium mesh). CPU seconds (``*_cpu_s``) are recorded beside the wall-clock
seconds: on a shared machine the wall clock also counts other people's work (``load_average``).
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOAL_S = 10.0


def _data_dir() -> Path:
    env = os.environ.get("DRAPE_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "data"


def run(args) -> dict:
    from scanner_io.errors import InputError
    from scanner_io.measure import measure_mesh, measure_sample_set
    from scanner_io.meshio import load_sample_set

    npz = _data_dir() / "cusick_bdp" / "fabric_01.npz"
    if not npz.is_file():
        raise InputError(f"benchmark data {npz} not found (set DRAPE_SHARED_DATA to the shared data folder)")
    repeats = 1 if getattr(args, "quick", False) else 3
    set_times, set_cpu, captures = [], [], 0
    for k in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = measure_sample_set(load_sample_set(npz))
        set_times.append(time.perf_counter() - t0)
        set_cpu.append(time.process_time() - c0)
        captures = len(result["captures"])
        sys.stderr.write(f"bench measure: sample set run {k + 1}/{repeats}: {set_times[-1]:.2f} s\n")
    mesh = load_sample_set(npz).captures[0].mesh
    measure_mesh(mesh)
    per = []
    for _ in range(5 if repeats > 1 else 2):
        t0 = time.perf_counter()
        measure_mesh(mesh)
        per.append(time.perf_counter() - t0)
    cli_times, cli_cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        for k in range(repeats):
            t0 = time.perf_counter()
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            proc = subprocess.run([sys.executable, "-m", "workbench", "measure", str(npz), "--json", str(out)],
                                  capture_output=True, text=True)
            cli_times.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cli_cpu.append((after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime))
            if proc.returncode != 0:
                raise RuntimeError(f"workbench measure failed: {proc.stderr.strip()}")
            sys.stderr.write(f"bench measure: CLI run {k + 1}/{repeats}: {cli_times[-1]:.2f} s\n")
    cli_median = statistics.median(cli_times)
    return {
        "input": str(npz), "captures": captures, "repeats": repeats,
        "sample_set_s": statistics.median(set_times), "sample_set_runs_s": set_times,
        "sample_set_cpu_s": statistics.median(set_cpu),
        "cli_s": cli_median, "cli_runs_s": cli_times, "cli_cpu_s": statistics.median(cli_cpu),
        "per_capture_ms": 1000 * statistics.median(per),
        "goal_s": GOAL_S, "goal_met": cli_median < GOAL_S,
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }
