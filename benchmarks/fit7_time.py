"""Fit time of real fabrics by stage, before and after the session-8 savings (issue 4: < 60 s of CPU per fabric).

Each run is one `workbench fit FABRIC --json OUT [--seed N]` process under `/usr/bin/time -v`; the variant sets
FitOptions fields the CLI does not expose (the child wraps sim.fitting.fit.fit_captures, nothing else changes):

* ``before``: ``reuse_flat_drops=False, fine_stop_gain_se=0`` (the fit of main before the savings);
* ``after``: the defaults.

A before and an after of the same fabric run side by side (two processes at once), so each pair sees the same
load on this 2-core box; the JSON keeps the per-stage breakdown (the fit JSON's ``timing``) of every run.

    python benchmarks/fit7_time.py OUT.json --fabrics 3 1 10 [--seed 1]      # pairs, one fabric at a time
    python benchmarks/fit7_time.py OUT.json --merge A.json B.json             # one file
    python benchmarks/fit7_time.py OUT.json --table                           # the before/after table (Markdown)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_cpu_table import DATA, _time_field  # noqa: E402

VARIANTS = {"before": {"reuse_flat_drops": False, "fine_stop_gain_se": 0.0}, "after": {}}
# a probe, not a proposed default: the node stage with room for its third rung (run with --child budget30 fit ...)
PROBES = {"budget30": {"node_max_simulations": 30}}


def _child(variant: str, argv: list[str]) -> int:
    import dataclasses

    import sim.fitting.fit as fit_module
    from workbench.cli import main

    original = fit_module.fit_captures

    def fit_captures(captures, meta, sets=None, options=None, **kw):
        return original(captures, meta, sets, dataclasses.replace(options, **{**VARIANTS, **PROBES}[variant]), **kw)

    fit_module.fit_captures = fit_captures
    return main(argv)


def _summary(fit: dict) -> dict:
    """The figures the comparison reads: result, cost, and the stage breakdown."""
    q, p = fit["quality"], fit["params"]
    ns = fit.get("node_stage") or {}
    return {"bending_length_mm": 1000 * p["bending_length_m"], "shear_ratio": p.get("shear_ratio", 1.0),
            "softening": p.get("softening", 0.0), "dc_sim": q["dc_percent_sim"], "dc_measured": q["dc_percent_measured"],
            "nodes_sim_mode": q["nodes_sim"], "nodes_measured_mode": q["nodes_measured"],
            "nodes_counts_sim": q["nodes_counts_sim"], "rms_best_seed_mm": q["rms_radial_mm"],
            "rms_seed_mean_mm": q["rms_radial_mm_seed_mean"], "objective_m2": q["objective"],
            "bending_length_sd_mm": (1000 * fit["uncertainty"]["bending_length_m"]["capture_spread_sd"]
                                     if fit["uncertainty"]["bending_length_m"]["capture_spread_sd"] else None),
            "simulations": fit["simulations"], "simulations_per_grid": fit["simulations_per_grid"],
            "solver_steps": fit["solver_steps"], "node_stage_triggered": ns.get("triggered"),
            "node_stage_accepted": ns.get("accepted"),
            "node_stage_base_bending_length_mm": (1000 * ns["base"]["bending_length_m"] if ns.get("base") else None),
            "stopped_early": fit["resolution"].get("stopped_early"),
            "fit_cpu_s": fit.get("cpu_seconds"), "timing_phases": fit["timing"]["phases"],
            "node_stage_candidates": [{k: v for k, v in c.items()} for c in ns.get("candidates", [])],
            "node_stage_base_uncertainty": ((ns.get("base") or {}).get("uncertainty") or {}).get("bending_length_m"),
            "node_stage_base_quality": {k: v for k, v in ((ns.get("base") or {}).get("quality") or {}).items()
                                        if k in ("dc_percent_sim", "nodes_counts_sim", "rms_radial_mm", "objective")},
            "timing_stages": fit["timing"]["stages"], "timing_batches": fit["timing"]["batches"],
            "evaluations": fit["evaluations"]}


def _start(path: Path, variant: str, seed: int, tmp: Path):
    out, rep = tmp / f"{variant}.json", tmp / f"{variant}.time"
    cmd = ["nice", "-n", "5", "/usr/bin/time", "-v", "-o", str(rep), sys.executable, __file__, "--child", variant,
           "fit", str(path), "--json", str(out), "--seed", str(seed)]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True), out, rep


def run_pair(path: Path, seed: int) -> dict:
    """before and after of one fabric, at once."""
    with tempfile.TemporaryDirectory() as tmp:
        load0, t0 = os.getloadavg(), time.perf_counter()
        procs = {v: _start(path, v, seed, Path(tmp)) for v in VARIANTS}
        rows = {}
        for v, (proc, out, rep) in procs.items():
            _, err = proc.communicate()
            if proc.returncode != 0:
                rows[v] = {"error": err.strip().splitlines()[-1:]}
                continue
            report = rep.read_text()
            user, sys_s = _time_field(report, "User time (seconds)"), _time_field(report, "System time (seconds)")
            rows[v] = {"process_cpu_s": (user or 0) + (sys_s or 0), "time_user_s": user, "time_sys_s": sys_s,
                       "wall_s": _time_field(report, "Elapsed (wall clock) time (h:mm:ss or m:ss)"),
                       "options": VARIANTS[v], **_summary(json.loads(out.read_text()))}
        return {"seed": seed, "load_average_at_start": list(load0), "load_average_at_end": list(os.getloadavg()),
                "pair_wall_s": time.perf_counter() - t0, **rows}


def table(result: dict) -> str:
    """Before and after of every run, side by side, and the per-stage CPU of each."""
    lines = ["| run | variant | CPU s (load at start) | sims (per grid) | c (mm) | shear | DC sim (meas.) | nodes sim "
             "(meas. mode) | rms best / seed avg (mm) | J (1e-6 m²) |", "|---|---|---|---|---|---|---|---|---|---|"]
    stages = ["| run | variant | stage | drapes (+ reused) | solver steps | solve CPU s | CPU s per drape |",
              "|---|---|---|---|---|---|---|"]
    for key, r in result["runs"].items():
        for v in VARIANTS:
            x = r.get(v, {})
            if "error" in x or not x:
                lines.append(f"| {key} | {v} | error: {x.get('error')} | | | | | | | |")
                continue
            grids = ", ".join(f"{k}: {n}" for k, n in x["simulations_per_grid"].items())
            counts = " ".join(f"{k}:{n}" for k, n in x["nodes_counts_sim"].items())
            lines.append(f"| {key} | {v} | {x['process_cpu_s']:.1f} ({r['load_average_at_start'][0]:.1f}) | "
                         f"{x['simulations']} ({grids}) | {x['bending_length_mm']:.2f} | {x['shear_ratio']:g} | "
                         f"{x['dc_sim']:.1f} ({x['dc_measured']:.1f}) | {counts} ({x['nodes_measured_mode']}) | "
                         f"{x['rms_best_seed_mm']:.2f} / {x['rms_seed_mean_mm']:.2f} | {1e6 * x['objective_m2']:.0f} |")
            ph = x["timing_phases"]
            for name, st in x["timing_stages"].items():
                per = st["solve_cpu_s_per_drape"]
                stages.append(f"| {key} | {v} | {name} | {st['drapes']} (+{st['reused_flat_drops']}) | "
                              f"{st['solver_steps']} | {st['solve_cpu_s']:.1f} | {per:.2f} |" if per is not None else
                              f"| {key} | {v} | {name} | 0 (+{st['reused_flat_drops']}) | 0 | 0 | - |")
            other = (x["fit_cpu_s"] - sum(st["solve_cpu_s"] + st["measure_cpu_s"] for st in x["timing_stages"].values())
                     - sum(p["cpu_s"] for p in ph.values() if p is not ph.get("node stage")))
            stages.append(f"| {key} | {v} | measuring sims / start / quality / uncertainty / rest (loading captures "
                          f"and database, scoring) | "
                          f"| | {sum(st['measure_cpu_s'] for st in x['timing_stages'].values()):.1f} / "
                          f"{ph.get('start', {}).get('cpu_s', 0):.1f} / {ph.get('quality', {}).get('cpu_s', 0):.1f} / "
                          f"{ph.get('uncertainty', {}).get('cpu_s', 0):.1f} / {other:.1f} | |")
    return "\n".join(lines) + "\n\n" + "\n".join(stages) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        return _child(argv[1], argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--fabrics", type=int, nargs="*", default=[3])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--merge", nargs="*")
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.table:
        sys.stdout.write(table(json.loads(out.read_text())))
        return 0
    result = json.loads(out.read_text()) if out.exists() else {
        "command": "python benchmarks/fit7_time.py OUT --fabrics N... [--seed S] (each run: nice -n 5 /usr/bin/time -v "
                   "workbench fit fabric_NN.npz --json OUT --seed S, before and after side by side)",
        "variants": VARIANTS, "device": "cpu (this 2-core shared box)", "runs": {}}
    if args.merge:
        for f in args.merge:
            result["runs"].update(json.loads(Path(f).read_text())["runs"])
    for n in args.fabrics if not args.merge else []:
        key = f"fabric_{n:02d} seed {args.seed}"
        sys.stderr.write(f"{key}: before and after side by side\n")
        result["runs"][key] = run_pair(DATA / f"fabric_{n:02d}.npz", args.seed)
        out.write_text(json.dumps(result, indent=1))
        r = result["runs"][key]
        for v in VARIANTS:
            if "error" not in r[v]:
                sys.stderr.write(f"  {v}: {r[v]['process_cpu_s']:.1f} s CPU, {r[v]['simulations']} sims, "
                                 f"c {r[v]['bending_length_mm']:.2f} mm, DC {r[v]['dc_sim']:.1f}, "
                                 f"nodes {r[v]['nodes_sim_mode']}, rms {r[v]['rms_best_seed_mm']:.2f}\n")
            else:
                sys.stderr.write(f"  {v}: {r[v]['error']}\n")
    out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
