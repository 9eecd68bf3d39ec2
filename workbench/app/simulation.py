"""Glue between the Simulate/Fit controls and the cloth simulator (``sim``), plus measured-vs-simulated
residuals. GUI-free: the controller calls these on its job thread.
"""

from __future__ import annotations

import numpy as np

from workbench.app.adapters import need


def cloth_params(params: dict):
    """:class:`sim.params.ClothParams` from the slider values (SI: bending length in m, density kg/m2)."""
    mod = need("sim.params", "ClothParams", what="The cloth simulator's parameters")
    return mod.ClothParams.from_bending_length(
        params["bending_length_m"], areal_density=params["areal_density_kg_m2"],
        bending_ratio=params["anisotropy"], bending_axis_deg=params["axis_deg"])


def simulate_drape(params: dict, ctx, seed: int = 0) -> dict:
    """Simulate a Cusick drape to equilibrium; intermediate meshes go out as ``sim`` events (live view).

    Returns ``{"vertices", "faces", "metrics": {"dc_percent", "nodes", "converged", "steps", "seconds"},
    "params"}``. Stop cancels between solver chunks.
    """
    drape = need("sim.drape", "simulate_drape", what="The cloth simulator's drape function")
    p = cloth_params(params)
    ctx.progress(0.02, "building the cloth")

    def live(vertices, faces, step, fraction):
        ctx.emit("sim", {"vertices": vertices, "faces": faces, "step": step, "final": False})
        ctx.progress(fraction, f"settling (step {step})")

    result = drape.simulate_drape(p, seed=seed, callback=live)
    mesh = result["mesh"]
    metrics = {k: result.get(k) for k in ("dc_percent", "nodes", "converged", "steps", "seconds")}
    return {"vertices": np.asarray(mesh.vertices), "faces": np.asarray(mesh.faces), "mesh": mesh,
            "metrics": metrics, "params": dict(params)}


def level_residuals(levels: list[dict], sim: dict) -> dict:
    """Radial residual (mm) of the simulated drape's sections against the measured Fourier curves.

    Per measured level: the simulated section's points (N, 3), the residual of each point
    r_sim(phi) - R_measured(phi), and its RMS. The same slicer serves both drapes (DESIGN §1).
    """
    sections = need("scanner_io.sections", "slice_mesh", what="Slicing sections")
    fourier = need("scanner_io.fourier", "FourierSeries", what="Fourier series")
    mesh = sim.get("mesh")
    if mesh is None:
        import trimesh  # noqa: PLC0415

        mesh = trimesh.Trimesh(sim["vertices"], sim["faces"], process=False)
    out = []
    for level in levels:
        sec = sections.slice_mesh(mesh, level["z_m"])
        if len(sec.phi) == 0:
            out.append({"z_m": level["z_m"], "rms_mm": float("nan"), "points": np.zeros((0, 3)),
                        "residual_mm": np.zeros(0)})
            continue
        measured = fourier.FourierSeries(np.asarray(level["a"]), np.asarray(level["b"]))
        res_mm = 1000.0 * (np.asarray(sec.r) - measured(np.asarray(sec.phi)))
        pts = np.column_stack([np.asarray(sec.xy), np.full(len(sec.phi), level["z_m"])])
        out.append({"z_m": level["z_m"], "rms_mm": float(np.sqrt(np.mean(res_mm ** 2))), "points": pts,
                    "residual_mm": res_mm})
    return {"levels": out}
