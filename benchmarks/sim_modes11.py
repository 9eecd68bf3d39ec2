"""Why finer grids drape more nodes (issue #3's refinement goal; docs/simulator.md, "Node-count selection under
refinement (session 9)"). Default model (cell shear + angle form, balanced clamp), c = 2 cm unless said.

    PYTHONPATH=. python benchmarks/sim_modes11.py trace OUT.jsonl H [VARIANT] SEED [SEED ...]  # from flat, traced
    PYTHONPATH=. python benchmarks/sim_modes11.py relax OUT.jsonl SRC_H SEED DST_H [VARIANT [STEPS [KICK]]]
    PYTHONPATH=. python benchmarks/sim_modes11.py summary OUT.json

``trace``: the default drape (as simulate_drapes / sim.validate.refinement run it: check_every 200, the refinement's
step budget), with the node count and DC measured (scanner_io.measure, the same code as every drape) on the
intermediate mesh every TRACE_EVERY steps; the final positions are kept in CACHE for ``relax``.
``relax``: a converged drape of grid SRC_H (from CACHE, or draped here first) carried onto grid DST_H (the
rest-to-deformed map interpolated in material coordinates; the target's held nodes flat in the clamp) and relaxed
there from rest with the default solver, on past the default stop to STEPS (default 30000 at 6 mm, scaled by 6 mm / h)
with a 10x tighter speed tolerance, so that a slow mode change after the default stop shows up. The default solver's
path is a prefix of this run (the tolerance only decides when a cloth freezes), and the step where the default test
(2 mm/s at two consecutive checks) would have stopped is recorded with the DC and nodes there. VARIANT changes the
target model (``default``, ``chord``: bend_form chord; ``soft``: membrane (stretch and shear) / 4; ``stiff``: x 4; ``shear10``: shear
stiffness / 3 (stretch kept); ``springs``: the diagonal-spring membrane; ``clamp1``: clamp order 1;
``damp40``:
damping 40 1/s instead of 12, an overdamped drop).

Every part appends JSON lines with the process CPU time, the wall time and the load average.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

import numpy as np

from sim.params import ClothParams

RESULTS = "benchmarks/results"
CACHE = os.environ.get("MODES11_CACHE", "/tmp/modes11")
C_DEFAULT = 0.02
TRACE_EVERY = 400  # steps between measured snapshots (at 6 mm; scaled by 6 mm / h so snapshots are the same sim time)
VARIANTS = {"default": {}, "chord": {"bend_form": "chord"},
            "soft": {"stretch_stiffness": 15.0, "shear_stiffness": 7.5},
            "stiff": {"stretch_stiffness": 240.0, "shear_stiffness": 120.0},
            "shear10": {"shear_ratio": 1.0 / 3.0},  # shear 10 N/m: the membrane term that locks on coarse grids
            "springs": {"shear_model": "springs"},  # the diagonal-spring membrane (the default until session 7)
            "clamp1": {"clamp_order": 1},  # the sub-cell clamp hinge (the default until session 8)
            "damp40": {"damping": 40.0}}  # an overdamped drop: no overshoot and rebound


def _append(path: str, row: dict) -> None:
    row = {**row, "load_average": list(os.getloadavg()), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    with open(path, "a") as fh:
        fh.write(json.dumps(row) + "\n")
    short = {k: v for k, v in row.items() if k != "trace"}
    print(json.dumps(short), flush=True)


def _measure(grid, positions: np.ndarray, p: ClothParams) -> tuple[float | None, int | None]:
    """DC (%) and node count of one cloth's current positions, through the drape measurement code."""
    from scanner_io.measure import measure_mesh
    from sim.drape import sample_meta
    from sim.mesh import to_trimesh

    try:
        m = measure_mesh(to_trimesh(grid, positions, 0.5 * p.sample_diameter), sample_meta(p), check=False)
        return float(m["dc_percent"]), int(m["nodes"])
    except Exception:  # an early, nearly flat mesh may have no levels: say so in the trace, go on
        return None, None


class Tracer:
    """solve()'s callback: every ``every`` steps, per cloth: window speed, DC and node count of the current mesh;
    and where the default convergence test (DEFAULT_SPEED_TOL at two consecutive checks) would have stopped."""

    def __init__(self, every: int, default_tol: float):
        self.every, self.tol = every, default_tol
        self.rows: dict[int, list] = {}
        self.quiet: dict[int, int] = {}
        self.default_stop: dict[int, dict] = {}

    def __call__(self, prog):
        for b in range(prog.model.n_cloths):
            if prog.converged[b] or prog.failed[b]:
                continue
            speed = float(prog.speed[b])
            self.quiet[b] = self.quiet.get(b, 0) + 1 if speed < self.tol else 0
            stop_here = self.quiet[b] >= 2 and b not in self.default_stop
            if prog.steps % self.every == 0 or stop_here:
                pos = prog.positions(b)
                dc, nodes = _measure(prog.model.grid, pos, prog.model.params[b])
                row = [prog.steps, speed, dc, nodes, float(pos[prog.model.grid.active, 2].min())]
                if prog.steps % self.every == 0:
                    self.rows.setdefault(b, []).append(row)
                if stop_here:
                    self.default_stop[b] = {"steps": prog.steps, "dc": dc, "nodes": nodes}
        return True


def _cache_path(h: float, seed: int, c: float = C_DEFAULT) -> str:
    return f"{CACHE}/drape_c{c * 1e3:g}mm_h{h * 1e3:g}mm_seed{seed}.npz"


def _budget(h: float) -> int:
    from sim.drape import DEFAULT_MAX_STEPS
    from sim.builder import DEFAULT_SPACING

    return int(round(DEFAULT_MAX_STEPS * DEFAULT_SPACING / h))  # sim.validate.refinement's budget


def trace(out: str, h: float, seeds: list[int], c: float = C_DEFAULT, variant: str = "default") -> None:
    """Default drapes from flat at spacing ``h``, traced (question 2); final positions cached for relax.
    ``variant``: a model change of VARIANTS, or ``halfdt`` (the default model at half its automatic time step, twice
    the step budget): the integrator's share in the selection."""
    from sim.builder import build_drape_model
    from sim.drape import DEFAULT_SPEED_TOL
    from sim.solver import solve

    kw = {} if variant == "halfdt" else VARIANTS[variant]
    params = [ClothParams.from_bending_length(c, **kw) for _ in seeds]
    model, init = build_drape_model(params, seeds, spacing=h)
    scale = 1
    if variant == "halfdt":
        scale = 2
        model, init = build_drape_model(params, seeds, spacing=h, dt=0.5 * float(model.dt()[0]))
    every = scale * int(round(TRACE_EVERY * 0.006 / h / 200)) * 200
    tr = Tracer(every, DEFAULT_SPEED_TOL)
    t0, w0 = time.process_time(), time.perf_counter()
    res = solve(model, init, max_steps=scale * _budget(h), check_every=200, speed_tol=DEFAULT_SPEED_TOL, callback=tr)
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    os.makedirs(CACHE, exist_ok=True)
    for b, seed in enumerate(seeds):
        if variant == "default":
            np.savez(_cache_path(h, seed, c), positions=res.positions[b], h=h, seed=seed, c=c)
        dc, nodes = _measure(model.grid, res.positions[b], params[b])
        _append(out, {"part": "trace", "variant": variant, "params": kw, "c": c, "h": h, "seed": seed,
                      "steps": int(res.steps[b]), "converged": bool(res.converged[b]), "dc": dc, "nodes": nodes,
                      "dt_s": float(model.dt()[b]),
                      "trace_columns": ["steps", "window_speed_m_s", "dc_percent", "nodes", "z_min_m"],
                      "trace": tr.rows.get(b, []), "batch_seeds": seeds,
                      "batch_process_cpu_s": cpu, "batch_wall_s": wall})


def transfer(src_grid, src_rest: np.ndarray, src_pos: np.ndarray, dst_grid, dst_rest: np.ndarray,
             dst_held: np.ndarray) -> np.ndarray:
    """The source drape's rest-to-deformed map carried onto another grid of the same disc: the displacement
    d(u, v) = x - X interpolated (cubic on the source's regular grid; outside the sample filled from the nearest
    sample node, so that the target's rim nodes, which may lie beyond the source's outermost ring, extrapolate
    flat) at the target's material points. Where the target's nodes coincide with source nodes (6 mm nodes are
    every other 3 mm node) this is injection (to < 1 um: the cubic spline is a global fit); on a finer target the outer
    ring (within ~2 coarse cells of the rim) is only roughly extrapolated (mm), which the relax then removes. The
    target's held nodes are put back flat in the clamp."""
    from scipy.interpolate import RegularGridInterpolator
    from scipy.ndimage import distance_transform_edt

    ny, nx = src_grid.ny, src_grid.nx
    disp = (src_pos - src_rest).reshape(ny, nx, 3)
    act = src_grid.active.reshape(ny, nx)
    _, (jj, ii) = distance_transform_edt(~act, return_indices=True)
    disp = disp[jj, ii]  # nearest sample node's displacement everywhere outside the sample
    u = (np.arange(nx) - src_grid.icx) * src_grid.h
    v = (np.arange(ny) - src_grid.icy) * src_grid.h
    interp = RegularGridInterpolator((v, u), disp, method="cubic", bounds_error=False, fill_value=None)
    uv = dst_grid.material_coords()
    d = interp(np.stack([uv[:, 1], uv[:, 0]], axis=1))
    d[dst_held] = 0.0
    d[~dst_grid.active] = 0.0
    return dst_rest + d


def source_drape(h: float, seed: int, c: float = C_DEFAULT, out: str | None = None) -> np.ndarray:
    path = _cache_path(h, seed, c)
    if not os.path.exists(path):
        trace(out or f"{RESULTS}/sim_modes11_trace.jsonl", h, [seed], c)
    return np.load(path)["positions"]


def relax(out: str, src_h: float, seed: int, dst_h: float, variant: str = "default", steps: int | None = None,
          kick: float = 0.0, c: float = C_DEFAULT) -> None:
    """Question 1 (and 3 with a variant): does grid dst_h hold the node count of a converged src_h drape?
    ``steps`` given: run exactly that many steps (no early stop), to see a slow escape from an unstable rest shape.
    ``kick`` (m): displace the carried shape horizontally along the radius by the seed's symmetry-breaking field
    (builder.perturbation: harmonics 2-12, peak ``kick`` at the free edge), to test that the rest shape is stable to
    a disturbance of a few mm that changes the fold pattern."""
    from sim.builder import build_drape_model
    from sim.drape import DEFAULT_SPEED_TOL
    from sim.solver import solve

    if variant not in VARIANTS:
        raise SystemExit(f"error: variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    src_pos = source_drape(src_h, seed, c)
    p_src = ClothParams.from_bending_length(c)
    src_model, _ = build_drape_model([p_src], [seed], spacing=src_h)
    src_dc, src_nodes = _measure(src_model.grid, src_pos, p_src)
    p = ClothParams.from_bending_length(c, **VARIANTS[variant])
    model, _ = build_drape_model([p], [seed], spacing=dst_h)
    held = model.clamp[:, 2] > 0.5
    init = transfer(src_model.grid, src_model.rest[0], src_pos, model.grid, model.rest[0], held)
    if kick > 0:  # horizontal and radial: normal to the hanging skirt, so it moves the folds (a z kick barely does)
        from sim.builder import perturbation

        field = np.where(held, 0.0, perturbation(model.rest[0], dataclasses.replace(p, perturbation=kick), seed))
        xy = init[:, :2]
        init[:, :2] += field[:, None] * xy / np.maximum(np.linalg.norm(xy, axis=1, keepdims=True), 1e-9)
    start_dc, start_nodes = _measure(model.grid, init, p)
    tol = 0.1 * DEFAULT_SPEED_TOL if steps is None else 0.0  # 0: never quiet, run all the steps
    steps = steps or int(round(30000 * 0.006 / dst_h))
    every = int(round(TRACE_EVERY * 0.006 / dst_h / 200)) * 200
    tr = Tracer(every, DEFAULT_SPEED_TOL)
    t0, w0 = time.process_time(), time.perf_counter()
    res = solve(model, init.reshape(-1, 3), max_steps=steps, check_every=200, speed_tol=tol,
                callback=tr)
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    dc, nodes = _measure(model.grid, res.positions[0], p)
    _append(out, {"part": "relax", "c": c, "variant": variant, "params": VARIANTS[variant], "src_h": src_h,
                  "dst_h": dst_h, "kick_m": kick, "kick_dir": "radial", "speed_tol": tol, "seed": seed, "src_dc": src_dc, "src_nodes": src_nodes, "start_dc": start_dc,
                  "start_nodes": start_nodes, "default_stop": tr.default_stop.get(0), "steps": int(res.steps[0]),
                  "converged_tight": bool(res.converged[0]), "final_speed_m_s": float(res.speed[0]),
                  "dc": dc, "nodes": nodes, "dt_s": float(model.dt()[0]),
                  "trace_columns": ["steps", "window_speed_m_s", "dc_percent", "nodes", "z_min_m"],
                  "trace": tr.rows.get(0, []), "process_cpu_s": cpu, "wall_s": wall})


def _count_at(row: dict, t: float) -> int | None:
    """The traced node count at simulated time ``t`` (s): the snapshot nearest to it."""
    tr = [x for x in row.get("trace", []) if x[3] is not None]
    if not tr:
        return None
    k = int(np.argmin([abs(x[0] * row["dt_s"] - t) for x in tr]))
    return tr[k][3]


def summary(out: str) -> None:
    """The docs' tables: per (variant, grid) the final node counts and DC of the traced drapes and their node counts
    at fixed simulated times; the relax runs with their start, default-stop and final node counts."""
    traces = [json.loads(x) for x in open(f"{RESULTS}/sim_modes11_trace.jsonl")]
    relaxes = [json.loads(x) for x in open(f"{RESULTS}/sim_modes11_relax.jsonl")]
    times = (0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.2, 2.0)
    groups = {}
    for r in traces:
        groups.setdefault((r.get("variant", "default"), r["h"]), {})[r["seed"]] = r
    trace_table = []
    for (variant, h), by_seed in sorted(groups.items()):
        seeds = sorted(by_seed)
        nodes = [by_seed[s]["nodes"] for s in seeds]
        dcs = [by_seed[s]["dc"] for s in seeds]
        trace_table.append({
            "variant": variant, "h": h, "seeds": seeds, "nodes": nodes, "dc": dcs, "dc_mean": float(np.mean(dcs)),
            "nodes_counts": {str(n): nodes.count(n) for n in sorted(set(nodes))},
            "steps": [by_seed[s]["steps"] for s in seeds], "converged": [by_seed[s]["converged"] for s in seeds],
            "nodes_at_sim_time_s": {str(t): [_count_at(by_seed[s], t) for s in seeds] for t in times}})
    relax_table = [{k: r.get(k) for k in ("variant", "params", "seed", "src_h", "dst_h", "kick_m", "kick_dir",
                                          "src_nodes", "src_dc", "start_nodes", "default_stop", "nodes", "dc",
                                          "steps", "converged_tight", "final_speed_m_s", "process_cpu_s")}
                   for r in relaxes]
    json.dump({"what": "node-count selection under refinement (issue #3), c = 2 cm; benchmarks/sim_modes11.py; "
                       "docs/simulator.md, 'Node-count selection under refinement (session 9)'",
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "machine": "shared 2-core development box (load averages in the jsonl rows)",
               "trace": trace_table, "relax": relax_table}, open(out, "w"), indent=1)


if __name__ == "__main__":
    part, out, *rest = sys.argv[1:]
    if part == "trace":  # trace OUT H [VARIANT] SEED ...
        named = rest[1] in VARIANTS or rest[1] == "halfdt"
        trace(out, float(rest[0]), [int(s) for s in rest[2 if named else 1:]],
              variant=rest[1] if named else "default")
    elif part == "relax":
        relax(out, float(rest[0]), int(rest[1]), float(rest[2]), rest[3] if len(rest) > 3 else "default",
              (int(rest[4]) or None) if len(rest) > 4 else None, float(rest[5]) if len(rest) > 5 else 0.0)
    elif part == "summary":
        summary(out)
    else:
        raise SystemExit(f"error: unknown part {part!r}")
