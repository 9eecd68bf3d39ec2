"""The seed perturbation scaled at the sample edge (session 14): the drape goals re-measured against the old scaling
(docs/simulator.md, "The seed perturbation's amplitude fixed (session 14)").

The drapes themselves come from benchmarks/sim_pert11.py at A = 2 mm (its A now means the edge peak), written to
benchmarks/results/sim_pert16_{refinement,curve,rotation,fabric}.jsonl. This script adds goal B's one-drape CPU time
with the old and the new scaling interleaved in one process, and the summary against the session-8/9 rows.

    PYTHONPATH=. python benchmarks/sim_pert16.py goalb OUT.jsonl [REPS]  # 36 single drapes x {old, new} x REPS
    PYTHONPATH=. python benchmarks/sim_pert16.py summary OUT.json        # the docs' tables
"""

from __future__ import annotations

import json
import os
import sys
import time
from contextlib import contextmanager

import numpy as np

from study_log import append_row, histogram, standard_error

RESULTS = "benchmarks/results"
GOAL_B_LENGTHS = (0.012, 0.02, 0.03)
GOAL_B_SEEDS = range(12)


def grid_scaled_perturbation(rest, p, seed, max_order: int = 12):
    """The seed field as scaled before session 14 (peak ``p.perturbation`` over all nodes of ``rest``, the whole
    square grid): the baseline of the interleaved timing, the same draws as sim.builder.perturbation."""
    rng = np.random.default_rng(seed)
    r = np.hypot(rest[:, 0], rest[:, 1])
    phi = np.arctan2(rest[:, 1], rest[:, 0])
    rp, rs = 0.5 * p.pedestal_diameter, 0.5 * p.sample_diameter
    ramp = np.clip((r - rp) / (rs - rp), 0.0, None) ** 2
    orders = np.arange(2, max_order + 1)
    a = rng.standard_normal(len(orders))
    phase = rng.uniform(0, 2 * np.pi, len(orders))
    field = (a[None, :] * np.cos(orders[None, :] * phi[:, None] + phase[None, :])).sum(axis=1) * ramp
    peak = np.abs(field).max()
    return field * (p.perturbation / peak) if peak > 0 else field


@contextmanager
def seed_scaling(name: str):
    """Drape with the "edge" (today's) or the "grid" (pre-session-14) scaling of the seed field."""
    import sim.builder as builder

    shipped = builder.perturbation
    if name == "grid":
        builder.perturbation = grid_scaled_perturbation
    try:
        yield
    finally:
        builder.perturbation = shipped


def goal_b(out: str, reps: int = 1) -> None:
    """Goal B (issue #3): one 6 mm drape per solve to equilibrium, c = 1.2 / 2 / 3 cm x seeds 0-11, with each
    scaling, the two interleaved drape by drape so that they share the box's load; process CPU seconds."""
    from sim.drape import simulate_drapes
    from sim.params import ClothParams

    simulate_drapes([ClothParams.from_bending_length(0.02)], [0], max_steps=400, measure_meshes=False,
                    raise_on_failure=False)  # warm-up: Warp's kernel load
    for rep in range(reps):
        for c in GOAL_B_LENGTHS:
            for seed in GOAL_B_SEEDS:
                for scaling in ("grid", "edge"):
                    with seed_scaling(scaling):
                        t0, w0 = time.process_time(), time.perf_counter()
                        b = simulate_drapes([ClothParams.from_bending_length(c)], [seed], measure_meshes=False)
                        cpu, wall = time.process_time() - t0, time.perf_counter() - w0
                    d = b.drapes[0]
                    append_row(out, {"part": "goal_b", "scaling": scaling, "c": c, "seed": seed, "rep": rep,
                                     "steps": d.steps, "converged": d.converged, "cpu_s": cpu, "wall_s": wall})


def _rows(name: str) -> list[dict]:
    path = f"{RESULTS}/{name}"
    return [json.loads(x) for x in open(path)] if os.path.exists(path) else []


def _by_seed(rows, c, h) -> dict:
    """seed -> (dc, nodes, steps) of the refine rows at (c, h)."""
    got = {}
    for r in rows:
        if abs(r["c"] - c) < 1e-9 and abs(r["h"] - h) < 1e-9:
            got.update({s: (d, n, st) for s, d, n, st in zip(r["seeds"], r["dc"], r["nodes"], r["steps"])})
    return got


def refinement_table() -> list[dict]:
    """6 -> 3 mm paired changes with the edge scaling, beside the grid-scaled rows of sim_pert11_summary.json."""
    rows = _rows("sim_pert16_refinement.jsonl")
    before = {(round(e["bending_length_m"], 4), tuple(e["seeds"])): e
              for e in json.load(open(f"{RESULTS}/sim_pert11_summary.json"))["refinement"]
              if abs(e["perturbation_m"] - 0.002) < 1e-9}
    table = []
    for c in (0.012, 0.02, 0.03):
        coarse, fine = _by_seed(rows, c, 0.006), _by_seed(rows, c, 0.003)
        for seeds in (range(12), range(24), range(48)):
            if not all(s in coarse and s in fine for s in seeds):
                continue
            a = np.array([coarse[s][0] for s in seeds])
            b = np.array([fine[s][0] for s in seeds])
            entry = {"bending_length_m": c, "seeds": [seeds.start, seeds.stop - 1]}
            for name, d, x in (("6mm", coarse, a), ("3mm", fine, b)):
                steps = [d[s][2] for s in seeds]
                entry[name] = {"dc_mean": float(x.mean()), "dc_se": standard_error(x),
                               "nodes": histogram(d[s][1] for s in seeds), "steps_total": int(sum(steps)),
                               "steps_max": int(max(steps)), "slowest_seed": int(list(seeds)[int(np.argmax(steps))])}
            entry["change_6_to_3mm"] = [float(b.mean() - a.mean()), standard_error(b - a)]
            entry["same_nodes_6_and_3mm"] = int(sum(coarse[s][1] == fine[s][1] for s in seeds))
            old = before.get((round(c, 4), (seeds.start, seeds.stop - 1)))
            if old:
                entry["grid_scaled"] = {k: old[k] for k in ("6mm", "3mm", "change_6_to_3mm", "same_nodes_6_and_3mm")}
            table.append(entry)
    return table


def fabric_table() -> list[dict]:
    sel = _rows("sim_pert16_fabric.jsonl")
    if not sel:
        return []
    dc = np.array([d for r in sel for d in r["dc"]])
    nodes = [n for r in sel for n in r["nodes"]]
    return [{"fabric": sel[0]["fabric"], "h": sel[0]["h"], "seeds": [s for r in sel for s in r["seeds"]],
             "dc": dc.tolist(), "nodes": nodes, "dc_mean": float(dc.mean()), "dc_se": standard_error(dc),
             "nodes_mean": float(np.mean(nodes)), "nodes_se": standard_error(nodes),
             "nodes_median": float(np.median(nodes)), "nodes_counts": histogram(nodes),
             "steps_total": int(sum(s for r in sel for s in r["steps"])),
             "process_cpu_s": sum(r["process_cpu_s"] for r in sel)}]


def curve_table() -> list[dict]:
    out = []
    base = [b for b in _rows("sim_clamp9_curve.jsonl") if b["order"] == 3][0]["summary"]
    for r in _rows("sim_pert16_curve.jsonl"):
        r.pop("drapes", None)
        r["grid_scaled"] = {str(b["bending_length_m"]): {"dc_mean": b["dc_mean"], "nodes": b["nodes"]} for b in base}
        r["dc_shift_against_grid_scaled"] = {str(a["bending_length_m"]): a["dc_mean"] - b["dc_mean"]
                                             for a, b in zip(r["summary"], base)}
        dcs = [a["dc_mean"] for a in r["summary"]]
        r["monotonic"] = bool(all(x < y for x, y in zip(dcs, dcs[1:])))
        out.append(r)
    return out


def goal_b_table() -> dict:
    rows = _rows("sim_pert16_goal_b.jsonl")
    out = {}
    for scaling in ("grid", "edge"):
        sel = [r for r in rows if r["scaling"] == scaling]
        if not sel:
            continue
        cpu = np.array([r["cpu_s"] for r in sel])
        slow = sel[int(np.argmax(cpu))]
        most = max(sel, key=lambda r: r["steps"])
        out[scaling] = {"drapes": len(sel), "cpu_mean_s": float(cpu.mean()), "cpu_max_s": float(cpu.max()),
                        "under_2s": int((cpu < 2.0).sum()), "slowest": {k: slow[k] for k in ("c", "seed", "steps", "cpu_s")},
                        "most_steps": {k: most[k] for k in ("c", "seed", "steps", "cpu_s")},
                        "steps_total": int(sum(r["steps"] for r in sel if r["rep"] == 0)),
                        "ms_per_step": float(1000 * cpu.sum() / sum(r["steps"] for r in sel)),
                        "all_converged": all(r["converged"] for r in sel),
                        "load_average_1min": [float(min(r["load_average"][0] for r in sel)),
                                              float(max(r["load_average"][0] for r in sel))]}
    return out


def summary(out: str) -> None:
    json.dump({"what": "the seed field scaled to peak A = 2 mm at the sample edge (session 14) against the grid-scaled "
                       "field of sessions 8-13; benchmarks/sim_pert16.py, sim_pert11.py; docs/simulator.md, 'The seed "
                       "perturbation's amplitude fixed (session 14)'",
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "machine": "shared 2-core development box (load averages in the jsonl rows)",
               "refinement": refinement_table(), "fabric": fabric_table(), "curve": curve_table(),
               "rotation": _rows("sim_pert16_rotation.jsonl"), "goal_b": goal_b_table()}, open(out, "w"), indent=1)


if __name__ == "__main__":
    part, out, *rest = sys.argv[1:]
    if part == "goalb":
        goal_b(out, int(rest[0]) if rest else 1)
    elif part == "summary":
        summary(out)
    else:
        raise SystemExit(f"unknown part {part}")
