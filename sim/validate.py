"""Validation runs of the drape simulator (docs/simulator.md): the DC-versus-bending-length curve with node
counts over seeds, mesh refinement, grid rotation, B/w invariance, and the cantilever.

``python -m sim.validate --json benchmarks/results/sim_validation.json --plot docs/sim_dc_curve.png``
(``--quick`` for fewer seeds). Progress goes to stderr. Needs the geometry core (scanner_io.measure).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from sim.builder import DEFAULT_SPACING
from sim.drape import DEFAULT_MAX_STEPS, simulate_drapes
from sim.params import CLAMP_ORDER_NAMES, CLAMP_ORDERS, ClothParams


# Seeds of the refinement study, decided from the measured mode spread before the study was run (docs/simulator.md,
# "How many seeds"): at c = 3 cm, 6 mm, seeds 0-5 fall into 6-8 nodes with a DC sd of 0.84 points, so the
# standard error of a 3-seed mean is 0.49 points and that of a difference of two 3-seed means 0.69: a "< 1 point"
# criterion cannot be decided with 3 seeds. 12 seeds bring the difference's standard error to 0.34 points
# (sqrt(2) * 0.84 / sqrt(12)), i.e. a true change of 0 reads above 1 point with < 1 % chance (3 sigma).
REFINEMENT_SEEDS = 12


def _log(msg: str) -> None:
    sys.stderr.write(f"validate: {msg}\n")
    sys.stderr.flush()


def _run(params, seeds, spacing=DEFAULT_SPACING, **kw):
    batch = simulate_drapes(params, seeds, spacing=spacing, **kw)
    return batch, [{"bending_length_m": d.params.bending_length, "seed": d.seed, "dc_percent": d.dc_percent,
                    "nodes": d.nodes, "steps": d.steps, "converged": d.converged} for d in batch.drapes]


def dc_curve(lengths, seeds, spacing=DEFAULT_SPACING, params_kw: dict | None = None) -> dict:
    """``params_kw``: further ClothParams settings for every drape (e.g. ``{"shear_model": "cell"}``)."""
    params = [ClothParams.from_bending_length(c, **(params_kw or {})) for c in lengths for _ in seeds]
    batch, rows = _run(params, [s for _ in lengths for s in seeds], spacing)
    per_drape = batch.seconds / len(rows)
    summary = []
    for c in lengths:
        sel = [r for r in rows if abs(r["bending_length_m"] - c) < 1e-12]
        dcs = np.array([r["dc_percent"] for r in sel])
        nodes = [r["nodes"] for r in sel]
        summary.append({"bending_length_m": c, "dc_mean": float(dcs.mean()), "dc_sd": float(dcs.std(ddof=1)) if len(dcs) > 1 else 0.0,
                        "nodes": {str(n): nodes.count(n) for n in sorted(set(nodes))},
                        "steps_mean": float(np.mean([r["steps"] for r in sel]))})
    return {"spacing_m": spacing, "seeds": list(seeds), "drapes": rows, "summary": summary,
            "stepping_seconds_per_drape": per_drape, "particles": batch.particles_per_drape}


def mean_dc_pair(c, seeds, a: dict, b: dict) -> dict:
    """Mean DC over seeds for two variants (keyword sets of ClothParams / spacing)."""
    out = {}
    for name, kw in (("a", a), ("b", b)):
        kw = dict(kw)
        spacing = kw.pop("spacing", DEFAULT_SPACING)
        density = kw.pop("areal_density", 0.2)
        params = [ClothParams.from_bending_length(c, density, **kw) for _ in seeds]
        _, rows = _run(params, list(seeds), spacing)
        out[name] = {"settings": {"spacing": spacing, "areal_density": density, **kw},
                     "dc": [r["dc_percent"] for r in rows], "nodes": [r["nodes"] for r in rows],
                     "dc_mean": float(np.mean([r["dc_percent"] for r in rows]))}
    out["difference_points"] = out["b"]["dc_mean"] - out["a"]["dc_mean"]
    return out


def refinement(lengths, seeds, spacings, params_kw: dict | None = None) -> dict:
    """Mean DC over seeds at each spacing, and its change from the first (coarsest) spacing. The coarse
    spacings run first for every bending length (the finest is the expensive part)."""
    out = {str(c): {} for c in lengths}
    for h in spacings:
        for c in lengths:
            params = [ClothParams.from_bending_length(c, **(params_kw or {})) for _ in seeds]
            # the time step shrinks with h: give every spacing the same simulated-time budget
            batch, r = _run(params, list(seeds), h, max_steps=int(round(DEFAULT_MAX_STEPS * DEFAULT_SPACING / h)))
            dcs = [x["dc_percent"] for x in r]
            out[str(c)][str(h)] = {
                "dc": dcs, "nodes": [x["nodes"] for x in r], "steps": [x["steps"] for x in r],
                "converged": [x["converged"] for x in r], "dc_mean": float(np.mean(dcs)),
                "dc_standard_error": float(np.std(dcs, ddof=1) / np.sqrt(len(dcs))) if len(dcs) > 1 else 0.0,
                "particles": batch.particles_per_drape, "cpu_seconds": batch.cpu_seconds}
            _log(f"refinement c = {c * 100:g} cm, h = {h * 1e3:g} mm: DC {np.mean(dcs):.2f} "
                 f"[{', '.join(f'{d:.2f}' for d in dcs)}] nodes {[x['nodes'] for x in r]} "
                 f"steps {[x['steps'] for x in r]} cpu {batch.cpu_seconds:.0f} s")
    for c in lengths:
        base = out[str(c)][str(spacings[0])]["dc_mean"]
        for h in spacings:
            out[str(c)][str(h)]["difference_points"] = out[str(c)][str(h)]["dc_mean"] - base
    return {"seeds": list(seeds), "spacings_m": list(spacings), "by_bending_length": out}


def cantilever_table(cases, params_kw: dict | None = None) -> list[dict]:
    """Cantilever strips (c, free length, h[, clamp line as a fraction of h]) against the elastica. With a
    clamp line the strip is held by the drape's clamp discretisation (builder.clamp_arrays, of the params'
    clamp_order) between nodes; without, on two whole columns (the same for every clamp_order).
    ``params_kw``: further ClothParams settings (e.g. ``{"bend_form": "angle"}``)."""
    from sim import elastica
    from sim.builder import build_strip_model, strip_free_length
    from sim.solver import solve

    rows = []
    for case in cases:
        c, length, h = case[:3]
        frac = case[3] if len(case) > 3 else None
        p = ClothParams.from_bending_length(c, **(params_kw or {}))
        model, init = build_strip_model([p], length, 0.012, h, clamp_line=None if frac is None else frac * h)
        res = solve(model, init, max_steps=200000, speed_tol=2e-5)
        g = model.grid
        pos = res.positions[0].reshape(g.ny, g.nx, 3)
        tip = pos[:, -1].mean(0) + 0.5 * (pos[:, -1].mean(0) - pos[:, -2].mean(0))
        L = strip_free_length(g) if frac is None else strip_free_length(g, 3) - frac * h
        c_el = elastica.bending_length_from_tip(L, -tip[2])
        c_pe = elastica.peirce_bending_length(L, tip[0], -tip[2])
        rows.append({"bending_length_m": c, "free_length_m": L, "spacing_m": h, "tip_drop_m": float(-tip[2]),
                     "clamp_line_fraction_of_h": frac,
                     "c_elastica_m": c_el, "error_percent": 100 * (c_el / c - 1),
                     "c_peirce_m": c_pe, "peirce_error_percent": 100 * (c_pe / c - 1),
                     "converged": bool(res.converged[0])})
        _log(f"cantilever c={c * 1e3:.0f} mm L={L * 1e3:.0f} mm h={h * 1e3:.1f} mm: "
             f"c_sim={c_el * 1e3:.2f} mm ({rows[-1]['error_percent']:+.2f} %)")
    return rows


def diagonal_cantilever(c: float, length: float, width: float, h: float, weight_twist: bool = True,
                        weight_hem: bool | None = None, **params_kw) -> dict:
    """A cantilever strip along the grid's diagonal, clamped by the drape's clamp discretisation
    (builder.clamp_arrays on a 1 km circle, i.e. a straight clamp line across the strip at 45° to the grid).
    Where the clamp runs diagonally the twist stencils carry half of the rigidity, so this checks the twist
    weights of the cells across the clamp (``weight_twist=False``: unit twist weights). The strip's free
    edges are staircases at 45°, whose truncated stencils soften a band of width ~h: the error has a 1/width
    part, so compare widths (docs/simulator.md). ``weight_hem``: weight the free edge's stencils
    (builder.hem_weights; None: builder.HEM_WEIGHTS). ``params_kw``: further ClothParams settings (e.g. the
    in-plane stiffnesses, for the membrane-locking study)."""
    import math

    from sim import builder as SB
    from sim import elastica
    from sim import kernels as K
    from sim.model import Grid, Model
    from sim.solver import solve

    n = int(2 * (length + width) / h) + 8
    ic = (n - 1) / 2.0
    j, i = np.divmod(np.arange(n * n), n)
    u, v = (i - ic) * h, (j - ic) * h
    xi, eta = (u + v) / math.sqrt(2), (v - u) / math.sqrt(2)  # along and across the strip
    clamp_xi = -0.5 * length  # the clamp line; the strip runs from 3 h before it to xi = length/2
    active = (xi > clamp_xi - 3 * h) & (xi < 0.5 * length) & (np.abs(eta) < 0.5 * width)
    grid = Grid(nx=n, ny=n, h=h, icx=ic, icy=ic, mask=SB.neighbour_flags(active, np.zeros_like(active), n, n))
    p = ClothParams.from_bending_length(c, **params_kw)
    row = SB.param_row(p, h, pedestal=False)
    row[K.P_COS], row[K.P_SIN], row[K.P_OX], row[K.P_OY] = 1.0, 0.0, 0.0, 0.0
    rest = SB.rest_positions(grid, row)
    big = 1000.0  # m: a clamp circle centred far behind the clamp line along -diagonal
    shifted = rest + (big - clamp_xi) * np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    weight_hem = SB.HEM_WEIGHTS if weight_hem is None else weight_hem
    clamp = SB.clamp_arrays(grid, shifted, big, weight_twist=weight_twist, weight_hem=weight_hem,
                            order=p.clamp_order)
    if p.clamp_order != 1:  # the second-order rules' clamp hinges exceed the interior's rows (builder._clamp2_dt)
        row[K.P_DT] = SB.stable_dt(p, h, float(row[K.P_MASS]), SB.bending_row_bounds(grid, clamp))
    clamp = clamp.astype(np.float32)
    model = Model(grid=grid, params=[p], prm=row[None].astype(np.float32), rest=rest[None], device="cpu", clamp=clamp)
    res = solve(model, rest.copy(), max_steps=200000, speed_tol=2e-5)
    z = res.positions[0][:, 2]
    level = np.round((u + v) / h).astype(int)  # nodes lie on diagonal levels h/sqrt(2) apart
    last = level[active].max()
    z_last, z_prev = z[active & (level == last)].mean(), z[active & (level == last - 1)].mean()
    tip = z_last + 0.5 * (z_last - z_prev)  # each level stands for a slab h/sqrt(2) thick
    free = last * h / math.sqrt(2) + 0.5 * h / math.sqrt(2) - clamp_xi
    c_el = elastica.bending_length_from_tip(free, -tip)
    _log(f"diagonal cantilever c={c * 1e3:.0f} mm width={width * 1e3:.0f} mm h={h * 1e3:.0f} mm twist weights "
         f"{weight_twist}, hem weights {weight_hem}: c_sim={c_el * 1e3:.2f} mm ({100 * (c_el / c - 1):+.2f} %)")
    return {"bending_length_m": c, "free_length_m": free, "width_m": width, "spacing_m": h,
            "weight_twist": weight_twist, "weight_hem": weight_hem, "c_elastica_m": c_el, "error_percent": 100 * (c_el / c - 1),
            "converged": bool(res.converged[0])}


def membrane_locking(c: float = 0.012, spacings=(0.006, 0.004, 0.003), stiffnesses=(15.0, 60.0, 240.0),
                     width: float = 0.048, **params_kw) -> list[dict]:
    """Membrane locking of the square lattice, measured on the diagonal cantilever (a strip at 45° to the grid,
    c = 1.2 cm, free length 2c, so that c/h = 2-4 and the hinge angle per cell reaches 0.3-0.6 rad): in the
    continuum a strip bent into a cylinder has no membrane strain, so the recovered bending length must not
    depend on the stretch stiffness (shear = stretch/2). On the lattice the spring chords across an oblique
    fold shorten by ~(kappa h)^2/24 and cannot all be relieved (axial + diagonal springs are four constraints
    per node for three degrees of freedom), so the strip comes out stiffer the stiffer the membrane."""
    rows = []
    for h in spacings:
        for ks in stiffnesses:
            r = diagonal_cantilever(c, 2 * c, width, h, stretch_stiffness=ks, shear_stiffness=ks / 2, **params_kw)
            r["stretch_stiffness"] = ks
            rows.append(r)
    return rows


def membrane_refinement(c: float = 0.012, seeds=range(6), spacings=(0.006, 0.004),
                        stiffnesses=(30.0, 60.0, 120.0, 240.0)) -> dict:
    """Mean drape DC over seeds at each spacing and in-plane stiffness (stretch k, shear k/2), with the same
    step budget per spacing as :func:`refinement`. A resolution error of the membrane grows with k; one of the
    bending discretisation does not."""
    out = {}
    for k in stiffnesses:
        row = {}
        for h in spacings:
            params = [ClothParams.from_bending_length(c, stretch_stiffness=k, shear_stiffness=k / 2) for _ in seeds]
            _, r = _run(params, list(seeds), h, max_steps=int(round(DEFAULT_MAX_STEPS * DEFAULT_SPACING / h)))
            row[str(h)] = {"dc": [x["dc_percent"] for x in r], "nodes": [x["nodes"] for x in r],
                           "converged": [x["converged"] for x in r],
                           "dc_mean": float(np.mean([x["dc_percent"] for x in r]))}
            _log(f"membrane refinement c = {c * 100:g} cm, k = {k:g} N/m, h = {h * 1e3:g} mm: DC {row[str(h)]['dc_mean']:.2f}")
        row["difference_points"] = row[str(spacings[-1])]["dc_mean"] - row[str(spacings[0])]["dc_mean"]
        out[str(k)] = row
    return {"bending_length_m": c, "seeds": list(seeds), "spacings_m": list(spacings), "by_stretch_stiffness": out}


def max_cell_shear_deg(grid, positions: np.ndarray, moving: np.ndarray | None = None) -> tuple[float, float]:
    """Largest and 99th-percentile in-plane shear angle (degrees) over the grid's complete cells: the angle
    between the cell's two midline vectors e1 = (x10 + x11 - x00 - x01)/2, e2 = (x01 + x11 - x00 - x10)/2,
    less 90°. ``moving``: (ncell,) bool, count only cells with a moving corner (the clamp holds the rest flat).
    A collapsed or skewed cell (a zero-energy shear mode of the lattice) shows up here."""
    nx, ny = grid.nx, grid.ny
    x = np.asarray(positions, dtype=np.float64).reshape(ny, nx, 3)
    a = grid.active.reshape(ny, nx)
    x00, x10, x01, x11 = x[:-1, :-1], x[:-1, 1:], x[1:, :-1], x[1:, 1:]
    cell = a[:-1, :-1] & a[:-1, 1:] & a[1:, :-1] & a[1:, 1:]
    if moving is not None:
        m = moving.reshape(ny, nx)
        cell &= m[:-1, :-1] | m[:-1, 1:] | m[1:, :-1] | m[1:, 1:]
    e1, e2 = 0.5 * (x10 + x11 - x00 - x01)[cell], 0.5 * (x01 + x11 - x00 - x10)[cell]
    cos = np.einsum("ij,ij->i", e1, e2) / (np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1))
    shear = np.degrees(np.abs(np.arcsin(np.clip(cos, -1.0, 1.0))))
    return float(shear.max()), float(np.percentile(shear, 99))


def drapes_with_shear(params: list[ClothParams], seeds, spacing: float, max_steps: int) -> list[dict]:
    """Drape, measure, and report each drape's DC, nodes, steps and cell shear (:func:`max_cell_shear_deg`)."""
    from sim.builder import build_drape_model
    from sim.drape import DrapeResult, measure
    from sim.mesh import grid_mesh
    from sim.solver import solve

    model, init = build_drape_model(params, list(seeds), spacing=spacing)
    res = solve(model, init, max_steps=max_steps, check_every=200)
    moving = model.moving_nodes()
    rows = []
    for b, (p, seed) in enumerate(zip(params, seeds)):
        v, f = grid_mesh(model.grid, res.positions[b], 0.5 * p.sample_diameter)
        d = DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=bool(res.converged[b]),
                        steps=int(res.steps[b]), sim_time_s=float(res.sim_time[b]), speed=float(res.speed[b]),
                        residual=float(res.residual[b]), strain=float(res.strain[b]), failure=res.failure[b])
        d.metrics = measure(d)
        smax, s99 = max_cell_shear_deg(model.grid, res.positions[b], moving[b])
        rows.append({"seed": seed, "dc_percent": d.dc_percent, "nodes": d.nodes, "steps": d.steps,
                     "converged": d.converged, "max_strain": d.strain, "max_cell_shear_deg": smax,
                     "p99_cell_shear_deg": s99})
    return rows


def membrane_split(c: float = 0.012, seeds=range(6), spacings=(0.006, 0.004),
                   variants=((60.0, 30.0), (60.0, 10.0), (60.0, 3.0), (240.0, 30.0), (960.0, 30.0)),
                   drapes: bool = True, **extra) -> dict:
    """Which in-plane springs lock: the 45° cantilever (c, free length 2c, 48 mm wide) and the along-grid one,
    and the drape at c (mean DC over seeds, coarse -> fine), for (stretch, shear) pairs varied one at a time.
    The drape's step budget scales with the time step (stiffer springs, smaller dt: same simulated time)."""
    from sim.builder import stable_dt

    out = {"bending_length_m": c, "seeds": list(seeds), "spacings_m": list(spacings), "variants": []}
    for ks, kd in variants:
        kw = dict(stretch_stiffness=ks, shear_stiffness=kd, **extra)
        row = {"stretch_stiffness": ks, "shear_stiffness": kd, **{k: v for k, v in extra.items()}}
        p = ClothParams.from_bending_length(c, **kw)
        row["along_grid_error_percent"] = {}
        row["diagonal_error_percent"] = {}
        for h in spacings:
            row["along_grid_error_percent"][str(h)] = 100 * (along_grid_cantilever(p, 2 * c, h) / c - 1)
            row["diagonal_error_percent"][str(h)] = diagonal_cantilever(c, 2 * c, 0.048, h, **kw)["error_percent"]
        _log(f"membrane split k_s = {ks:g}, k_d = {kd:g}: along {row['along_grid_error_percent']}, "
             f"45 deg {row['diagonal_error_percent']}")
        if drapes:
            row["drape"] = {}
            for h in spacings:
                params = [ClothParams.from_bending_length(c, **kw) for _ in seeds]
                ref = ClothParams.from_bending_length(c)
                steps = DEFAULT_MAX_STEPS * DEFAULT_SPACING / h * stable_dt(ref, h) / stable_dt(params[0], h)
                r = drapes_with_shear(params, list(seeds), h, int(round(steps)))
                row["drape"][str(h)] = {"rows": r, "dc_mean": float(np.mean([x["dc_percent"] for x in r]))}
                _log(f"  drape h = {h * 1e3:g} mm: DC {row['drape'][str(h)]['dc_mean']:.2f} "
                     f"[{', '.join('%.2f' % x['dc_percent'] for x in r)}] nodes {[x['nodes'] for x in r]} "
                     f"steps {[x['steps'] for x in r]} shear max {max(x['max_cell_shear_deg'] for x in r):.1f} deg")
            row["drape_difference_points"] = (row["drape"][str(spacings[-1])]["dc_mean"]
                                              - row["drape"][str(spacings[0])]["dc_mean"])
        out["variants"].append(row)
    return out


def along_grid_cantilever(p: ClothParams, length: float, h: float, width: float = 0.012) -> float:
    """Bending length recovered from a cantilever strip along the grid's x lines (held columns)."""
    from sim import elastica
    from sim.builder import build_strip_model, strip_free_length
    from sim.solver import solve

    model, init = build_strip_model([p], length, width, h)
    res = solve(model, init, max_steps=200000, speed_tol=2e-5, check_every=200)
    g = model.grid
    pos = res.positions[0].reshape(g.ny, g.nx, 3)
    tip = pos[:, -1].mean(0) + 0.5 * (pos[:, -1].mean(0) - pos[:, -2].mean(0))
    return elastica.bending_length_from_tip(strip_free_length(g), -tip[2])


def hinged_chain_cantilever(c: float, length: float, h: float, curvature: str = "chord") -> float:
    """Bending length recovered from an inextensible hinged chain with the strip's discretisation (nodes at
    material (k - 1/2) h, the first one held flat, a hinge at every node but the tip, weight w h g at the free
    nodes), solved by energy minimisation (scipy). The hinge energy per unit width is B f(theta)^2 / (2 h) with
    f = 2 sin(theta/2) ("chord": |x_a - 2 x_b + x_c| / h, the model's stencil), theta ("angle") or 2 tan(theta/2)
    ("tangent", discrete elastic rods). Separates the bending stencil's large-angle form from the membrane: the
    Warp strip (stretchable, with springs) and this chain agree when the membrane plays no part."""
    from scipy.optimize import minimize

    from sim import elastica

    n = int(round(length / h))
    stiff = c ** 3  # w g = 1

    def drop(phi):  # node heights from the segment angles below the horizontal
        return np.concatenate([[0.0, 0.0], -h * np.cumsum(np.sin(phi))])

    def energy(phi):
        theta = np.diff(np.concatenate([[0.0], phi]))
        f = {"chord": 2 * np.sin(theta / 2), "angle": theta, "tangent": 2 * np.tan(theta / 2)}[curvature]
        return stiff / (2 * h) * np.sum(f ** 2) + h * np.sum(drop(phi)[2:])

    res = minimize(energy, np.linspace(0.0, 0.5, n - 1), method="BFGS", options={"gtol": 1e-12, "maxiter": 20000})
    z = drop(res.x)
    return elastica.bending_length_from_tip(length, -(z[-1] + 0.5 * (z[-1] - z[-2])))


def clamp_offset_chain(c: float, length: float, h: float, curvature: str = "angle", offset: float = -0.5,
                       torques: np.ndarray | None = None) -> dict:
    """Inextensible hinged chain with the drape clamp's sub-cell rule (builder.clamp_arrays): the clamp line lies
    ``offset`` * h beyond the last held node K (offset in [-1/2, 1/2]; -1/2 is the strip's "2 held columns", where
    K's whole cell is free), K's hinge has the weight h / (h/2 - offset h) (capped at 6 as there), free nodes at
    K + k h each carry the weight w g h of their cell, the tip edge is half a cell beyond the last node, and
    every node but the tip has a hinge (energy B w f(theta)^2 / (2 h), f as in :func:`hinged_chain_cantilever`).
    The free length is (n + 1/2) h - offset h with n = round(length/h + offset - 1/2) free nodes.
    ``torques``: (n,) extra moments on the hinges (for :func:`chain_error_decomposition`).
    Returns the free length, the tip drop, the segment angles and the bending-length error (%)."""
    from scipy.optimize import minimize

    from sim import elastica

    n = int(round(length / h + offset - 0.5))
    free = (n + 0.5) * h - offset * h
    weight = np.ones(n)
    weight[0] = min(1.0 / max(0.5 - offset, 1e-30), 6.0)
    tau = np.zeros(n) if torques is None else np.asarray(torques, dtype=float)
    stiff = c ** 3  # w g = 1

    def drop(phi):  # node heights (K first) from the segment angles below the horizontal
        return np.concatenate([[0.0], -h * np.cumsum(np.sin(phi))])

    def energy(phi):
        theta = np.diff(np.concatenate([[0.0], phi]))
        f = {"chord": 2 * np.sin(theta / 2), "angle": theta, "tangent": 2 * np.tan(theta / 2)}[curvature]
        return stiff / (2 * h) * np.sum(weight * f ** 2) + h * np.sum(drop(phi)[1:]) - np.sum(tau * theta)

    res = minimize(energy, np.linspace(0.0, 0.5, n), method="BFGS", options={"gtol": 1e-13, "maxiter": 40000})
    z = drop(res.x)
    tip = -(z[-1] - 0.5 * h * np.sin(res.x[-1]))
    return {"free_length_m": free, "tip_drop_m": float(tip), "angles": res.x,
            "error_percent": 100 * (elastica.bending_length_from_tip(free, tip) / c - 1)}


def clamp_chain(c: float, length: float, h: float, fraction: float, curvature: str = "angle", order: int = 1) -> dict:
    """Inextensible hinged chain with the Warp strip's geometry (:func:`sim.builder.build_strip_model` with
    ``clamp_line = fraction * h``: nodes at material (i - 3/2) h, tip edge at strip_free_length(grid, 3)) and the
    drape clamp's rule of ``order`` (ClothParams.clamp_order): order 1 holds nodes up to h/2 beyond the clamp line and
    weights the last held node's hinge h / (h/2 - s) (capped at 6); order 2 (3) holds nodes up to 0.4 h (0.5 h) beyond
    it and weights the clamp hinge and the first free node's hinge with builder.clamp2_weights of the order's rule
    (builder.clamp2_rule). Each free node carries
    its cell's weight w g h; hinge energy B w f(theta)^2 / (2 h) (f as in :func:`hinged_chain_cantilever`).
    Returns the first free node's distance e beyond the clamp (in h), the weights, the tip drop and the error (%)."""
    from scipy.optimize import minimize

    from sim import elastica
    from sim import builder as SB
    from sim.builder import CLAMP_WEIGHT_RANGE, clamp2_weights

    nfree = max(int(round(length / h)) - 1, 2)
    x = (np.arange(3 + nfree) - 1.5)  # node positions in h
    rule = None if order == 1 else SB.clamp2_rule(order)
    margin = 0.5 if order == 1 else rule.hold
    first = int(np.argmax(x >= fraction + margin))
    e = x[first] - fraction
    if order == 1:
        lo, hi = CLAMP_WEIGHT_RANGE
        c_h, c_f = (hi if e - 0.5 <= 1 / hi else float(np.clip(1 / (e - 0.5), lo, hi))), 1.0
    else:
        c_h, c_f = (float(w) for w in clamp2_weights(e, rule=rule))
    n = len(x) - first
    free = (nfree + 1 - fraction) * h
    weight = np.ones(n)
    weight[0], weight[1] = c_h, c_f
    stiff = c ** 3  # w g = 1

    def drop(phi):  # node heights (H first) from the segment angles below the horizontal
        return np.concatenate([[0.0], -h * np.cumsum(np.sin(phi))])

    def energy(phi):
        theta = np.diff(np.concatenate([[0.0], phi]))
        f = {"chord": 2 * np.sin(theta / 2), "angle": theta, "tangent": 2 * np.tan(theta / 2)}[curvature]
        return stiff / (2 * h) * np.sum(weight * f ** 2) + h * np.sum(drop(phi)[1:])

    def gradient(phi):  # dE/dphi: hinge j and j + 1 turn with segment j; segment j lowers every node from j on
        theta = np.diff(np.concatenate([[0.0], phi]))
        ff = {"chord": np.sin(theta), "angle": theta,
              "tangent": 2 * np.tan(theta / 2) / np.cos(theta / 2) ** 2}[curvature]  # f(theta) f'(theta)
        m = stiff / h * weight * ff
        return m - np.concatenate([m[1:], [0.0]]) - h * h * np.cos(phi) * np.arange(n, 0, -1)

    res = minimize(energy, np.linspace(0.0, 0.5, n), jac=gradient, method="BFGS",
                   options={"gtol": 1e-12, "maxiter": 40000})
    z = drop(res.x)
    tip = -(z[-1] - 0.5 * h * np.sin(res.x[-1]))
    return {"first_free_e": float(e), "clamp_hinge_weight": c_h, "first_free_weight": c_f, "free_length_m": free,
            "tip_drop_m": float(tip), "error_percent": 100 * (elastica.bending_length_from_tip(free, tip) / c - 1)}


def chain_error_decomposition(c: float, length: float, h: float, curvature: str = "angle") -> dict:
    """Where the strip's bending-length error comes from, for the standard strip (clamp half a cell before the last
    held node, :func:`clamp_offset_chain` at offset -1/2), by linearisation about the exact elastica.

    Segment k of the chain stands for the continuum tangent theta(k h) (its midpoint). With those exact angles the
    chain's hinge moments differ from the lumped weights' moments by a truncation torque per hinge; applying the
    torques of one group of hinges (clamp hinge K; interior; last hinge) as extra moments and re-solving shows
    that group's share of the error. With every torque applied the chain takes the exact angles, and what is left
    is kinematic: the drop of the polygon built from theta(k h) against the elastica's (the midpoint rule of
    integral sin(theta) ds, whose first half cell [0, h/2] the held node K misses). Shares are in points of the
    error; they add up to the total to the linearisation's accuracy (``sum_of_parts_percent``)."""
    from sim import elastica

    n = int(round(length / h - 0.5 - 0.5))  # free nodes at offset -1/2
    base = clamp_offset_chain(c, length, h, curvature, -0.5)
    free = base["free_length_m"]
    xz = elastica.cantilever_shape(free, c, n=20000)
    s = np.linspace(0.0, free, len(xz))
    theta_exact = -np.arctan2(np.gradient(xz[:, 1], s), np.gradient(xz[:, 0], s))
    phi = np.interp(np.arange(1, n + 1) * h, s, theta_exact)
    x = np.concatenate([[0.0], h * np.cumsum(np.cos(phi))])  # chain nodes from K
    hinge = np.diff(np.concatenate([[0.0], phi]))
    moment = c ** 3 / h * {"angle": hinge, "chord": np.sin(hinge), "tangent": 2 * np.tan(hinge / 2) / np.cos(hinge / 2) ** 2}[curvature]
    weights = np.array([h * np.sum(x[k + 1:] - x[k]) for k in range(n)])
    tau = moment - weights

    def with_torques(idx):
        t = np.where(np.isin(np.arange(n), idx), tau, 0.0)
        return base["error_percent"] - clamp_offset_chain(c, length, h, curvature, -0.5, t)["error_percent"]

    every = clamp_offset_chain(c, length, h, curvature, -0.5, tau)
    # the remaining error with every torque applied is kinematic (its tip drop minus the elastica's)
    parts = {"clamp_hinge_torque": with_torques([0]), "interior_torques": with_torques(np.arange(1, n - 1)),
             "last_hinge_torque": with_torques([n - 1]), "kinematic": every["error_percent"]}
    return {"bending_length_m": c, "free_length_m": free, "spacing_m": h, "curvature": curvature,
            "error_percent": base["error_percent"], "parts_percent": parts,
            "sum_of_parts_percent": float(sum(parts.values())),
            "kinematic_first_half_cell_drop_m": float(0.125 * h * np.sin(phi[0]))}


def bend_form_drapes(c: float = 0.012, seeds=range(6), spacings=(0.006, 0.004), forms=("chord", "angle"),
                     shear_model: str = "cell") -> dict:
    """Mean drape DC over seeds per spacing for each ClothParams.bend_form (docs/simulator.md, "Bending energy on
    an oblique cylinder"), with the step budget of :func:`refinement`; cell shear by default (the membrane without
    locking, which exposes the coarse grid's soft error)."""
    out = {"bending_length_m": c, "seeds": list(seeds), "spacings_m": list(spacings), "shear_model": shear_model}
    for form in forms:
        row = {}
        for h in spacings:
            params = [ClothParams.from_bending_length(c, shear_model=shear_model, bend_form=form) for _ in seeds]
            t0 = time.process_time()
            r = drapes_with_shear(params, list(seeds), h, int(round(DEFAULT_MAX_STEPS * DEFAULT_SPACING / h)))
            row[str(h)] = {"dc": [x["dc_percent"] for x in r], "nodes": [x["nodes"] for x in r],
                           "steps": [x["steps"] for x in r], "converged": [x["converged"] for x in r],
                           "max_cell_shear_deg": max(x["max_cell_shear_deg"] for x in r),
                           "dc_mean": float(np.mean([x["dc_percent"] for x in r])),
                           "cpu_s": time.process_time() - t0}
            _log(f"bend form {form}, c = {c * 100:g} cm, h = {h * 1e3:g} mm: DC {row[str(h)]['dc_mean']:.2f} "
                 f"nodes {row[str(h)]['nodes']}")
        row["difference_points"] = row[str(spacings[-1])]["dc_mean"] - row[str(spacings[0])]["dc_mean"]
        out[form] = row
    return out


def bend_form_cantilevers(cases=((0.012, 0.024, 0.006), (0.012, 0.024, 0.004), (0.012, 0.036, 0.006),
                                 (0.02, 0.04, 0.004), (0.02, 0.04, 0.002)),
                          forms=("chord", "angle"), shear_model: str = "cell") -> list[dict]:
    """Along-grid cantilever (12 mm wide, held columns) per bend form: (c, free length, h) -> error of the
    recovered bending length."""
    rows = []
    for c, length, h in cases:
        for form in forms:
            p = ClothParams.from_bending_length(c, shear_model=shear_model, bend_form=form)
            err = 100 * (along_grid_cantilever(p, length, h) / c - 1)
            rows.append({"bending_length_m": c, "free_length_m": length, "spacing_m": h, "bend_form": form,
                         "shear_model": shear_model, "error_percent": err})
            _log(f"cantilever {form} c = {c * 1e3:g} mm L = {length * 1e3:g} mm h = {h * 1e3:g} mm: {err:+.2f} %")
    return rows


def plot_curve(curve: dict, path: str, real_range=(15.0, 77.0)) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    rows = curve["drapes"]
    c = np.array([r["bending_length_m"] for r in rows]) * 100
    dc = np.array([r["dc_percent"] for r in rows])
    nodes = np.array([r["nodes"] for r in rows])
    ax[0].scatter(c, dc, s=14, alpha=0.6, label="each seed")
    s = curve["summary"]
    ax[0].plot([r["bending_length_m"] * 100 for r in s], [r["dc_mean"] for r in s], "k-", label="mean")
    ax[0].axhspan(*real_range, color="0.9", zorder=0, label="real fabrics (cusick_bdp)")
    ax[0].set_xlabel("bending length c (cm)")
    ax[0].set_ylabel("drape coefficient (%)")
    ax[0].legend(loc="lower right")
    jitter = np.random.default_rng(0).uniform(-0.04, 0.04, len(c))
    ax[1].scatter(c + jitter, nodes, s=14, alpha=0.6)
    ax[1].set_xlabel("bending length c (cm)")
    ax[1].set_ylabel("nodes")
    ax[1].set_title(f"{len(curve['seeds'])} seeds per c")
    fig.suptitle(f"Simulated Cusick drape (30/18 cm, grid {curve['spacing_m'] * 1e3:g} mm, "
                 f"{curve['particles']} particles)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", required=True)
    ap.add_argument("--plot")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--shear-model", choices=("springs", "cell"), default=None,
                    help="ClothParams.shear_model for the curve, refinement, rotation, density, stiffness, cantilever and locking parts (default: the model's)")
    ap.add_argument("--bend-form", choices=("chord", "angle"), default=None,
                    help="ClothParams.bend_form for the curve, refinement, rotation, density, stiffness, cantilever and locking parts (default: the model's)")
    ap.add_argument("--clamp-order", type=int, choices=CLAMP_ORDERS, default=None,
                    help="ClothParams.clamp_order for the same parts and the diagonal cantilever (default: the model's; "
                         + "; ".join(f"{k}: {v}" for k, v in CLAMP_ORDER_NAMES.items()).replace("%", "%%") + ")")
    ap.add_argument("--refinement-seeds", type=int, default=None,
                    help=f"seeds of the refinement study (default {REFINEMENT_SEEDS}, see REFINEMENT_SEEDS; 3 with --quick)")
    ap.add_argument("--only", nargs="*", default=None,
                    help="subset of: curve refinement rotation density stiffness cantilever diagonal locking locking-drape "
                         "membrane-split bend-energy")
    args = ap.parse_args(argv)
    model_kw = {} if args.shear_model is None else {"shear_model": args.shear_model}
    if args.bend_form is not None:
        model_kw["bend_form"] = args.bend_form
    if args.clamp_order is not None:
        model_kw["clamp_order"] = args.clamp_order
    seeds = list(range(3 if args.quick else 6))
    parts = args.only or ["curve", "refinement", "rotation", "density", "stiffness", "cantilever"]
    out: dict = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    try:
        with open(args.json) as fh:
            out.update(json.load(fh))
    except (OSError, ValueError):
        pass
    t0 = time.perf_counter()
    if "curve" in parts:
        lengths = [0.008, 0.01, 0.012, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04]
        _log(f"DC curve: {len(lengths)} bending lengths x {len(seeds)} seeds")
        out["dc_curve"] = dc_curve(lengths, seeds, params_kw=model_kw)
        if args.plot:
            plot_curve(out["dc_curve"], args.plot)
    few = seeds[:4]
    if "refinement" in parts:
        n_ref = args.refinement_seeds or (3 if args.quick else REFINEMENT_SEEDS)
        out["refinement"] = refinement((0.012, 0.02, 0.03), list(range(n_ref)), (0.006, 0.004, 0.003), model_kw)
    if "rotation" in parts:
        out["grid_rotation_45"] = {}
        for c in (0.012, 0.02, 0.03):
            _log(f"grid rotation at c = {c * 100:g} cm: 0 vs 45 deg")
            out["grid_rotation_45"][str(c)] = mean_dc_pair(c, few, dict(model_kw), {"grid_angle_deg": 45.0, **model_kw})
    if "density" in parts:
        _log("B/w invariance at c = 2 cm: w = 0.1 vs 0.3 kg/m² (fixed springs, then springs scaled with w)")
        out["density_fixed_springs"] = mean_dc_pair(0.02, few, {"areal_density": 0.1, **model_kw},
                                                    {"areal_density": 0.3, **model_kw})
        out["density_scaled_springs"] = mean_dc_pair(
            0.02, few, {"areal_density": 0.1, "stretch_stiffness": 30.0, "shear_stiffness": 15.0, **model_kw},
            {"areal_density": 0.3, "stretch_stiffness": 90.0, "shear_stiffness": 45.0, **model_kw})
    if "stiffness" in parts:
        out["in_plane_stiffness"] = {}
        for ks in (30.0, 60.0, 120.0):
            _log(f"in-plane stiffness at c = 2 cm: stretch {ks:g} N/m, shear {ks / 2:g} N/m")
            params = [ClothParams.from_bending_length(0.02, stretch_stiffness=ks, shear_stiffness=ks / 2, **model_kw)
                      for _ in few]
            _, rows = _run(params, few)
            out["in_plane_stiffness"][str(ks)] = {"dc": [r["dc_percent"] for r in rows],
                                                  "nodes": [r["nodes"] for r in rows],
                                                  "dc_mean": float(np.mean([r["dc_percent"] for r in rows]))}
    if "cantilever" in parts:
        out["cantilever"] = cantilever_table([(0.02, 0.04, 0.004), (0.02, 0.04, 0.002), (0.02, 0.06, 0.003),
                                              (0.01, 0.03, 0.0015), (0.04, 0.08, 0.004),
                                              (0.02, 0.04, 0.004, -0.45), (0.02, 0.04, 0.004, -0.25),
                                              (0.02, 0.04, 0.004, 0.2), (0.02, 0.04, 0.004, 0.4)], model_kw)
    if "locking" in parts:  # not in the default set: run with --only locking
        out["membrane_locking"] = membrane_locking(**model_kw)
        out["hinged_chain"] = [{"bending_length_m": 0.012, "free_length_m": L, "spacing_m": h, "curvature": f,
                                "error_percent": 100 * (hinged_chain_cantilever(0.012, L, h, f) / 0.012 - 1)}
                               for L in (0.024, 0.036) for h in (0.006, 0.004, 0.003)
                               for f in ("chord", "angle", "tangent")]
    if "locking-drape" in parts:  # not in the default set (about 10 CPU-minutes): --only locking-drape
        out["membrane_refinement"] = membrane_refinement()
    if "membrane-split" in parts:  # not in the default set (about 15 CPU-minutes): --only membrane-split
        out["membrane_split"] = {
            "springs": membrane_split(variants=((60.0, 30.0), (60.0, 10.0), (60.0, 3.0), (240.0, 30.0), (960.0, 30.0))),
            "cell": membrane_split(variants=((60.0, 30.0), (240.0, 30.0)), shear_model="cell")}
    if "bend-energy" in parts:  # not in the default set: --only bend-energy (table: seconds; drapes: minutes)
        from sim.bend_energy import cylinder_table

        out["bend_energy_cylinder"] = {
            "what": "bending energy per unit area of the isotropic stencils (c_x = c_y = B, c_t = 2B) on an "
                    "isometric cylinder of curvature kappa, curvature direction at alpha to the grid, interior "
                    "stencils of a 12 x 12 patch, over the continuum B kappa^2 / 2",
            "rows": cylinder_table()}
        out["bend_form_cantilevers"] = bend_form_cantilevers()
        out["bend_form_drapes"] = bend_form_drapes()
    if "diagonal" in parts:  # not in the default set: run with --only diagonal
        out["diagonal_cantilever"] = [diagonal_cantilever(0.02, 0.04, w, 0.004, weight_twist=True, weight_hem=e,
                                                          **model_kw)
                                      for w in (0.016, 0.032, 0.064) for e in (False, True)]
    out["seconds"] = time.perf_counter() - t0
    _save(out, args.json)
    return 0


def _save(out: dict, path: str) -> None:
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1)


if __name__ == "__main__":
    raise SystemExit(main())
