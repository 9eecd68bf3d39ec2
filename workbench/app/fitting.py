"""The Fit and Discover buttons: ``workbench fit`` / ``workbench discover`` in a worker process
(:mod:`workbench.app.worker`), so that Stop ends them at once and the button runs exactly the headless
command. After the fit, the fitted parameters are simulated in this process with the live cloth view,
so the technician sees the fitted drape settle next to the measured one.
"""

from __future__ import annotations

import math
from pathlib import Path

from scanner_io.errors import InputError
from workbench.app.adapters import need
from workbench.app.worker import run_command, run_in_worker


def _scan_fit(q, source: str, seed: int) -> dict:
    """A scan has sections, not a mesh (``workbench fit`` asks for a mesh): fit its reconstructed surface,
    sliced at the database's fit levels, from the database start as the command would."""
    from scanner_io.meshio import load_mesh, load_sample_set
    from sim.fitting.capture import FIT_LEVELS_Z_M, measure_at_levels
    from sim.fitting.expert_db import DEFAULT_DATABASE, ExpertDatabase
    from sim.fitting.fit import FitOptions, fit_captures
    from sim.fitting.start import group_sets

    surface = Path(source) / "surface.ply"
    if not surface.is_file():
        raise InputError(f"{source}: the scan has no reconstructed surface.ply to fit")
    sample_set = load_sample_set(source)
    sets, levels, options = None, list(FIT_LEVELS_Z_M), FitOptions(seed=seed, progress=True)
    if DEFAULT_DATABASE.is_file():
        with ExpertDatabase(DEFAULT_DATABASE) as db:
            db_meta, rows = db.meta(), db.drapes()
        levels = db_meta.get("levels_z_m", levels)
        sets = group_sets(rows)
        options = FitOptions(seed=seed, progress=True, spacing=db_meta.get("spacing_m"),
                             max_steps=db_meta.get("max_steps"))
    q.put(("measure", (0, 1)))
    mesh = load_mesh(surface, sample_set.meta, check=False)
    captures = [measure_at_levels(mesh, sample_set.meta, levels, name=sample_set.captures[0].name, check=False)]
    return fit_captures(captures, sample_set.meta, sets, options)


def run_fit(source: Path, ctx, on_iteration, seed: int = 0) -> dict:
    """Fit the drape at ``source``: ``workbench fit SOURCE --seed S`` in a worker process (a scan folder:
    its reconstructed surface). Returns the fit dict plus ``"slider_params"`` for the controller."""
    need("workbench.commands.fit", "run", what="Fit (the workbench fit command)")
    need("sim.fitting.fit", "fit_captures", "FitOptions", what="Fit (parameter estimation)")
    if source is None:
        raise InputError("Fit needs a drape opened from a file or scan")
    state = {"batches": 0}

    def on_message(kind, payload):
        if kind == "measure":
            k, n = payload
            ctx.progress(0.02 + 0.13 * k / n, f"measuring capture {k + 1}/{n} at the fit levels")
        elif kind == "line":
            state["batches"] += payload.startswith("fit: simulating")
            ctx.progress(0.15 + 0.65 * min(state["batches"] / 5.0, 1.0), payload.removeprefix("fit: "))

    if (Path(source) / "scan.json").is_file():
        result = run_in_worker(_scan_fit, (str(source), seed), ctx, on_message, name="workbench-fit")
    else:
        result = run_command(["fit", str(source), "--json", "-", "--seed", str(seed)], ctx,
                             lambda line: on_message("line", line), name="workbench-fit")
    for i, e in enumerate(result.get("evaluations", [])):
        on_iteration(i, 1e6 * e["objective_m2"], {"bending_length_m": e["bending_length_m"],
                                                   "bending_ratio": e["bending_ratio"]})
    p = result["params"]
    result["slider_params"] = {"bending_length_m": p["bending_length_m"], "anisotropy": p.get("bending_ratio", 1.0),
                               "axis_deg": p.get("bending_axis_deg", 0.0)}
    if p.get("areal_density_kg_m2"):
        result["slider_params"]["areal_density_kg_m2"] = float(p["areal_density_kg_m2"])
    return result


def run_discover(source: Path, ctx, seed: int = 0) -> dict:
    """``workbench discover SOURCE --seed S`` in a worker process (Stop terminates it)."""
    need("workbench.commands.discover", "run", what="Discover (model discovery)")
    if source is None:
        raise InputError("Discover needs a drape opened from a file or scan")
    lines = {"n": 0}

    def on_line(line: str) -> None:
        lines["n"] += 1
        ctx.progress(min(0.05 + 0.02 * lines["n"], 0.95), line.removeprefix("discover: "))

    return run_command(["discover", str(source), "--json", "-", "--seed", str(seed)], ctx, on_line,
                       name="workbench-discover")


def fitted_simulation(result: dict, params: dict, ctx, seed: int = 0) -> dict:
    """Simulate the fitted parameters (live view) for the side-by-side comparison."""
    from workbench.app.simulation import simulate_drape  # noqa: PLC0415

    ctx.progress(0.82, "simulating the fitted parameters")
    merged = {**params, **result["slider_params"]}
    if not math.isfinite(merged["bending_length_m"]):
        raise InputError("the fit returned no finite bending length")
    return simulate_drape(merged, ctx, seed=seed)


__all__ = ["run_fit", "run_discover", "fitted_simulation"]
