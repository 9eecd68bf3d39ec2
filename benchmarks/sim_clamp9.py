"""The balanced second-order clamp (ClothParams.clamp_order = 3) against the default (clamp_order 1), side by side
on the same strips and seeds, for every goal of issue #3 (docs/simulator.md, "The balanced second-order clamp").

    PYTHONPATH=. python benchmarks/sim_clamp9.py strips OUT.jsonl [FORM ...]    # cantilevers c/h = 2, 3, 5 x 6 f
    PYTHONPATH=. python benchmarks/sim_clamp9.py refine OUT.jsonl ORDER C H [NSEEDS [FIRST]]  # one refinement chunk
    PYTHONPATH=. python benchmarks/sim_clamp9.py curve OUT.jsonl ORDER          # DC curve c = 0.8-4 cm, 6 seeds
    PYTHONPATH=. python benchmarks/sim_clamp9.py single OUT.jsonl [C SEED ...]  # single-drape time, slowest seeds
    PYTHONPATH=. python benchmarks/sim_clamp9.py summary OUT.json               # the tables of docs/simulator.md

Every part appends JSON lines (one per strip / chunk / drape) with the process CPU time, the wall time and the
load average, so that a long study can run in chunks of a few minutes each. Model: cell shear + angle form (the
defaults) unless a strip's form says chord.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from sim.params import ClothParams
from study_log import append_row as _append, timed_dc_curve, timed_refinement

FRACTIONS = (-0.45, -0.25, -0.05, 0.05, 0.25, 0.45)  # where the clamp line falls between two nodes (in h)
C_STRIP = 0.012  # m; c/h = 2, 3, 5 at h = 6, 4, 2.4 mm (the session-5/6 strips), free length 2c
SPACINGS = {2: 0.006, 3: 0.004, 5: 0.0024}


def strip_error(p: ClothParams, length: float, h: float, f: float) -> tuple[float, bool]:
    """Error (%) of the bending length recovered from the tip drop of a 12 mm wide strip clamped at f h."""
    from sim import elastica
    from sim.builder import build_strip_model, strip_free_length
    from sim.solver import solve

    model, init = build_strip_model([p], length, 0.012, h, clamp_line=f * h)
    res = solve(model, init, max_steps=200000, speed_tol=2e-5, check_every=200)
    g = model.grid
    pos = res.positions[0].reshape(g.ny, g.nx, 3)
    tip = pos[:, -1].mean(0) + 0.5 * (pos[:, -1].mean(0) - pos[:, -2].mean(0))
    c = elastica.bending_length_from_tip(strip_free_length(g, 3) - f * h, -tip[2])
    return 100.0 * (c / p.bending_length - 1.0), bool(res.converged[0])


def strips(out: str, forms=("angle",)) -> None:
    for form in forms:
        for ratio, h in SPACINGS.items():
            for order in (1, 3):
                for f in FRACTIONS:
                    p = ClothParams.from_bending_length(C_STRIP, bend_form=form, clamp_order=order)
                    t0, w0 = time.process_time(), time.perf_counter()
                    err, ok = strip_error(p, 2 * C_STRIP, h, f)
                    _append(out, {"part": "strip", "c": C_STRIP, "L": 2 * C_STRIP, "h": h, "c_over_h": ratio,
                                  "f": f, "form": form, "order": order, "error_percent": err, "converged": ok,
                                  "cpu_s": time.process_time() - t0, "wall_s": time.perf_counter() - w0})


def refine(out: str, order: int, c: float, h: float, nseeds: int = 12, first: int = 0) -> None:
    _append(out, {"part": "refine", "order": order, "c": c, "h": h,
                  **timed_refinement(c, h, range(first, first + nseeds), {"clamp_order": order})})


def curve(out: str, order: int) -> None:
    _append(out, {"part": "curve", "order": order, **timed_dc_curve({"clamp_order": order})})


def single(out: str, reps: int = 2, cases=((0.02, 9), (0.02, 10), (0.012, 0))) -> None:
    """Single-drape CPU time (issue #3 goal B) of the default's slowest seeds (c = 2 cm seeds 9 and 10, 6 mm) and
    a typical one (c = 1.2 cm seed 0), both clamps interleaved; ``cases``: other (c, seed) pairs."""
    from sim.builder import build_drape_model
    from sim.drape import simulate_drapes
    from sim import kernels as K

    simulate_drapes([ClothParams.from_bending_length(0.02)], [0], max_steps=400, measure_meshes=False,
                    raise_on_failure=False)  # warm-up: Warp's kernel load
    for rep in range(reps):
        for c, seed in cases:
            for order in (1, 3):
                p = ClothParams.from_bending_length(c, clamp_order=order)
                dt = float(build_drape_model([p], [seed])[0].prm[0, K.P_DT])
                t0, w0 = time.process_time(), time.perf_counter()
                b = simulate_drapes([p], [seed], measure_meshes=False)
                _append(out, {"part": "single", "order": order, "c": c, "seed": seed, "rep": rep, "dt": dt,
                              "steps": b.drapes[0].steps, "converged": b.drapes[0].converged,
                              "cpu_s": time.process_time() - t0, "wall_s": time.perf_counter() - w0})


def _se(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1) / np.sqrt(len(x)))


def summary(out: str, results: str = "benchmarks/results") -> None:
    """Collect the parts' JSON lines (sim_clamp9_*.jsonl) into the tables of docs/simulator.md. Order 1's 4 and 3 mm
    refinement drapes of seeds 0-11 are the committed session-7 ones (sim_refinement_cellangle6*.json): its 6 mm
    drapes, rerun here, reproduce them seed for seed, so the code has not changed under them."""
    strips_rows = [json.loads(x) for x in open(f"{results}/sim_clamp9_strips.jsonl")]
    table = {}
    for r in strips_rows:
        key = f"{r['form']}, c/h = {r['c_over_h']}, order {r['order']}"
        table.setdefault(key, {})[str(r["f"])] = r["error_percent"]
    for key, v in table.items():
        v["max_abs"] = max(abs(x) for k, x in v.items())
    ref = json.load(open(f"{results}/sim_refinement_cellangle6.json"))["by_bending_length"]
    ref.update(json.load(open(f"{results}/sim_refinement_cellangle6_12mm.json"))["by_bending_length"])
    chunks = [json.loads(x) for x in open(f"{results}/sim_clamp9_refinement.jsonl")]

    def drapes(order, c, h, seeds):
        got = {}
        for r in chunks:
            if r["order"] == order and abs(r["c"] - c) < 1e-9 and abs(r["h"] - h) < 1e-9:
                got.update({s: (d, n, st) for s, d, n, st in zip(r["seeds"], r["dc"], r["nodes"], r["steps"])})
        if order == 1 and not all(s in got for s in seeds):
            old = ref[str(c)][str(h)]
            got.update({s: v for s, v in zip(range(12), zip(old["dc"], old["nodes"], old["steps"])) if s not in got})
        return [got[s] for s in seeds]

    refinement = []
    for c, seeds in ((0.012, range(12)), (0.02, range(12)), (0.02, range(24)), (0.03, range(12))):
        row = {"bending_length_m": c, "seeds": [seeds.start, seeds.stop - 1]}
        dc = {}
        for order in (1, 3):
            for h in (0.006, 0.004, 0.003):
                if len(seeds) == 24 and h == 0.004:
                    continue
                d = drapes(order, c, h, seeds)
                dc[order, h] = np.array([x[0] for x in d])
                row[f"order{order}_{h * 1e3:g}mm"] = {"dc_mean": float(dc[order, h].mean()), "dc_se": _se(dc[order, h]),
                                                      "nodes": [x[1] for x in d], "steps_total": int(sum(x[2] for x in d))}
            for h in (0.004, 0.003):
                if (order, h) in dc:
                    a, b = dc[order, 0.006], dc[order, h]
                    row[f"order{order}_6_to_{h * 1e3:g}mm"] = [float(b.mean() - a.mean()),
                                                              float(np.sqrt(_se(a) ** 2 + _se(b) ** 2))]
        for h in (0.004, 0.003):
            if (3, h) in dc:
                dd = (dc[3, h] - dc[3, 0.006]) - (dc[1, h] - dc[1, 0.006])
                row[f"order3_minus_order1_of_6_to_{h * 1e3:g}mm_paired"] = [float(dd.mean()), _se(dd)]
        refinement.append(row)
    rot3 = json.load(open(f"{results}/sim_clamp9_rotation_diagonal_order3.json"))
    val1 = json.load(open(f"{results}/sim_validation_clamp1.json"))
    rotation = {c: {"order1": val1["grid_rotation_45"][c]["difference_points"],
                    "order3": rot3["grid_rotation_45"][c]["difference_points"]} for c in rot3["grid_rotation_45"]}
    diagonal = [{"width_m": a["width_m"], "weight_hem": a["weight_hem"], "order1": a["error_percent"],
                 "order3": b["error_percent"]} for a, b in zip(val1["diagonal_cantilever"], rot3["diagonal_cantilever"])]
    curves = {f"order{r['order']}": {"summary": r["summary"], "process_cpu_s": r["process_cpu_s"],
                                     "steps_total": sum(d["steps"] for d in r["drapes"]), "load_average": r["load_average"]}
              for r in (json.loads(x) for x in open(f"{results}/sim_clamp9_curve.jsonl"))}
    single_rows = [json.loads(x) for x in open(f"{results}/sim_clamp9_single.jsonl")]
    json.dump({"what": "clamp_order 3 (balanced second-order clamp) against clamp_order 1 (the session-7 default), cell "
                       "shear + angle form; benchmarks/sim_clamp9.py; docs/simulator.md, 'The balanced second-order clamp'",
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "machine": "shared 2-core development box (load averages in the jsonl rows)",
               "cantilever_error_percent": table, "refinement": refinement, "grid_rotation_45_points": rotation,
               "diagonal_cantilever_percent": diagonal, "dc_curve": curves, "single_drapes": single_rows},
              open(out, "w"), indent=1)


if __name__ == "__main__":
    part, out, *rest = sys.argv[1:]
    if part == "strips":
        strips(out, tuple(rest) or ("angle",))
    elif part == "refine":
        refine(out, int(rest[0]), float(rest[1]), float(rest[2]), int(rest[3]) if len(rest) > 3 else 12,
               int(rest[4]) if len(rest) > 4 else 0)
    elif part == "curve":
        curve(out, int(rest[0]))
    elif part == "single":  # [C SEED ...]: other cases than the default's slowest seeds
        pairs = [(float(rest[i]), int(rest[i + 1])) for i in range(0, len(rest), 2)]
        single(out, cases=tuple(pairs)) if pairs else single(out)
    elif part == "summary":
        summary(out)
    else:
        raise SystemExit(f"unknown part {part}")
