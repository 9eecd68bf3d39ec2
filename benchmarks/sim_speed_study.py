"""Where a drape's steps go, and what a looser or different stopping rule costs in DC (issue #3, goal B).

One batch of drapes (bending lengths x seeds, default 6 mm grid) is run to a strict reference tolerance
(window-averaged max node speed below ``--ref-tol`` at two consecutive checks). Every convergence check
records, per drape, the window speed, the instantaneous residual and the kinetic energy; every candidate
stopping rule (window speed below tol at two consecutive checks, for each tol of ``--tols``) is evaluated on
the same trajectory, and the cloth's positions are kept where each rule would have stopped it, where it had
run 3x the default rule's steps, and every ``--snap-every`` steps (DC and node count along the path).
A cloth's trajectory does not depend on where it is stopped or on its batch, so one run gives every rule.

    PYTHONPATH=. python benchmarks/sim_speed_study.py --dt gershgorin --json /tmp/study_g.json
    PYTHONPATH=. python benchmarks/sim_speed_study.py --dt exact --json /tmp/study_e.json

``--dt gershgorin`` uses the earlier default time step (membrane bound 4 k_s + 8 k_d), ``--dt exact`` the
lattice's exact 4 k_s + 4 k_d (sim.builder.stable_dt's default since this study).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from sim import kernels as K
from sim.builder import DT_SAFETY, build_drape_model
from sim.drape import measure, DrapeResult
from sim.mesh import grid_mesh
from sim.params import ClothParams
from sim.solver import solve


def membrane_dt(p: ClothParams, h: float, mass: float, diagonal_factor: float) -> float:
    """DT_SAFETY of 2/omega_max with the springs' bound 4 k_s + diagonal_factor k_d: 8 is the Gershgorin
    bound of the earlier default, 4 the lattice's exact maximum (sim.builder.stable_dt now)."""
    cx, cy, ct = p.stencil_weights()
    lam = (4.0 * p.stretch_stiffness + diagonal_factor * p.shear_stiffness * p.shear_ratio
           + 16.0 * (cx + cy + ct) / h**2)
    return DT_SAFETY * 2.0 * math.sqrt(mass / lam)


def dc_nodes(model, b, pos, p, seed):
    v, f = grid_mesh(model.grid, pos, 0.5 * p.sample_diameter)
    d = DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=True, steps=0, sim_time_s=0.0, speed=0.0,
                    residual=0.0, strain=0.0, failure=None)
    m = measure(d)
    return float(m["dc_percent"]), int(m["nodes"])


def quick_dc_nodes(model, pos, p):
    """Cheap DC and node count for the path snapshots: the shadow rasterised (workbench.bench.sim.quick_dc)
    and the nodes of the projected vertices' outer profile (the same find_nodes as measure_mesh)."""
    from scanner_io.metrics import find_nodes
    from workbench.bench.sim import quick_dc

    v, f = grid_mesh(model.grid, pos, 0.5 * p.sample_diameter)
    r, phi = np.hypot(v[:, 0], v[:, 1]), np.arctan2(v[:, 1], v[:, 0])
    bins = 180  # the largest radius per 2-degree bin, empty bins interpolated periodically
    k = (np.floor(np.mod(phi, 2 * np.pi) / (2 * np.pi) * bins).astype(int)) % bins
    prof = np.full(bins, -np.inf)
    np.maximum.at(prof, k, r)
    good = np.isfinite(prof)
    centres = (np.arange(bins) + 0.5) * 2 * np.pi / bins
    prof = np.interp(centres, centres[good], prof[good], period=2 * np.pi)
    nodes = len(find_nodes(prof))
    return quick_dc(v, f, 0.5 * p.sample_diameter, 0.5 * p.pedestal_diameter, pixel=1e-3), nodes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dt", choices=["gershgorin", "exact"], default="gershgorin")
    ap.add_argument("--c", type=float, nargs="+", default=[0.012, 0.02, 0.03], help="bending lengths (m)")
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-3, 2e-3, 3e-3, 5e-3, 1e-2])
    ap.add_argument("--ref-tol", type=float, default=1e-4)
    ap.add_argument("--max-steps", type=int, default=80000)
    ap.add_argument("--check-every", type=int, default=200)
    ap.add_argument("--snap-every", type=int, default=1000)
    ap.add_argument("--tail-damping", default=None, help="solve(tail_damping=...): 1/s or 'critical'")
    ap.add_argument("--tail-checks", type=int, default=5)
    ap.add_argument("--tail-speed", type=float, default=2e-2)
    ap.add_argument("--json", required=True)
    args = ap.parse_args(argv)

    params, seeds = [], []
    for c in args.c:
        for s in range(args.seeds):
            params.append(ClothParams.from_bending_length(c))
            seeds.append(s)
    model, init = build_drape_model(params, seeds)
    for b, p in enumerate(params):  # explicit either way, so that old runs stay reproducible
        model.prm[b, K.P_DT] = membrane_dt(p, model.grid.h, float(model.prm[b, K.P_MASS]),
                                           8.0 if args.dt == "gershgorin" else 4.0)
    B, ncell = len(params), model.grid.ncell
    tols = sorted(args.tols)
    quiet = np.zeros((B, len(tols)), dtype=int)
    stop_step = np.full((B, len(tols)), -1)
    stop_pos: dict = {}
    triple_target = np.full(B, -1)
    triple_pos: dict = {}
    snaps: dict = {b: [] for b in range(B)}
    series: dict = {b: [] for b in range(B)}
    prev_conv = np.zeros(B, dtype=bool)
    mass = model.prm[:, K.P_MASS].astype(np.float64)

    def callback(pr):
        v = pr.state.v.numpy().reshape(B, ncell, 3).astype(np.float64)
        ke = 0.5 * mass * (v * v).sum(axis=(1, 2))  # J (held/outside nodes have v = 0)
        for b in range(B):
            if prev_conv[b]:
                continue  # frozen at an earlier check
            series[b].append((pr.steps, float(pr.speed[b]), float(pr.residual[b]), float(ke[b])))
            for k, tol in enumerate(tols):
                if stop_step[b, k] >= 0:
                    continue
                quiet[b, k] = quiet[b, k] + 1 if pr.speed[b] < tol else 0
                if quiet[b, k] >= 2:
                    stop_step[b, k] = pr.steps
                    stop_pos[b, k] = pr.positions(b).astype(np.float32)
            if stop_step[b, 0] >= 0 and triple_target[b] < 0:
                triple_target[b] = 3 * stop_step[b, 0]
            if triple_target[b] > 0 and b not in triple_pos and pr.steps >= triple_target[b]:
                triple_pos[b] = (pr.steps, pr.positions(b).astype(np.float32))
            if pr.steps % args.snap_every == 0:
                snaps[b].append((pr.steps, pr.positions(b).astype(np.float32)))
        prev_conv[:] = pr.converged | pr.failed

    t0, c0 = time.perf_counter(), time.process_time()
    res = solve(model, init, max_steps=args.max_steps, check_every=args.check_every, speed_tol=args.ref_tol,
                kernel="fast", callback=callback, tail_damping=(None if args.tail_damping is None else args.tail_damping if args.tail_damping in ("critical", "auto")
                              else float(args.tail_damping)), tail_checks=args.tail_checks,
                tail_speed=args.tail_speed)
    step_wall, step_cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"stepping {step_wall:.0f} s wall, {step_cpu:.0f} s CPU, {int(res.steps.sum())} cloth-steps", flush=True)
    raw = {"final": res.positions.astype(np.float32), "stop_step": stop_step}
    for (b, k), pos in stop_pos.items():
        raw[f"stop_{b}_{k}"] = pos
    for b, (s, pos) in triple_pos.items():
        raw[f"triple_{b}"] = pos
    np.savez_compressed(args.json.replace(".json", "") + ".npz", **raw)
    drapes = []
    for b, (p, seed) in enumerate(zip(params, seeds)):
        ref = dc_nodes(model, b, res.positions[b], p, seed)
        ref_quick = quick_dc_nodes(model, res.positions[b], p)
        rules = {}
        for k, tol in enumerate(tols):
            if stop_step[b, k] >= 0:
                dc, nodes = dc_nodes(model, b, stop_pos[b, k].astype(np.float64), p, seed)
                rules[f"{tol * 1e3:g}mm/s"] = {"steps": int(stop_step[b, k]), "dc": dc, "nodes": nodes}
        triple = None
        if b in triple_pos:
            s, pos = triple_pos[b]
            dc, nodes = dc_nodes(model, b, pos.astype(np.float64), p, seed)
            triple = {"steps": int(s), "dc": dc, "nodes": nodes}
        path = []
        for s, pos in snaps[b]:
            dc, nodes = quick_dc_nodes(model, pos.astype(np.float64), p)
            path.append((int(s), dc, nodes))
        drapes.append({"c": p.bending_length, "seed": seed, "dt": float(model.prm[b, K.P_DT]),
                       "final_damping": float(res.damping[b]),
                       "reference": {"tol": args.ref_tol, "steps": int(res.steps[b]),
                                     "converged": bool(res.converged[b]), "dc": ref[0], "nodes": ref[1],
                                     "quick_dc": ref_quick[0], "quick_nodes": ref_quick[1]},
                       "rules": rules, "triple": triple, "path": path,
                       "series": [list(x) for x in series[b]]})
        print(f"c={p.bending_length * 100:.1f} seed={seed:2d} ref {res.steps[b]:6d} {ref[0]:7.3f} {ref[1]:2d} | "
              + " ".join(f"{k} {r['steps']} {r['dc']:.3f} {r['nodes']}" for k, r in rules.items())
              + (f" | 3x {triple['steps']} {triple['dc']:.3f}" if triple else ""), flush=True)
    out = {"what": "sim speed study: stopping rules on one trajectory per drape", "args": vars(args),
           "stepping_wall_s": step_wall, "stepping_cpu_s": step_cpu, "loadavg": os.getloadavg(),
           "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "drapes": drapes}
    with open(args.json, "w") as fh:
        json.dump(out, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
