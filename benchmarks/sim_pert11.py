"""The initial perturbation's amplitude (ClothParams.perturbation, A) against the open drape goals of issues #3
and #4 (docs/simulator.md, "The initial perturbation (session 9)"). Default model otherwise (cell shear + angle
form, balanced second-order clamp).

    PYTHONPATH=. python benchmarks/sim_pert11.py refine OUT.jsonl A C H [NSEEDS [FIRST]]  # one refinement chunk
    PYTHONPATH=. python benchmarks/sim_pert11.py fabric OUT.jsonl A [NAME [H [NSEEDS [FIRST]]]]  # fitted fabric
    PYTHONPATH=. python benchmarks/sim_pert11.py curve OUT.jsonl A                        # DC curve c = 0.8-4 cm
    PYTHONPATH=. python benchmarks/sim_pert11.py rotation OUT.jsonl A                     # 45 deg grid, 4 seeds
    PYTHONPATH=. python benchmarks/sim_pert11.py single OUT.jsonl A C SEED [A C SEED ...]  # one-drape CPU, 6 mm
    PYTHONPATH=. python benchmarks/sim_pert11.py summary OUT.json                         # the docs' tables

A in metres: since session 14 the seed field's peak at the sample edge (sim.builder.perturbation); the session-9 rows
in sim_pert11_*.jsonl ran with the earlier grid-scaled field (0.18-0.48 A on the sample). Every part appends one JSON line with the process CPU time, the wall time and the load average, so
that the study runs in chunks of a few minutes each.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from sim.params import ClothParams
from study_log import append_row as _append, timed_dc_curve, timed_refinement

RESULTS = "benchmarks/results"


def refine(out: str, amp: float, c: float, h: float, nseeds: int = 12, first: int = 0) -> None:
    _append(out, {"part": "refine", "perturbation": amp, "c": c, "h": h,
                  **timed_refinement(c, h, range(first, first + nseeds), {"perturbation": amp})})


def fitted_params(name: str) -> dict:
    """The fitted model parameters of one fabric (benchmarks/results/fit_cpu_clamp3.json, the current defaults)."""
    return json.load(open(f"{RESULTS}/fit_cpu_clamp3.json"))["fits"][name]["fit"]["params"]


def fabric(out: str, amp: float, name: str = "fabric_03", h: float = 0.004, nseeds: int = 6, first: int = 0) -> None:
    """Drapes of a fitted fabric (its bending length, ratio and axis) at amplitude ``amp``, seeds first.."""
    from sim.validate import _run

    fp = fitted_params(name)
    kw = {"perturbation": amp}
    if fp.get("bending_ratio") is not None:
        kw.update(bending_ratio=fp["bending_ratio"], bending_axis_deg=fp.get("bending_axis_deg", 0.0))
    params = [ClothParams.from_bending_length(fp["bending_length_m"], **kw) for _ in range(nseeds)]
    t0, w0 = time.process_time(), time.perf_counter()
    seeds = list(range(first, first + nseeds))
    batch, r = _run(params, seeds, h)
    dcs = [x["dc_percent"] for x in r]
    _append(out, {"part": "fabric", "fabric": name, "perturbation": amp, "h": h, "params": kw | fp,
                  "seeds": seeds, "dc": dcs, "nodes": [x["nodes"] for x in r],
                  "steps": [x["steps"] for x in r], "converged": [x["converged"] for x in r],
                  "dc_mean": float(np.mean(dcs)), "dc_standard_error": _se(dcs),
                  "process_cpu_s": time.process_time() - t0, "wall_s": time.perf_counter() - w0})


def curve(out: str, amp: float) -> None:
    _append(out, {"part": "curve", "perturbation": amp, **timed_dc_curve({"perturbation": amp})})


def single(out: str, cases, reps: int = 2) -> None:
    """Single-drape CPU time (issue #3 goal B) at 6 mm of (A, c, seed) cases, interleaved over ``reps``."""
    from sim.drape import measure, simulate_drapes

    simulate_drapes([ClothParams.from_bending_length(0.02)], [0], max_steps=400, measure_meshes=False,
                    raise_on_failure=False)  # warm-up: Warp's kernel load
    for rep in range(reps):
        for amp, c, seed in cases:
            p = ClothParams.from_bending_length(c, perturbation=amp)
            t0, w0 = time.process_time(), time.perf_counter()
            b = simulate_drapes([p], [seed], measure_meshes=False)
            cpu, wall = time.process_time() - t0, time.perf_counter() - w0
            b.drapes[0].metrics = measure(b.drapes[0])  # outside the timing: the drape is what goal B times
            _append(out, {"part": "single", "perturbation": amp, "c": c, "seed": seed, "rep": rep,
                          "steps": b.drapes[0].steps, "converged": b.drapes[0].converged,
                          "dc": b.drapes[0].dc_percent, "nodes": b.drapes[0].nodes,
                          "cpu_s": cpu, "wall_s": wall})


def rotation(out: str, amp: float) -> None:
    """The 45 deg grid rotation check of ``python -m sim.validate --only rotation`` (c = 1.2 / 2 / 3 cm, seeds 0-3)
    at amplitude ``amp``."""
    from sim.validate import mean_dc_pair

    kw = {"perturbation": amp}
    for c in (0.012, 0.02, 0.03):
        t0, w0 = time.process_time(), time.perf_counter()
        r = mean_dc_pair(c, [0, 1, 2, 3], dict(kw), {"grid_angle_deg": 45.0, **kw})
        _append(out, {"part": "rotation", "perturbation": amp, "c": c, **r,
                      "process_cpu_s": time.process_time() - t0, "wall_s": time.perf_counter() - w0})


def _se(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0


def _drapes(rows, amp, c, h) -> dict:
    """seed -> (dc, nodes, steps) of every refine row at (amp, c, h)."""
    got = {}
    for r in rows:
        if abs(r["perturbation"] - amp) < 1e-9 and abs(r["c"] - c) < 1e-9 and abs(r["h"] - h) < 1e-9:
            got.update({s: (d, n, st) for s, d, n, st in zip(r["seeds"], r["dc"], r["nodes"], r["steps"])})
    return got


def summary(out: str) -> None:
    """The tables of docs/simulator.md from the parts' JSON lines. A = 2 mm's 3 and 4 mm drapes are session 8's
    committed ones (sim_clamp9_refinement.jsonl, order 3 = today's model); its 6 mm drapes at c = 2 cm, rerun here,
    reproduce them seed for seed."""
    rows = [json.loads(x) for x in open(f"{RESULTS}/sim_pert11_refinement.jsonl")]
    rows += [{**r, "perturbation": 0.002} for r in (json.loads(x) for x in open(f"{RESULTS}/sim_clamp9_refinement.jsonl"))
             if r["order"] == 3 and not (r["c"] == 0.02 and r["h"] == 0.006 and r["seeds"][0] == 0)]
    table = []
    for amp in sorted({r["perturbation"] for r in rows}):
        for c in (0.012, 0.02, 0.03):
            coarse, fine = _drapes(rows, amp, c, 0.006), _drapes(rows, amp, c, 0.003)
            for seeds in (range(12), range(24)):
                if not all(s in coarse and s in fine for s in seeds):
                    continue
                a = np.array([coarse[s][0] for s in seeds])
                b = np.array([fine[s][0] for s in seeds])
                entry = {"perturbation_m": amp, "bending_length_m": c, "seeds": [seeds.start, seeds.stop - 1]}
                for name, d, x in (("6mm", coarse, a), ("3mm", fine, b)):
                    nodes = [d[s][1] for s in seeds]
                    steps = [d[s][2] for s in seeds]
                    entry[name] = {"dc_mean": float(x.mean()), "dc_se": _se(x),
                                   "nodes": {str(n): nodes.count(n) for n in sorted(set(nodes))},
                                   "steps_total": int(sum(steps)), "steps_max": int(max(steps)),
                                   "slowest_seed": int(list(seeds)[int(np.argmax(steps))])}
                entry["change_6_to_3mm"] = [float(b.mean() - a.mean()), _se(b - a)]  # paired: same seeds, same field
                entry["same_nodes_6_and_3mm"] = sum(coarse[s][1] == fine[s][1] for s in seeds)
                table.append(entry)
    fabric = [json.loads(x) for x in open(f"{RESULTS}/sim_pert11_fabric.jsonl")]
    fabric_table = []
    for name, amp, h in sorted({(r["fabric"], r["perturbation"], r["h"]) for r in fabric}):
        sel = [r for r in fabric if (r["fabric"], r["perturbation"], r["h"]) == (name, amp, h)]
        seeds = [s for r in sel for s in r["seeds"]]
        dc = np.array([d for r in sel for d in r["dc"]])
        nodes = [n for r in sel for n in r["nodes"]]
        steps = [n for r in sel for n in r["steps"]]
        fabric_table.append({"fabric": name, "perturbation_m": amp, "h": h, "seeds": seeds, "dc": dc.tolist(),
                             "nodes": nodes, "dc_mean": float(dc.mean()), "dc_se": _se(dc),
                             "nodes_mean": float(np.mean(nodes)), "nodes_median": float(np.median(nodes)),
                             "nodes_counts": {str(n): nodes.count(n) for n in sorted(set(nodes))},
                             "steps_total": int(sum(steps)), "process_cpu_s": sum(r["process_cpu_s"] for r in sel)})
    extra = {}
    for part in ("curve", "rotation", "single"):
        path = f"{RESULTS}/sim_pert11_{part}.jsonl"
        if os.path.exists(path):
            extra[part] = [json.loads(x) for x in open(path)]
    for r in extra.get("curve", []):
        r.pop("drapes", None)
        # A = 2 mm: session 8's curve of today's model (sim_clamp9_curve.jsonl, order 3), the same lengths and seeds
        base = [json.loads(x) for x in open(f"{RESULTS}/sim_clamp9_curve.jsonl")]
        base = [b for b in base if b["order"] == 3][0]["summary"]
        r["dc_shift_against_2mm"] = {str(a["bending_length_m"]): a["dc_mean"] - b["dc_mean"]
                                     for a, b in zip(r["summary"], base)}
        r["nodes_2mm"] = {str(b["bending_length_m"]): b["nodes"] for b in base}
        r["dc_mean_2mm"] = {str(b["bending_length_m"]): b["dc_mean"] for b in base}
    json.dump({"what": "ClothParams.perturbation (A) against the refinement, fabric 3, DC-curve and timing goals; "
                       "benchmarks/sim_pert11.py; docs/simulator.md, 'The initial perturbation (session 9)'",
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "machine": "shared 2-core development box (load averages in the jsonl rows)",
               "refinement": table, "fabric": fabric_table, **extra}, open(out, "w"), indent=1)


if __name__ == "__main__":
    part, out, *rest = sys.argv[1:]
    if part == "refine":
        refine(out, float(rest[0]), float(rest[1]), float(rest[2]), int(rest[3]) if len(rest) > 3 else 12,
               int(rest[4]) if len(rest) > 4 else 0)
    elif part == "fabric":
        fabric(out, float(rest[0]), rest[1] if len(rest) > 1 else "fabric_03",
               float(rest[2]) if len(rest) > 2 else 0.004, int(rest[3]) if len(rest) > 3 else 6,
               int(rest[4]) if len(rest) > 4 else 0)
    elif part == "curve":
        curve(out, float(rest[0]))
    elif part == "rotation":
        rotation(out, float(rest[0]))
    elif part == "summary":
        summary(out)
    elif part == "single":  # A C SEED [A C SEED ...]
        single(out, [(float(rest[i]), float(rest[i + 1]), int(rest[i + 2])) for i in range(0, len(rest), 3)])
    else:
        raise SystemExit(f"unknown part {part}")
