"""Glue between the Simulate/Fit controls and the cloth simulator (``sim``), plus measured-vs-simulated
residuals. GUI-free: the controller calls these on its job thread.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from scanner_io.errors import InputError
from workbench.app.adapters import need


def cloth_params(params: dict):
    """:class:`sim.params.ClothParams` from the slider values (SI: bending length in m, density kg/m2)."""
    mod = need("sim.params", "ClothParams", what="The cloth simulator's parameters")
    return mod.ClothParams.from_bending_length(
        params["bending_length_m"], areal_density=params["areal_density_kg_m2"],
        bending_ratio=params["anisotropy"], bending_axis_deg=params["axis_deg"])


class _SolverHook(list):
    """The ``history`` list handed to :func:`sim.solver.solve`: solve appends one entry per convergence
    check, which gives this module progress, Stop (raising from ``append`` ends the solve) and the live
    cloth. Temporary bridge for the live cloth: solve has no intermediate-state callback yet, so the
    positions are read from the solver's current state in its frame (``a``, a ``sim.state.State``); if
    that ever changes, the live view simply stops updating (final mesh only), nothing breaks."""

    def __init__(self, ctx, model, radius: float, max_steps: int, speed_tol: float, every_s: float = 0.04):
        super().__init__()
        self.ctx, self.model, self.radius = ctx, model, radius
        self.max_steps, self.speed_tol, self.every_s = max_steps, speed_tol, every_s
        self._last = 0.0
        self.updates = 0

    def append(self, entry) -> None:
        super().append(entry)
        done, speed, _ = entry
        speed = float(np.max(speed))
        # progress: speed falls roughly exponentially to the tolerance; show the larger of steps and speed
        by_speed = np.clip(np.log(max(speed, 1e-12) / 0.5) / np.log(self.speed_tol / 0.5), 0, 0.95)
        self.ctx.progress(max(done / self.max_steps, by_speed) * 0.85,
                          f"settling: {done} steps, max speed {speed * 1000:.2f} mm/s")
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            positions = _solver_positions(sys._getframe(1))
            if positions is not None:
                from sim.mesh import grid_mesh  # noqa: PLC0415

                v, f = grid_mesh(self.model.grid, positions.reshape(self.model.n_cloths, -1, 3)[0], self.radius)
                self.ctx.emit("sim", {"vertices": v, "faces": f, "step": done, "final": False})
                self.updates += 1


def _solver_positions(frame) -> np.ndarray | None:
    state = frame.f_locals.get("a") if frame is not None else None
    if state is None or type(state).__name__ != "State" or not hasattr(state, "positions"):
        return None
    return state.positions()


def simulate_drape(params: dict, ctx, seed: int = 0) -> dict:
    """Simulate a Cusick drape to equilibrium (the ``workbench simulate`` path: same builder, solver, mesh
    and measurement), streaming the settling cloth as ``sim`` events. Stop cancels at the next check.

    Returns ``{"vertices", "faces", "mesh", "metrics": {"dc_percent", "nodes", "converged", "steps",
    "seconds"}, "params"}``.
    """
    builder = need("sim.builder", "build_drape_model", what="The cloth simulator")
    solver = need("sim.solver", "solve", "InstabilityError", what="The cloth simulator")
    drape = need("sim.drape", "DEFAULT_MAX_STEPS", "DEFAULT_SPEED_TOL", "sample_meta", what="The cloth simulator")
    sim_mesh = need("sim.mesh", "grid_mesh", what="The cloth simulator")
    measure = need("scanner_io.measure", "measure_mesh", what="Measuring drapes")
    p = cloth_params(params)
    ctx.progress(0.02, "building the cloth")
    t0 = time.perf_counter()
    model, init = builder.build_drape_model([p], [seed], device="cpu")
    hook = _SolverHook(ctx, model, 0.5 * p.sample_diameter, drape.DEFAULT_MAX_STEPS, drape.DEFAULT_SPEED_TOL)
    try:
        res = solver.solve(model, init, max_steps=drape.DEFAULT_MAX_STEPS, check_every=200,
                           speed_tol=drape.DEFAULT_SPEED_TOL, history=hook)
    except solver.InstabilityError as exc:
        raise InputError(f"the simulation diverged for these parameters: {exc}") from None
    v, f = sim_mesh.grid_mesh(model.grid, res.positions[0], 0.5 * p.sample_diameter)
    import trimesh  # noqa: PLC0415

    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    ctx.progress(0.9, "measuring the simulated drape")
    measured = measure.measure_mesh(mesh, drape.sample_meta(p), name=f"sim_seed{seed}")
    metrics = {"dc_percent": measured["dc_percent"], "nodes": measured["nodes"],
               "converged": bool(res.converged[0]), "steps": int(res.steps[0]),
               "seconds": time.perf_counter() - t0, "live_updates": hook.updates}
    return {"vertices": v, "faces": f, "mesh": mesh, "metrics": metrics, "measured": measured,
            "params": dict(params)}


def level_residuals(levels: list[dict], sim: dict, n_angles: int = 360) -> dict:
    """Radial residual (mm) of the simulated drape's sections against the measured Fourier curves.

    Where the folds (nodes) fall is random, so the simulated drape is first turned about the pedestal
    axis by the angle that minimises the residual over all levels (as the fit's aligned objective does);
    ``rotation_deg`` reports it and the points are returned turned by it. Per measured level: the simulated
    section's points (N, 3), the residual of each point r_sim - R_measured, and its RMS. The same slicer
    serves both drapes (DESIGN §1).
    """
    sections = need("scanner_io.sections", "slice_mesh", what="Slicing sections")
    mesh = sim.get("mesh")
    if mesh is None:
        import trimesh  # noqa: PLC0415

        mesh = trimesh.Trimesh(sim["vertices"], sim["faces"], process=False)
    cut = [sections.slice_mesh(mesh, level["z_m"]) for level in levels]
    theta = np.arange(n_angles) * 2 * np.pi / n_angles
    cost = np.zeros(n_angles)
    for level, sec in zip(levels, cut):
        if len(sec.phi):
            cost += np.mean(_residuals_turned(level, np.asarray(sec.phi), np.asarray(sec.r), theta) ** 2, axis=0)
    best = float(theta[int(np.argmin(cost))]) if cost.any() else 0.0
    out = []
    for level, sec in zip(levels, cut):
        if len(sec.phi) == 0:
            out.append({"z_m": level["z_m"], "rms_mm": float("nan"), "points": np.zeros((0, 3)),
                        "residual_mm": np.zeros(0)})
            continue
        phi, r = np.asarray(sec.phi), np.asarray(sec.r)
        res_mm = 1000.0 * _residuals_turned(level, phi, r, np.array([best]))[:, 0]
        pts = np.column_stack([r * np.cos(phi + best), r * np.sin(phi + best), np.full(len(phi), level["z_m"])])
        out.append({"z_m": level["z_m"], "rms_mm": float(np.sqrt(np.mean(res_mm ** 2))), "points": pts,
                    "residual_mm": res_mm})
    return {"levels": out, "rotation_deg": float(np.degrees(best))}


def _residuals_turned(level: dict, phi: np.ndarray, r: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(N, T) residuals r(phi) - R_measured(phi + theta): the simulated section turned by each theta."""
    a, b = np.asarray(level["a"], float), np.asarray(level["b"], float)
    i = np.arange(1, len(a))
    ang = np.outer(phi, i)  # (N, n)
    c, s = np.cos(ang), np.sin(ang)
    # R(phi + t) = a0/2 + sum a_i cos(i phi + i t) + b_i sin(i phi + i t), expanded in cos/sin(i t)
    ct, st = np.cos(np.outer(i, theta)), np.sin(np.outer(i, theta))  # (n, T)
    a_t = a[1:, None] * ct + b[1:, None] * st  # coefficient of cos(i phi)
    b_t = b[1:, None] * ct - a[1:, None] * st  # coefficient of sin(i phi)
    return r[:, None] - (a[0] / 2 + c @ a_t + s @ b_t)
