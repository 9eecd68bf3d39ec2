"""Does the test's release protocol set the node count? A lowered support plate under the overhang (docs/simulator.md,
"A lowered support plate: does the release set the node count? (session 13)"; docs/status.md issues 3 and 4).

    PYTHONPATH=. python benchmarks/sim_support15.py drape OUT.jsonl CASE H VS SEED [SEED ...]  # one JSON line a drape
    PYTHONPATH=. python benchmarks/sim_support15.py check OUT.jsonl CHECK CASE H VS SEED [SEED ...]  # other interval
    PYTHONPATH=. python benchmarks/sim_support15.py symmetry OUT.jsonl CASE H VS SEED [SEED ...]  # 4-fold symmetric?
    PYTHONPATH=. python benchmarks/sim_support15.py summary OUT.jsonl [OUT.json]               # the docs' tables

CASE: "fabric3" (fabric 3's fit, benchmarks/results/fit_cpu_clamp3.json: isotropic, c = 6.648 mm, the default
density, fitted on the 4 mm grid) or a bending length in metres ("0.02": the default model at that c), either
with "@Dmm" for a sample placed D mm off centre in a seed's direction (case_params). H: grid
spacing (m). VS: ClothParams.support_speed (m/s; 0 = today's drop from flat). Each drape is its own solve (one
cloth, one thread), from flat with the seed's perturbation, check every 200 steps, the default speed tolerance,
and a step budget of sim.drape's 40000 x (6 mm / H) plus the plate's travel (R_s - R_p) / VS in steps. Per drape:
DC, nodes, steps, converged, simulated time, the time of the last check at which the plate held the cloth
(SolveResult.support_release_s: the plate itself moves every step, support_advance_kernel, but whether it
holds the cloth, which bars convergence, is looked at every check; ``check`` reruns drapes at another check interval
to show that this does not matter), the lowest overhang node's height at the end, and the process CPU of the solve.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from study_log import append_row, histogram, standard_error

FABRIC3_C = 0.006647548522947655  # m: fit_cpu_clamp3.json / fit_cpu_threads10.json, fabric_03, isotropic


def case_params(case: str, vs: float, seed: int = 0):
    """The ClothParams of CASE with support speed ``vs``. CASE "NAME@Dmm": the sample also placed D mm off the
    pedestal axis, in a direction drawn from the seed (a persistent imperfection, which the plate cannot flatten
    as it does the seeded 2 mm perturbation of the flat sample)."""
    from sim.params import ClothParams

    name, _, off = case.partition("@")
    c = FABRIC3_C if name == "fabric3" else float(name)
    kw = {}
    if off:
        d = float(off.removesuffix("mm")) * 1e-3
        phi = 2.0 * np.pi * np.random.default_rng(1000 + seed).uniform()
        kw = {"offset_x": float(d * np.cos(phi)), "offset_y": float(d * np.sin(phi))}
    return ClothParams.from_bending_length(c, support_speed=vs, **kw)


def step_budget(p, h: float, dt: float) -> int:
    """sim.drape's default budget scaled to the grid, plus the plate's travel to below the hem's reach."""
    from sim.builder import DEFAULT_SPACING
    from sim.drape import DEFAULT_MAX_STEPS

    travel = 0.5 * (p.sample_diameter - p.pedestal_diameter) / p.support_speed if p.support_speed > 0 else 0.0
    return int(round(DEFAULT_MAX_STEPS * DEFAULT_SPACING / h + travel / dt))


def drape(out: str, case: str, h: float, vs: float, seed: int, check_every: int = 200) -> dict:
    """One drape of the design, appended to ``out`` as one JSON line."""
    from sim.builder import build_drape_model
    from sim.drape import DEFAULT_SPEED_TOL, DrapeResult, measure
    from sim.mesh import grid_mesh
    from sim.solver import solve

    p = case_params(case, vs, seed)
    model, init = build_drape_model([p], [seed], spacing=h)
    dt = float(model.dt()[0])
    budget = step_budget(p, h, dt)
    t0, w0 = time.process_time(), time.perf_counter()
    res = solve(model, init, max_steps=budget, check_every=check_every, speed_tol=DEFAULT_SPEED_TOL,
                raise_on_failure=False)
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    v, f = grid_mesh(model.grid, res.positions[0], 0.5 * p.sample_diameter)
    d = DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=bool(res.converged[0]),
                    steps=int(res.steps[0]), sim_time_s=float(res.sim_time[0]), speed=float(res.speed[0]),
                    residual=float(res.residual[0]), strain=float(res.strain[0]), failure=res.failure[0])
    moving = model.moving_nodes()[0]
    x = res.positions[0][moving]
    outer = np.hypot(x[:, 0], x[:, 1]) > 0.5 * p.pedestal_diameter
    release = None if res.support_release_s is None else float(res.support_release_s[0])
    row = {"case": case, "c": p.bending_length, "h": h, "support_speed": vs, "seed": seed, "dt_s": dt,
           "check_every": check_every, "max_steps": budget, "steps": d.steps, "converged": d.converged, "failure": d.failure,
           "sim_time_s": d.sim_time_s, "support_release_s": release, "offset_m": [p.offset_x, p.offset_y], "lowest_overhang_z": float(x[outer, 2].min())}
    if d.failure is None:
        d.metrics = measure(d)
        row.update(dc=d.dc_percent, nodes=d.nodes)
    row.update(process_cpu_s=cpu, wall_s=wall, threads=1)
    append_row(out, row)
    return row


def quarter_turn_asymmetry(grid, x: np.ndarray) -> float:
    """How far a cloth's positions ``x`` (ncell, 3) are from 4-fold symmetric about the grid's centre: the largest
    distance (m) over the sample's nodes between a node's position and its quarter-turn partner's position turned back,
    the smaller of the two turning senses (a mirror-free D4 check; the square grid is symmetric under both)."""
    assert grid.nx == grid.ny and abs(grid.icx - (grid.nx - 1) / 2) < 1e-9 and abs(grid.icy - grid.icx) < 1e-9
    X = x.reshape(grid.ny, grid.nx, 3)
    R = np.rot90(X, k=1, axes=(0, 1))
    act = grid.active.reshape(grid.ny, grid.nx)
    best = np.inf
    for sign in (1.0, -1.0):
        turned = np.stack([-sign * R[..., 1], sign * R[..., 0], R[..., 2]], axis=-1)
        best = min(best, float(np.linalg.norm(X - turned, axis=-1)[act].max()))
    return best


def symmetry(out: str, case: str, h: float, vs: float, seed: int) -> dict:
    """The final drape's quarter-turn asymmetry (and the initial state's), one JSON line: does a slow plate leave
    only the lattice's 4-fold symmetry to choose the count?"""
    from sim.builder import build_drape_model
    from sim.solver import solve

    p = case_params(case, vs, seed)
    model, init = build_drape_model([p], [seed], spacing=h)
    dt = float(model.dt()[0])
    res = solve(model, init, max_steps=step_budget(p, h, dt), check_every=200, raise_on_failure=False)
    row = {"part": "symmetry", "case": case, "h": h, "support_speed": vs, "seed": seed,
           "converged": bool(res.converged[0]), "steps": int(res.steps[0]),
           "initial_asymmetry_m": quarter_turn_asymmetry(model.grid, init),
           "final_asymmetry_m": quarter_turn_asymmetry(model.grid, res.positions[0])}
    append_row(out, row)
    return row


def table(rows: list[dict]) -> dict:
    """Per (case, h, support speed): per-seed nodes and DC, their means, histograms and mean CPU; and per (case,
    support speed) with both 6 and 3 mm rows: the paired 6 -> 3 mm change of DC and nodes over the common seeds."""
    cells: dict = {}
    for r in rows:
        if r.get("part") == "symmetry":  # subcommand symmetry, listed apart
            continue
        if r.get("check_every", 200) != 200:  # the check-interval control (subcommand check), reported apart
            continue
        cells.setdefault((r["case"], round(r["h"], 6), r["support_speed"]), {})[r["seed"]] = r  # last row wins
    out = {"cells": [], "refinement": [], "check_interval": [],
           "symmetry": [{k: r[k] for k in ("case", "h", "support_speed", "seed", "initial_asymmetry_m",
                                           "final_asymmetry_m")} for r in rows if r.get("part") == "symmetry"]}
    for r in rows:  # the check-interval control against the same drape at the default 200 steps
        if r.get("part") == "symmetry":
            continue
        base = cells.get((r["case"], round(r["h"], 6), r["support_speed"]), {}).get(r["seed"])
        if r.get("check_every", 200) != 200 and base is not None:
            out["check_interval"].append({"case": r["case"], "h": r["h"], "support_speed": r["support_speed"],
                                          "seed": r["seed"], "check_every": [200, r["check_every"]],
                                          "nodes": [base["nodes"], r["nodes"]],
                                          "dc": [round(base["dc"], 3), round(r["dc"], 3)]})
    for (case, h, vs), by in sorted(cells.items()):
        seeds = sorted(by)
        ok = [by[s] for s in seeds if by[s].get("nodes") is not None]
        out["cells"].append({
            "case": case, "h": h, "support_speed": vs, "seeds": seeds, "nodes": [r["nodes"] for r in ok],
            "dc": [round(r["dc"], 3) for r in ok], "nodes_mean": float(np.mean([r["nodes"] for r in ok])),
            "nodes_hist": histogram(r["nodes"] for r in ok), "dc_mean": float(np.mean([r["dc"] for r in ok])),
            "dc_se": standard_error([r["dc"] for r in ok]), "all_converged": all(r["converged"] for r in ok),
            "cpu_s_mean": float(np.mean([r["process_cpu_s"] for r in ok])),
            "sim_time_s_mean": float(np.mean([r["sim_time_s"] for r in ok])),
            "release_s_mean": (float(np.mean([r["support_release_s"] for r in ok])) if vs > 0 else None)})
    for (case, h, vs), by in sorted(cells.items()):
        if h != 0.006 or (case, 0.003, vs) not in cells:
            continue
        fine = cells[(case, 0.003, vs)]
        common = [s for s in sorted(by) if s in fine and by[s].get("dc") is not None and fine[s].get("dc") is not None]
        ddc = [fine[s]["dc"] - by[s]["dc"] for s in common]
        dn = [fine[s]["nodes"] - by[s]["nodes"] for s in common]
        out["refinement"].append({"case": case, "support_speed": vs, "seeds": common,
                                  "dc_change_6_to_3mm": float(np.mean(ddc)), "dc_change_se": standard_error(ddc),
                                  "nodes_change_6_to_3mm": float(np.mean(dn)), "nodes_change_se": standard_error(dn)})
    return out


def summary(path: str, out: str | None = None) -> None:
    rows = [json.loads(line) for line in open(path) if line.strip()]
    tab = table(rows)
    for c in tab["cells"]:
        print(f"{c['case']:>8} h={c['h'] * 1e3:.0f}mm vs={c['support_speed']:<5g} n={len(c['nodes']):2d} "
              f"nodes {c['nodes_mean']:.2f} {c['nodes_hist']} DC {c['dc_mean']:.2f} +- {c['dc_se']:.2f} "
              f"cpu {c['cpu_s_mean']:.1f}s conv {c['all_converged']} release {c['release_s_mean']}")
    for r in tab["symmetry"]:
        print(f"quarter-turn asymmetry {r['case']} h={r['h']} vs={r['support_speed']} seed {r['seed']}: "
              f"initial {r['initial_asymmetry_m'] * 1e3:.3f} mm, final {r['final_asymmetry_m'] * 1e3:.3f} mm")
    for r in tab["check_interval"]:
        print(f"check interval {r['check_every']}: {r['case']} vs={r['support_speed']} seed {r['seed']}: "
              f"nodes {r['nodes']} DC {r['dc']}")
    for r in tab["refinement"]:
        print(f"{r['case']:>8} vs={r['support_speed']:<5g} 6->3 mm over {len(r['seeds'])} seeds: "
              f"DC {r['dc_change_6_to_3mm']:+.2f} +- {r['dc_change_se']:.2f}, "
              f"nodes {r['nodes_change_6_to_3mm']:+.2f} +- {r['nodes_change_se']:.2f}")
    if out:
        with open(out, "w") as fh:
            json.dump(tab, fh, indent=1)


def main(argv: list[str]) -> int:
    if len(argv) >= 6 and argv[0] == "drape":
        for s in argv[5:]:
            drape(argv[1], argv[2], float(argv[3]), float(argv[4]), int(s))
        return 0
    if len(argv) >= 7 and argv[0] == "check":
        for s in argv[6:]:
            drape(argv[1], argv[3], float(argv[4]), float(argv[5]), int(s), check_every=int(argv[2]))
        return 0
    if len(argv) >= 6 and argv[0] == "symmetry":
        for s in argv[5:]:
            symmetry(argv[1], argv[2], float(argv[3]), float(argv[4]), int(s))
        return 0
    if len(argv) in (2, 3) and argv[0] == "summary":
        summary(argv[1], argv[2] if len(argv) == 3 else None)
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
