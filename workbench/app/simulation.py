"""Glue between the Simulate/Fit controls and the cloth simulator (``sim``), plus measured-vs-simulated
residuals. GUI-free: the controller calls these on its job thread.
"""

from __future__ import annotations

import time

import numpy as np

from scanner_io.errors import InputError
from workbench.app.adapters import Cancelled, need

LIVE_EVERY_S = 0.04  # the sliders' own simulation: the browser shows ~10-25 cloth updates/s (docs/gui.md)


def cloth_params(params: dict):
    """:class:`sim.params.ClothParams` from the slider values (SI: bending length in m, density kg/m2)."""
    mod = need("sim.params", "ClothParams", what="The cloth simulator's parameters")
    return mod.ClothParams.from_bending_length(
        params["bending_length_m"], areal_density=params["areal_density_kg_m2"],
        bending_ratio=params["anisotropy"], bending_axis_deg=params["axis_deg"])


class LiveCloth:
    """A :func:`sim.solver.solve` callback that streams one cloth of the batch while it settles.

    At most once per ``every_s`` of wall time it copies that cloth's positions (the only copy it makes),
    turns them into the cloth's mesh and hands ``{"vertices", "faces", "step", "final": False, "label",
    "settled"}`` to ``send``; the checks in between cost a clock read. Once the shown cloth has converged
    (or failed) it is sent once more, unthrottled and marked ``settled``, and then not again in that batch
    (it no longer moves). ``stop()`` returning True makes it return False, which cancels the solve
    (:class:`sim.solver.SolveCancelled`). ``cloth``: which cloth of the batch to show (the fit's first
    cloth is the centre of its star, seed 0: the current estimate).
    """

    def __init__(self, send, every_s: float = 0.1, cloth: int = 0, stop=None, describe=None):
        self.send, self.every_s, self.cloth, self.stop, self.describe = send, every_s, cloth, stop, describe
        self._last = -float("inf")
        self._frozen_sent = None  # the batch (model) whose shown cloth was last sent frozen
        self.updates = 0

    def __call__(self, progress) -> bool:
        if self.stop is not None and self.stop():
            return False
        model = progress.model
        if progress.cloth_ids is not None:  # the batch is spread over threads (sim.batch): is the shown cloth here?
            here = np.flatnonzero(progress.cloth_ids == self.cloth)
            if here.size == 0:
                return True
            b = int(here[0])
        else:
            b = min(self.cloth, model.n_cloths - 1)
        frozen = bool(progress.converged[b] or progress.failed[b])
        if frozen and self._frozen_sent is model:
            return True  # it no longer moves and the view has its final state: nothing to resend
        now = time.monotonic()
        if now - self._last >= self.every_s or frozen:
            self._last = now
            from sim.mesh import grid_mesh  # noqa: PLC0415

            if frozen:
                self._frozen_sent = model
            v, f = grid_mesh(model.grid, progress.positions(b), 0.5 * model.params[b].sample_diameter)
            label = self.describe(progress, b) if self.describe else f"settling, step {progress.steps}"
            self.send({"vertices": v, "faces": f, "step": int(progress.steps), "final": False, "label": label,
                       "settled": frozen})
            self.updates += 1
        return True


def settling_progress(ctx, max_steps: int, speed_tol: float, share: float = 0.85):
    """A solve callback reporting the settling as job progress: the speed falls roughly exponentially to the
    tolerance, so the bar shows the larger of the steps done and the speed's way down."""

    def report(progress) -> None:
        speed = float(np.max(progress.speed))
        by_speed = np.clip(np.log(max(speed, 1e-12) / 0.5) / np.log(speed_tol / 0.5), 0, 0.95)
        ctx.progress(max(progress.steps / max_steps, by_speed) * share,
                     f"settling: {progress.steps} steps, max speed {speed * 1000:.2f} mm/s")
    return report


def simulate_drape(params: dict, ctx, seed: int = 0, label: str = "settling") -> dict:
    """Simulate a Cusick drape to equilibrium (the ``workbench simulate`` path: same builder, solver, mesh
    and measurement), streaming the settling cloth as ``sim`` events (``label`` names it in the view). Stop
    cancels at the next check.

    Returns ``{"vertices", "faces", "mesh", "metrics": {"dc_percent", "nodes", "converged", "steps",
    "seconds"}, "params"}``.
    """
    builder = need("sim.builder", "build_drape_model", what="The cloth simulator")
    solver = need("sim.solver", "solve", "InstabilityError", "SolveCancelled", what="The cloth simulator")
    drape = need("sim.drape", "DEFAULT_MAX_STEPS", "DEFAULT_SPEED_TOL", "sample_meta", what="The cloth simulator")
    sim_mesh = need("sim.mesh", "grid_mesh", what="The cloth simulator")
    measure = need("scanner_io.measure", "measure_mesh", what="Measuring drapes")
    p = cloth_params(params)
    ctx.progress(0.02, "building the cloth")
    t0 = time.perf_counter()
    model, init = builder.build_drape_model([p], [seed], device="cpu")
    report = settling_progress(ctx, drape.DEFAULT_MAX_STEPS, drape.DEFAULT_SPEED_TOL)
    live = LiveCloth(lambda payload: ctx.emit("sim", payload), every_s=LIVE_EVERY_S, stop=lambda: ctx.stopped,
                     describe=lambda progress, b: f"{label}, step {progress.steps}")

    def on_check(progress) -> bool:
        report(progress)
        return live(progress)
    try:
        res = solver.solve(model, init, max_steps=drape.DEFAULT_MAX_STEPS, check_every=200,
                           speed_tol=drape.DEFAULT_SPEED_TOL, callback=on_check)
    except solver.SolveCancelled:
        raise Cancelled() from None
    except solver.InstabilityError as exc:
        raise InputError(f"the simulation diverged for these parameters: {exc}") from None
    v, f = sim_mesh.grid_mesh(model.grid, res.positions[0], 0.5 * p.sample_diameter)
    import trimesh  # noqa: PLC0415

    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    ctx.progress(0.9, "measuring the simulated drape")
    measured = measure.measure_mesh(mesh, drape.sample_meta(p), name=f"sim_seed{seed}")
    metrics = {"dc_percent": measured["dc_percent"], "nodes": measured["nodes"],
               "converged": bool(res.converged[0]), "steps": int(res.steps[0]),
               "seconds": time.perf_counter() - t0, "live_updates": live.updates}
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
