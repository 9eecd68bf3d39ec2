"""The Fit button: ``sim.fitting.fit.fit_captures`` in a worker process, so that Stop can end it at once.

The fit runs for minutes and has no cancellation hook of its own, so it runs in a spawned process that
Stop terminates; its progress lines (the fit writes them to stderr) come back through a queue and become
the job's progress. After the fit, the fitted parameters are simulated in this process with the live
cloth view, so the technician sees the fitted drape settle next to the measured one.
"""

from __future__ import annotations

import math
import multiprocessing
import queue
import sys
import traceback
from pathlib import Path

from scanner_io.errors import InputError
from workbench.app.adapters import Cancelled, need


MAX_CAPTURES = 24  # the fit command's default --max-captures


class _QueueWriter:
    """A text stream that forwards whole lines to a queue (the worker's stderr)."""

    def __init__(self, q):
        self.q, self.buffer = q, ""

    def write(self, text: str) -> int:
        self.buffer += text
        while "\n" in self.buffer:
            line, self.buffer = self.buffer.split("\n", 1)
            if line.strip():
                self.q.put(("line", line.strip()))
        return len(text)

    def flush(self) -> None:
        pass


def _worker(source: str, seed: int, q) -> None:
    sys.stderr = _QueueWriter(q)
    try:
        result = _fit(Path(source), seed, q)
        q.put(("result", (result, result.get("params", {}).get("areal_density_kg_m2"))))
    except InputError as exc:
        q.put(("error", str(exc)))
    except BaseException:  # noqa: BLE001 - report any failure to the parent instead of dying silently
        q.put(("bug", traceback.format_exc()))


def _fit(source: Path, seed: int, q) -> dict:
    """Exactly ``workbench fit SOURCE --seed S`` where it applies (a mesh input and the expert database
    present); otherwise the same fit from its default start (no database yet), and for a scan folder
    (sections, no mesh) on the scan's reconstructed surface sliced at the fit levels."""
    from sim.fitting.expert_db import DEFAULT_DATABASE

    scan = (source / "scan.json").is_file()
    if DEFAULT_DATABASE.is_file() and not scan:
        from workbench.cli import build_parser
        from workbench.commands import fit as fit_command

        return fit_command.run(build_parser().parse_args(["fit", str(source), "--json", "-", "--seed", str(seed)]))
    from scanner_io.meshio import load_mesh, load_sample_set
    from sim.fitting.capture import measure_at_levels
    from sim.fitting.fit import FitOptions, fit_captures

    if not scan:
        sys.stderr.write("fit: no expert database yet (workbench db build): starting from the default guess\n")
    sample_set = load_sample_set(source)
    meshes = [(c.name, c.mesh) for c in sample_set.captures if c.mesh is not None]
    if len(meshes) > MAX_CAPTURES:  # evenly spread, as workbench fit --max-captures
        meshes = [meshes[i] for i in sorted({round(i * (len(meshes) - 1) / (MAX_CAPTURES - 1))
                                             for i in range(MAX_CAPTURES)})]
    if scan:
        surface = source / "surface.ply"
        if not surface.is_file():
            raise InputError(f"{source}: the scan has no reconstructed surface.ply to fit")
        meshes = [(sample_set.captures[0].name, load_mesh(surface, sample_set.meta, check=False))]
    captures = []
    for k, (name, mesh) in enumerate(meshes):
        q.put(("measure", (k, len(meshes))))
        captures.append(measure_at_levels(mesh, sample_set.meta, name=name, check=False))
    return fit_captures(captures, sample_set.meta, options=FitOptions(seed=seed, progress=True))


def run_fit(source: Path, ctx, on_iteration, seed: int = 0, timeout_s: float = 3600.0) -> dict:
    """Fit the sample set at ``source``; returns the fit dict plus ``"slider_params"`` for the controller."""
    need("sim.fitting.fit", "fit_captures", "FitOptions", what="Fit (parameter estimation)")
    need("sim.fitting.capture", "measure_at_levels", what="Fit (parameter estimation)")
    if source is None:
        raise InputError("Fit needs a drape opened from a file or scan")
    mp = multiprocessing.get_context("spawn")  # no fork: the server has threads (viser, Warp)
    q = mp.Queue()
    proc = mp.Process(target=_worker, args=(str(source), seed, q), daemon=True, name="workbench-fit")
    proc.start()
    batches = 0
    try:
        while True:
            try:
                kind, payload = q.get(timeout=0.2)
            except queue.Empty:
                ctx.check()  # Stop: the finally below terminates the worker
                if not proc.is_alive():
                    raise RuntimeError(f"the fit worker exited with code {proc.exitcode}") from None
                continue
            if kind == "measure":
                k, n = payload
                ctx.progress(0.02 + 0.13 * k / n, f"measuring capture {k + 1}/{n} at the fit levels")
            elif kind == "line":
                batches += payload.startswith("fit: simulating")
                ctx.progress(0.15 + 0.65 * min(batches / 4.0, 1.0), payload.removeprefix("fit: "))
            elif kind == "error":
                raise InputError(payload)
            elif kind == "bug":
                sys.stderr.write(payload)
                raise RuntimeError(payload.strip().splitlines()[-1])
            elif kind == "result":
                result, density = payload
                break
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join(5)
    for i, e in enumerate(result.get("evaluations", [])):
        on_iteration(i, 1e6 * e["objective_m2"], {"bending_length_m": e["bending_length_m"],
                                                   "bending_ratio": e["bending_ratio"]})
    p = result["params"]
    result["slider_params"] = {"bending_length_m": p["bending_length_m"], "anisotropy": p.get("bending_ratio", 1.0),
                               "axis_deg": p.get("bending_axis_deg", 0.0)}
    if density:
        result["slider_params"]["areal_density_kg_m2"] = float(density)
    return result


def fitted_simulation(result: dict, params: dict, ctx, seed: int = 0) -> dict:
    """Simulate the fitted parameters (live view) for the side-by-side comparison."""
    from workbench.app.simulation import simulate_drape  # noqa: PLC0415

    ctx.progress(0.82, "simulating the fitted parameters")
    merged = {**params, **result["slider_params"]}
    if not math.isfinite(merged["bending_length_m"]):
        raise InputError("the fit returned no finite bending length")
    return simulate_drape(merged, ctx, seed=seed)


__all__ = ["run_fit", "fitted_simulation", "Cancelled"]
