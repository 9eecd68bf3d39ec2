"""Is the c = 2 cm refinement shift membrane locking at fold scale? (docs/simulator.md, "Is the c = 2 cm shift
membrane locking? (session 13)"; docs/status.md issue 3.)

    PYTHONPATH=. python benchmarks/sim_lock15.py drape OUT.jsonl SCALE H SEED [SEED ...]  # one JSON line per drape
    PYTHONPATH=. python benchmarks/sim_lock15.py rings OUT.jsonl SCALE H SEED [SEED ...]  # fold counts per ring
    PYTHONPATH=. python benchmarks/sim_lock15.py carry OUT.jsonl SCALE SEED [SEED ...]     # 3 mm drape relaxed on 6 mm
    PYTHONPATH=. python benchmarks/sim_lock15.py summary OUT.jsonl [OUT.json]              # the docs' table
    PYTHONPATH=. python benchmarks/sim_lock15.py rings_summary RINGS.jsonl [OUT.json]      # fold counts per ring

Design (fixed before any drape of this study was run). c = 2 cm, seeds 0-11, grids 6 and 3 mm, the default model
(cell shear + angle form + clamp order 3) with the in-plane stiffness scaled: stretch_stiffness and shear_stiffness
both x SCALE, SCALE = 0.25, 1, 4 (60 / 30 N/m at x 1; their ratio kept; everything else default). Each drape is
its own solve (one cloth, one thread), from flat with the seed's perturbation, check every 200 steps, the default
speed tolerance, and the step budget of sim.validate.refinement (40000 x 6 mm / h) times max(1, dt_default / dt):
a stiffer membrane has a smaller stable time step, so it gets at least the default simulated-time budget (a
converged drape stops at the convergence test, so the budget only matters for one that would be cut). Per drape:
DC, nodes, steps, converged, the process CPU seconds of the solve, and for the mechanism the node count and DC at
0.1 / 0.2 / 0.3 / 0.4 / 0.6 / 0.8 s of the drop (at the convergence check nearest each time: within half a check
interval, 200 steps, i.e. +-0.025 s at 6 mm and +-0.011 s at 3 mm), and the
largest / 99th-percentile cell shear angle and axial edge strain over the moving cells of the final drape.

Decision rule (fixed before the results). D_k = the paired mean over seeds 0-11 of DC(3 mm) - DC(6 mm) at stiffness
x k, SE_k = sd / sqrt(12) of the paired differences. Membrane locking at fold scale predicts D_4 > D_1 > D_0.25
(a stiffer membrane locks more on the coarse grid). Verdict:
  * "locking drives the shift" if D_4 - D_0.25 > 2 sqrt(SE_4^2 + SE_0.25^2) and D_0.25 < D_1 < D_4;
  * "not locking" if |D_4 - D_0.25| < 2 sqrt(SE_4^2 + SE_0.25^2) and D_0.25 stays above 0.5 points (the shift
    survives a 4x softer membrane) -- or if D_4 - D_0.25 is significantly negative;
  * otherwise inconclusive (say which way it leans).
The mean node-count change 6 -> 3 mm per stiffness is reported beside D_k, because the stiffness moves the mode
landscape itself (session 9: all 8 nodes at x 0.25, 8-9 at x 4 on 6 mm), so a change of D_k with k can also come
from a different set of modes; the node shift is the quantity the refinement issue is about.

``rings`` (added after the main run, for the brief's other lead, the fold roots at the clamp circle): the same drape
traced every ~0.05 s of the drop (RING_TIMES), counting the folds on material rings just outside the clamp
(9.5 / 10.5 cm, the clamp at 9 cm), half way (12 cm) and near the hem (14 cm: the bilinear stencil stays inside the
15 cm disc) with :func:`ring_folds`, beside the
measured node count: whether the coarse grid loses folds at their roots first, or at the hem.

``carry`` (added after the main run): session 9's static-or-dynamic test (benchmarks/sim_modes11.py relax) at another
membrane stiffness: the 3 mm drape of SEED at stiffness x SCALE carried onto 6 mm (sim_modes11.transfer) and relaxed
there with the same stiffness, on past the default stop to a 10x tighter tolerance (30000 steps): does the coarse
grid hold the fine grid's node count (the mode exists on both grids, the selection is dynamic) or not (static)?

The x 1 rows are rerun here (not taken from sim_clamp9_refinement.jsonl): same model, same per-drape protocol as the
other stiffnesses; they are compared seed for seed with session 8's rows (a reproduction check).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from sim.params import ClothParams
from study_log import append_row, histogram, standard_error

C = 0.02  # m, the bending length where the refinement goal fails
STRETCH, SHEAR = 60.0, 30.0  # N/m, ClothParams' defaults (x 1)
SNAPSHOT_TIMES = (0.1, 0.2, 0.3, 0.4, 0.6, 0.8)  # s of the drop (docs/simulator.md, session 9's table 2)


def lock_params(scale: float) -> ClothParams:
    """The default drape at c = 2 cm with stretch and shear stiffness both x ``scale``."""
    return ClothParams.from_bending_length(C, stretch_stiffness=STRETCH * scale, shear_stiffness=SHEAR * scale)


def step_budget(p: ClothParams, h: float) -> int:
    """sim.validate.refinement's budget at spacing ``h``, stretched by dt_default / dt where the membrane is stiffer
    (never shortened): at least the default model's simulated time."""
    from sim.builder import DEFAULT_SPACING, stable_dt
    from sim.drape import DEFAULT_MAX_STEPS

    ratio = stable_dt(ClothParams.from_bending_length(C), h) / stable_dt(p, h)
    return int(round(DEFAULT_MAX_STEPS * DEFAULT_SPACING / h * max(1.0, ratio)))


def axial_strain(grid, positions: np.ndarray, moving: np.ndarray) -> tuple[float, float, float]:
    """Largest stretch, largest compression and 99th-percentile |strain| of the grid's axial edges (rest length h)
    that have a moving end. The clamp holds the rest flat, so only the moving edges can lock."""
    nx, ny, h = grid.nx, grid.ny, grid.h
    x = np.asarray(positions, dtype=np.float64).reshape(ny, nx, 3)
    a, m = grid.active.reshape(ny, nx), moving.reshape(ny, nx)
    strains = []
    for d0, d1, sa, sb in (
            (x[:, 1:], x[:, :-1], (slice(None), slice(1, None)), (slice(None), slice(None, -1))),
            (x[1:, :], x[:-1, :], (slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        keep = a[sa] & a[sb] & (m[sa] | m[sb])
        strains.append(np.linalg.norm(d0 - d1, axis=-1)[keep] / h - 1.0)
    s = np.concatenate(strains)
    return float(s.max()), float(s.min()), float(np.percentile(np.abs(s), 99))


def _measure_positions(grid, positions: np.ndarray, p: ClothParams) -> tuple[float | None, int | None]:
    """DC (%) and nodes of one cloth's current positions through the drape's measurement code (None, None where an
    early, nearly flat mesh cannot be measured)."""
    from scanner_io.measure import measure_mesh
    from sim.drape import sample_meta
    from sim.mesh import to_trimesh

    try:
        m = measure_mesh(to_trimesh(grid, positions, 0.5 * p.sample_diameter), sample_meta(p), check=False)
        return float(m["dc_percent"]), int(m["nodes"])
    except Exception:
        return None, None


RING_RADII = (0.095, 0.105, 0.12, 0.14)  # m, material radius: 5 / 15 mm outside the clamp, mid overhang, near the hem
RING_TIMES = tuple(round(0.05 * k, 2) for k in range(1, 17)) + (1.0, 1.2)  # s of the drop


def ring_folds(grid, positions: np.ndarray, radius: float, samples: int = 720, max_harmonic: int = 24,
               hysteresis: float = 0.1) -> dict:
    """Folds on the material ring of ``radius``: the height z(theta) of the deformed ring (bilinear in the grid's
    material coordinates), its harmonics 1-``max_harmonic`` kept (the grid cannot carry shorter waves at 6 mm, and
    this drops the interpolation's cell-scale ripple), and the number of its ridges: cycles from below -eps to
    above +eps of the mean, eps = ``hysteresis`` x the peak-to-peak height (a Schmitt trigger: a small wiggle on
    a ridge, such as the grid's own pattern where the ring passes the clamp's staircase, is not a fold). Also the
    strongest harmonic and the peak-to-peak height (m)."""
    x = np.asarray(positions, dtype=np.float64).reshape(grid.ny, grid.nx, 3)
    theta = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    fi = radius * np.cos(theta) / grid.h + grid.icx
    fj = radius * np.sin(theta) / grid.h + grid.icy
    i0, j0 = np.floor(fi).astype(int), np.floor(fj).astype(int)
    a, b = fi - i0, fj - j0
    z = ((1 - a) * (1 - b) * x[j0, i0, 2] + a * (1 - b) * x[j0, i0 + 1, 2] + (1 - a) * b * x[j0 + 1, i0, 2]
         + a * b * x[j0 + 1, i0 + 1, 2])
    spec = np.fft.rfft(z - z.mean())
    spec[max_harmonic + 1:] = 0.0
    zs = np.fft.irfft(spec, samples)
    eps = hysteresis * (zs.max() - zs.min())
    state = np.where(zs > eps, 1, np.where(zs < -eps, -1, 0))
    state = state[state != 0]  # the ring's sequence of highs and lows; a ridge is a low followed by a high
    ridges = int(np.sum((state == 1) & (np.roll(state, 1) == -1))) if len(state) else 0
    return {"folds": ridges, "strongest_harmonic": int(np.argmax(np.abs(spec[1:])) + 1),
            "peak_to_peak_m": float(zs.max() - zs.min())}


class TimedCallback:
    """solve()'s callback that records the one cloth at the check nearest each of ``times`` (the first check past
    the time less half a check interval; checks every ``check_every`` steps); subclasses say what :meth:`record`
    keeps."""

    def __init__(self, p: ClothParams, dt: float, times, check_every: int = 200):
        self.p, self.dt, self.left = p, dt, list(times)
        self.slack = 0.5 * check_every * dt
        self.rows: list = []

    def __call__(self, prog):
        t = prog.steps * self.dt
        if self.left and t >= self.left[0] - self.slack and not (prog.converged[0] or prog.failed[0]):
            while self.left and t >= self.left[0] - self.slack:
                self.left.pop(0)
            self.record(prog, t)
        return True

    def record(self, prog, t: float) -> None:
        raise NotImplementedError


class RingTrace(TimedCallback):
    """At the check nearest each RING_TIMES, the measured DC and nodes and :func:`ring_folds` on every RING_RADII."""

    def __init__(self, p: ClothParams, dt: float, check_every: int = 200):
        super().__init__(p, dt, RING_TIMES, check_every)

    def record(self, prog, t: float) -> None:
        pos = prog.positions(0)
        dc, nodes = _measure_positions(prog.model.grid, pos, self.p)
        self.rows.append({"t_s": round(t, 4), "steps": prog.steps, "dc": dc, "nodes": nodes,
                          "rings": {f"{r * 100:g}cm": ring_folds(prog.model.grid, pos, r) for r in RING_RADII}})


def rings(out: str, scale: float, h: float, seed: int) -> dict:
    """One drape of the design traced with :class:`RingTrace` (the final drape's rings too), one JSON line."""
    from sim.builder import build_drape_model
    from sim.drape import DEFAULT_SPEED_TOL
    from sim.solver import solve

    p = lock_params(scale)
    model, init = build_drape_model([p], [seed], spacing=h)
    dt = float(model.dt()[0])
    tr = RingTrace(p, dt)
    t0, w0 = time.process_time(), time.perf_counter()
    res = solve(model, init, max_steps=step_budget(p, h), check_every=200, speed_tol=DEFAULT_SPEED_TOL,
                raise_on_failure=False, callback=tr)
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    dc, nodes = _measure_positions(model.grid, res.positions[0], p)
    final = {f"{r * 100:g}cm": ring_folds(model.grid, res.positions[0], r) for r in RING_RADII}
    row = {"part": "rings", "c": C, "scale": scale, "h": h, "seed": seed, "steps": int(res.steps[0]),
           "converged": bool(res.converged[0]), "dc": dc, "nodes": nodes, "final_rings": final, "trace": tr.rows,
           "process_cpu_s": cpu, "wall_s": wall, "threads": 1}
    append_row(out, row, echo=lambda r: {k: v for k, v in r.items() if k != "trace"})
    return row


def carry(out: str, scale: float, seed: int, src_h: float = 0.003, dst_h: float = 0.006) -> dict:
    """The ``carry`` part of the module docstring, one JSON line."""
    from sim.builder import build_drape_model
    from sim.drape import DEFAULT_SPEED_TOL
    from sim.solver import solve
    from sim_modes11 import Tracer, transfer

    p = lock_params(scale)
    t0 = time.process_time()
    src_model, src_init = build_drape_model([p], [seed], spacing=src_h)
    src = solve(src_model, src_init, max_steps=step_budget(p, src_h), check_every=200, speed_tol=DEFAULT_SPEED_TOL)
    src_dc, src_nodes = _measure_positions(src_model.grid, src.positions[0], p)
    model, _ = build_drape_model([p], [seed], spacing=dst_h)
    init = transfer(src_model.grid, src_model.rest[0], src.positions[0], model.grid, model.rest[0],
                    model.clamp[:, 2] > 0.5)
    start_dc, start_nodes = _measure_positions(model.grid, init, p)
    tr = Tracer(int(round(400 * 0.006 / dst_h / 200)) * 200, DEFAULT_SPEED_TOL)
    steps = int(round(30000 * 0.006 / dst_h))
    res = solve(model, init, max_steps=steps, check_every=200, speed_tol=0.1 * DEFAULT_SPEED_TOL, callback=tr)
    dc, nodes = _measure_positions(model.grid, res.positions[0], p)
    row = {"part": "carry", "c": C, "scale": scale, "seed": seed, "src_h": src_h, "dst_h": dst_h,
           "src_steps": int(src.steps[0]), "src_dc": src_dc, "src_nodes": src_nodes, "start_dc": start_dc,
           "start_nodes": start_nodes, "default_stop": tr.default_stop.get(0), "steps": int(res.steps[0]),
           "converged_tight": bool(res.converged[0]), "final_speed_m_s": float(res.speed[0]), "dc": dc,
           "nodes": nodes, "dt_s": float(model.dt()[0]), "trace_columns": ["steps", "window_speed_m_s", "dc_percent",
                                                                           "nodes", "z_min_m"],
           "trace": tr.rows.get(0, []), "process_cpu_s": time.process_time() - t0, "threads": 1}
    append_row(out, row, echo=lambda r: {k: v for k, v in r.items() if k != "trace"})
    return row


class Snapshots(TimedCallback):
    """DC and node count of the one cloth at the check nearest each SNAPSHOT_TIMES."""

    def __init__(self, p: ClothParams, dt: float, check_every: int = 200):
        super().__init__(p, dt, SNAPSHOT_TIMES, check_every)

    def record(self, prog, t: float) -> None:
        dc, nodes = _measure_positions(prog.model.grid, prog.positions(0), self.p)
        self.rows.append([round(t, 4), prog.steps, dc, nodes])


def drape(out: str, scale: float, h: float, seed: int) -> dict:
    """One drape of the design (its own solve, one thread), appended to ``out`` as one JSON line."""
    from sim.builder import build_drape_model
    from sim.drape import DEFAULT_SPEED_TOL, DrapeResult, measure
    from sim.mesh import grid_mesh
    from sim.solver import solve
    from sim.validate import max_cell_shear_deg

    p = lock_params(scale)
    budget = step_budget(p, h)
    model, init = build_drape_model([p], [seed], spacing=h)
    dt = float(model.dt()[0])
    snaps = Snapshots(p, dt)
    t0, w0 = time.process_time(), time.perf_counter()
    res = solve(model, init, max_steps=budget, check_every=200, speed_tol=DEFAULT_SPEED_TOL, raise_on_failure=False,
                callback=snaps)
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0  # the snapshots' measurements included
    v, f = grid_mesh(model.grid, res.positions[0], 0.5 * p.sample_diameter)
    d = DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=bool(res.converged[0]),
                    steps=int(res.steps[0]), sim_time_s=float(res.sim_time[0]), speed=float(res.speed[0]),
                    residual=float(res.residual[0]), strain=float(res.strain[0]), failure=res.failure[0])
    row = {"part": "drape", "c": C, "scale": scale, "stretch_stiffness": p.stretch_stiffness,
           "shear_stiffness": p.shear_stiffness, "h": h, "seed": seed, "dt_s": dt, "max_steps": budget,
           "steps": d.steps, "converged": d.converged, "failure": d.failure, "sim_time_s": d.sim_time_s}
    if d.failure is None:
        d.metrics = measure(d)
        moving = model.moving_nodes()[0]
        shear_max, shear_p99 = max_cell_shear_deg(model.grid, res.positions[0], moving)
        stretch_max, compress_max, strain_p99 = axial_strain(model.grid, res.positions[0], moving)
        row.update(dc=d.dc_percent, nodes=d.nodes, max_cell_shear_deg=shear_max, p99_cell_shear_deg=shear_p99,
                   max_axial_stretch=stretch_max, max_axial_compression=compress_max, p99_abs_axial_strain=strain_p99)
    row.update(snapshot_columns=["t_s", "steps", "dc_percent", "nodes"], snapshots=snaps.rows,
               process_cpu_s=cpu, wall_s=wall, threads=1)
    append_row(out, row, echo=lambda r: {k: v for k, v in r.items() if k not in ("snapshots", "snapshot_columns")})
    return row


def _nodes_over_the_drop(rows: list[dict]) -> dict:
    """Mean measured node count over ``rows`` at each SNAPSHOT_TIMES (each snapshot stands for the time it was taken
    for; a drape converged before a time counts with its final nodes; a snapshot of an unmeasurable, still nearly flat
    mesh is left out), with the number of drapes."""
    out = {}
    for target in SNAPSHOT_TIMES:
        got = []
        for r in rows:
            snaps = [x for x in r["snapshots"] if min(SNAPSHOT_TIMES, key=lambda t: abs(t - x[0])) == target]
            if snaps:
                if snaps[0][3] is not None:
                    got.append(snaps[0][3])
            elif target > r["sim_time_s"]:
                got.append(r["nodes"])
        out[f"{target:g}"] = [float(np.mean(got)) if got else None, len(got)]
    return out


def table(rows: list[dict], seeds=range(12)) -> list[dict]:
    """Per stiffness: mean DC at 6 and 3 mm, the paired change with its SE, the node histograms and changes. The
    last row of a (scale, h, seed) wins (a rerun replaces an interrupted one)."""
    by = {(r["scale"], round(r["h"], 6), r["seed"]): r for r in rows if r.get("part") == "drape"}
    out = []
    for scale in sorted({k[0] for k in by}):
        coarse = [by.get((scale, 0.006, s)) for s in seeds]
        fine = [by.get((scale, 0.003, s)) for s in seeds]
        pairs = [(a, b) for a, b in zip(coarse, fine)
                 if a and b and a.get("dc") is not None and b.get("dc") is not None]
        entry = {"scale": scale, "stretch_stiffness": STRETCH * scale, "shear_stiffness": SHEAR * scale,
                 "seeds_paired": [a["seed"] for a, _ in pairs]}
        for name, col in (("6mm", coarse), ("3mm", fine)):
            got = [r for r in col if r and r.get("dc") is not None]
            if got:
                entry[name] = {"n": len(got), "dc_mean": float(np.mean([r["dc"] for r in got])),
                               "dc_se": standard_error([r["dc"] for r in got]),
                               "nodes": histogram(r["nodes"] for r in got),
                               "nodes_mean": float(np.mean([r["nodes"] for r in got])),
                               # the DC within each node count: the shift's within-mode part, apart from selection
                               "dc_by_nodes": {str(n): float(np.mean([r["dc"] for r in got if r["nodes"] == n]))
                                               for n in sorted({r["nodes"] for r in got})},
                               "unconverged": [r["seed"] for r in got if not r["converged"]],
                               "nodes_over_the_drop": _nodes_over_the_drop(got),
                               "steps_mean": float(np.mean([r["steps"] for r in got])),
                               "cpu_s": float(sum(r["process_cpu_s"] for r in got)),
                               "max_cell_shear_deg_median": float(np.median([r["max_cell_shear_deg"] for r in got])),
                               "max_axial_compression_median": float(np.median([r["max_axial_compression"]
                                                                                for r in got])),
                               "max_axial_stretch_median": float(np.median([r["max_axial_stretch"] for r in got]))}
        if pairs:
            dd = np.array([b["dc"] - a["dc"] for a, b in pairs])
            dn = np.array([b["nodes"] - a["nodes"] for a, b in pairs])
            entry["change_6_to_3mm"] = [float(dd.mean()), standard_error(dd)]
            entry["node_change_6_to_3mm"] = [float(dn.mean()), standard_error(dn)]
            entry["same_nodes"] = int((dn == 0).sum())
        out.append(entry)
    return out


def verdict(tab: list[dict], n_seeds: int = 12) -> str:
    """The docstring's decision rule on the x 0.25 / 1 / 4 rows (each with all ``n_seeds`` seeds paired)."""
    d = {e["scale"]: e.get("change_6_to_3mm") for e in tab if len(e.get("seeds_paired", [])) == n_seeds}
    if not all(k in d and d[k] for k in (0.25, 1.0, 4.0)):
        return f"incomplete: not every stiffness has all {n_seeds} seeds at both grids"
    (d0, s0), (d1, _), (d4, s4) = d[0.25], d[1.0], d[4.0]
    gap, se = d4 - d0, float(np.hypot(s0, s4))
    if gap > 2 * se and d0 < d1 < d4:
        return f"locking drives the shift: D_4 - D_0.25 = {gap:+.2f} +- {se:.2f}, ordered"
    if abs(gap) < 2 * se and d0 > 0.5:
        return f"not locking: D_4 - D_0.25 = {gap:+.2f} +- {se:.2f} (flat), D_0.25 = {d0:+.2f}"
    if gap < -2 * se:
        return f"not locking (opposite sign): D_4 - D_0.25 = {gap:+.2f} +- {se:.2f}"
    return f"inconclusive: D_4 - D_0.25 = {gap:+.2f} +- {se:.2f}, D_0.25 = {d0:+.2f}, D_1 = {d1:+.2f}, D_4 = {d4:+.2f}"


def log_slope(tab: list[dict], key: str = "change_6_to_3mm") -> tuple[float, float]:
    """Weighted least-squares slope (and its SE) of the paired change against log2(stiffness scale): the change per
    doubling of the membrane stiffness. Locking predicts a clearly positive slope."""
    x = np.log2([e["scale"] for e in tab])
    y = np.array([e[key][0] for e in tab])
    w = 1.0 / np.array([e[key][1] for e in tab]) ** 2
    xm = np.sum(w * x) / np.sum(w)
    sxx = np.sum(w * (x - xm) ** 2)
    return float(np.sum(w * (x - xm) * y) / sxx), float(1.0 / np.sqrt(sxx))


def summary(path: str, out: str | None = None) -> None:
    """Print the table of seeds 0-11 (the decision rule's) and, where every stiffness has them, of seeds 0-23 (and
    write both to ``out`` as JSON)."""
    rows = [json.loads(x) for x in open(path)]
    result = {}
    for n in (12, 24):
        tab = table(rows, range(n))
        if n == 24 and not all(len(e.get("seeds_paired", [])) == 24 for e in tab):
            continue
        print(f"seeds 0-{n - 1}:")
        result[f"seeds_0_{n - 1}"] = _print_table(tab, n)
    if out:
        json.dump({"what": "c = 2 cm, 6 -> 3 mm, in-plane stiffness x 0.25 / 1 / 4 (benchmarks/sim_lock15.py; "
                           "docs/simulator.md, 'Is the c = 2 cm shift membrane locking? (session 13)')",
                   "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "rows": path, **result}, open(out, "w"), indent=1)


def _print_table(tab: list[dict], n_seeds: int) -> dict:
    """Print one table with its verdict and slopes; return them."""
    print("| stretch / shear (N/m) | DC 6 mm | DC 3 mm | 6 -> 3 mm (paired) | nodes 6 mm | nodes 3 mm | "
          "node change | same nodes |")
    print("|---|---|---|---|---|---|---|---|")
    for e in tab:
        a, b = e.get("6mm", {}), e.get("3mm", {})
        ch, nc = e.get("change_6_to_3mm", [float("nan")] * 2), e.get("node_change_6_to_3mm", [float("nan")] * 2)
        hist = lambda x: " ".join(f"{k}:{v}" for k, v in x.get("nodes", {}).items())  # noqa: E731
        print(f"| {e['stretch_stiffness']:g} / {e['shear_stiffness']:g} | {a.get('dc_mean', float('nan')):.2f} "
              f"({a.get('n', 0)}) | {b.get('dc_mean', float('nan')):.2f} ({b.get('n', 0)}) | "
              f"{ch[0]:+.2f} +- {ch[1]:.2f} "
              f"| {hist(a)} | {hist(b)} | {nc[0]:+.2f} +- {nc[1]:.2f} | {e.get('same_nodes', '-')}/"
              f"{len(e['seeds_paired'])} |")
    v = verdict(tab, n_seeds)
    print(v)
    slopes = {}
    if all("change_6_to_3mm" in e for e in tab) and len(tab) > 2:
        slopes = {"dc_change_per_doubling": log_slope(tab),
                  "node_change_per_doubling": log_slope(tab, "node_change_6_to_3mm")}
        print("per doubling of the stiffness: DC change {:+.2f} +- {:.2f} points, node change {:+.2f} +- {:.2f}".format(
            *slopes["dc_change_per_doubling"], *slopes["node_change_per_doubling"]))
    return {"table": tab, "verdict": v, **slopes}


def _ring_snapshot(row: dict, t: float | None) -> dict | None:
    """The counts of one ``rings`` row at time ``t`` (None: final): the final drape's once it has converged, else
    the trace's snapshot within half a check interval of ``t``, else None (a soft membrane's large time step at
    6 mm puts its checks 0.09 s apart, coarser than RING_TIMES)."""
    final = {"nodes": row["nodes"], "rings": row["final_rings"]}
    if t is None or not row["trace"]:
        return final
    dt = row["trace"][0]["t_s"] / row["trace"][0]["steps"]
    if t > row["steps"] * dt:
        return final
    near = [x for x in row["trace"] if abs(x["t_s"] - t) <= 100 * dt + 1e-6]
    return near[0] if near else None


def rings_table(rows: list[dict]) -> list[dict]:
    """Per (stiffness, grid) and RING_TIMES: the mean over seeds of the fold count on each ring and of the measured
    nodes (over the seeds with a snapshot then), and the mean of (ring count - hem ring count) on the rings outside
    the clamp (negative: fewer folds at the root than at the hem). A drape that has converged keeps its final counts."""
    out = []
    hem = f"{RING_RADII[-1] * 100:g}cm"
    for key in sorted({(r["scale"], r["h"]) for r in rows if r.get("part") == "rings"}):
        sel = sorted((r for r in rows if r.get("part") == "rings" and (r["scale"], r["h"]) == key),
                     key=lambda r: r["seed"])
        for t in RING_TIMES + (None,):
            counts = {}
            for r in sel:
                snap = _ring_snapshot(r, t)
                if snap is None:
                    continue
                counts.setdefault("nodes", []).append(snap["nodes"] if snap["nodes"] is not None else np.nan)
                for ring, v in snap["rings"].items():
                    counts.setdefault(ring, []).append(v["folds"])
                    counts.setdefault(f"{ring}-hem", []).append(v["folds"] - snap["rings"][hem]["folds"])
            if not counts:
                continue
            out.append({"scale": key[0], "h": key[1], "t_s": t, "n": len(counts["nodes"]),
                        **{k: float(np.nanmean(v)) for k, v in counts.items()},
                        "per_seed": {k: v for k, v in counts.items() if not k.endswith("-hem")}})
    return out


def rings_summary(path: str, out: str | None = None) -> None:
    """Print the ring table (and write it to ``out`` as JSON)."""
    tab = rings_table([json.loads(x) for x in open(path)])
    rings = [f"{r * 100:g}cm" for r in RING_RADII]
    print("| stiffness | h | t (s) | " + " | ".join(rings) + " | nodes | "
          + " | ".join(f"{r} - hem" for r in rings[:2]) + " |")
    for e in tab:
        t = "final" if e["t_s"] is None else f"{e['t_s']:.2f}"
        print(f"| x {e['scale']:g} | {e['h'] * 1e3:g} | {t} | " + " | ".join(f"{e[r]:.2f}" for r in rings)
              + f" | {e['nodes']:.2f} | " + " | ".join(f"{e[r + '-hem']:+.2f}" for r in rings[:2]) + " |")
    if out:
        json.dump({"what": "fold counts on material rings over the drop (benchmarks/sim_lock15.py rings)",
                   "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "rows": path, "table": tab},
                  open(out, "w"), indent=1)


if __name__ == "__main__":
    part, path, *rest = sys.argv[1:]
    if part == "drape":
        for s in rest[2:]:
            drape(path, float(rest[0]), float(rest[1]), int(s))
    elif part == "rings":
        for s in rest[2:]:
            rings(path, float(rest[0]), float(rest[1]), int(s))
    elif part == "carry":
        for s in rest[1:]:
            carry(path, float(rest[0]), int(s))
    elif part == "rings_summary":
        rings_summary(path, rest[0] if rest else None)
    elif part == "summary":
        summary(path, rest[0] if rest else None)
    else:
        raise SystemExit(f"unknown part {part}")
