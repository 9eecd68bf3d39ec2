"""The Fit and Discover buttons: ``workbench fit`` / ``workbench discover`` in a worker process
(:mod:`workbench.app.worker`), so that Stop ends them at once and the button runs exactly the headless
command (for a scan folder on its ``workbench measure`` JSON, as those commands ask). During the fit, the
worker streams the candidate cloth being settled (the solver's callback, throttled) and each candidate's D
as it is scored. After the fit, the fitted parameters are simulated in this process with the live cloth
view, so the technician sees the fitted drape settle next to the measured one.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from scanner_io.errors import InputError
from workbench.app.adapters import need
from workbench.app.worker import run_command, run_in_worker


def command_input(source: Path, measurement: dict | None, work_dir: Path) -> Path:
    """The INPUT to hand to ``workbench fit``/``discover``: the file itself, or for a scan folder (sections,
    no mesh) its ``workbench measure`` JSON, which those commands take instead (written to ``work_dir``)."""
    if source is None:
        raise InputError("open or scan a drape first")
    source = Path(source)
    if not (source / "scan.json").is_file():
        return source
    if measurement is None:
        raise InputError(f"{source}: the scan has not been measured; open it again")
    from workbench.cli import write_json  # noqa: PLC0415 - the measure command's own JSON writer

    out = Path(work_dir) / f"{source.name}-measure.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(measurement, str(out))
    return out


FIT_LIVE_EVERY_S = 0.1  # the fit's live cloth: at most 10 updates/s, each one copy of one cloth


def _fit_worker(q, argv: list[str], every_s: float) -> dict:
    """In the worker process: ``workbench fit ARGV`` (its ``run``) with the live observers, which put the
    settling candidate (``("cloth", payload)``, throttled) and each scored candidate (``("evaluation", ...)``)
    on the queue. Module level: the spawned process imports it by name."""
    from workbench.cli import build_parser  # noqa: PLC0415
    from workbench.commands import fit as fit_command  # noqa: PLC0415
    from workbench.app.simulation import LiveCloth  # noqa: PLC0415

    batches = {"model": None, "n": 0}

    def describe(progress, b: int) -> str:
        if progress.model is not batches["model"]:
            batches["model"], batches["n"] = progress.model, batches["n"] + 1
        p = progress.model.params[b]
        threaded = progress.cloth_ids is not None  # the batch spread over threads (sim.batch): name it by its own order
        cloth, of = (int(progress.cloth_ids[b]), progress.batch_cloths) if threaded else (b, progress.model.n_cloths)
        return (f"fit batch {batches['n']}, cloth {cloth + 1} of {of}: "
                f"c = {p.bending_length * 1000:.1f} mm, ratio {p.bending_ratio:.2f}, step {progress.steps}")

    def send(payload: dict) -> None:
        payload["vertices"] = payload["vertices"].astype(np.float32)  # half the bytes through the pipe
        q.put(("cloth", payload))

    def on_evaluation(e) -> None:
        q.put(("evaluation", {"D": 1e6 * e.j, "bending_length_m": math.exp(e.x[0]),
                              "bending_ratio": math.exp(e.x[1])}))

    args = build_parser().parse_args(argv)
    return fit_command.run(args, solve_callback=LiveCloth(send, every_s=every_s, describe=describe),
                           on_evaluation=on_evaluation)


def run_fit(source: Path, ctx, on_iteration, seed: int = 0, every_s: float = FIT_LIVE_EVERY_S,
            extra_args=()) -> dict:
    """Fit the drape at ``source`` (see :func:`command_input`): ``workbench fit SOURCE --seed S`` in a worker
    process. While it runs, the candidate being settled streams as ``sim`` events (``final`` False, at most
    every ``every_s``) and each scored candidate calls ``on_iteration(i, D, params)`` (D in mm², Eq. 9).
    Stop terminates the worker at once. ``extra_args``: more ``workbench fit`` options (the controller's
    ``fit_args``). Returns the fit dict plus ``"slider_params"`` for the controller."""
    need("workbench.commands.fit", "run", what="Fit (the workbench fit command)")
    need("sim.fitting.fit", "fit_captures", "FitOptions", what="Fit (parameter estimation)")
    if source is None:
        raise InputError("Fit needs a drape opened from a file or scan")
    state = {"batches": 0, "evaluations": 0}

    def on_message(kind, payload):
        if kind == "line":
            state["batches"] += payload.startswith("fit: simulating")
            ctx.progress(0.05 + 0.75 * min(state["batches"] / 5.0, 1.0), payload.removeprefix("fit: "))
        elif kind == "cloth":
            ctx.emit("sim", {**payload, "source": "fit"})
        elif kind == "evaluation":
            params = {"bending_length_m": payload["bending_length_m"], "bending_ratio": payload["bending_ratio"]}
            on_iteration(state["evaluations"], payload["D"], params)
            state["evaluations"] += 1

    argv = ["fit", str(source), "--json", "-", "--seed", str(seed), *extra_args]
    result = run_in_worker(_fit_worker, (argv, every_s), ctx, on_message, name="workbench-fit",
                           latest_only=("cloth",))
    p = result["params"]
    result["slider_params"] = {"bending_length_m": p["bending_length_m"], "anisotropy": p.get("bending_ratio", 1.0),
                               "axis_deg": p.get("bending_axis_deg", 0.0)}
    if p.get("areal_density_kg_m2"):
        result["slider_params"]["areal_density_kg_m2"] = float(p["areal_density_kg_m2"])
    return result


def run_discover(source: Path, ctx, seed: int = 0, extra_args=()) -> dict:
    """``workbench discover SOURCE --seed S [extra_args]`` in a worker process (Stop terminates it)."""
    need("workbench.commands.discover", "run", what="Discover (model discovery)")
    if source is None:
        raise InputError("Discover needs a drape opened from a file or scan")
    lines = {"n": 0}

    def on_line(line: str) -> None:
        lines["n"] += 1
        ctx.progress(min(0.05 + 0.02 * lines["n"], 0.95), line.removeprefix("discover: "))

    return run_command(["discover", str(source), "--json", "-", "--seed", str(seed), *extra_args], ctx, on_line,
                       name="workbench-discover")


def fitted_simulation(result: dict, params: dict, ctx, seed: int = 0) -> dict:
    """Simulate the fitted parameters (live view) for the side-by-side comparison."""
    from workbench.app.simulation import simulate_drape  # noqa: PLC0415

    ctx.progress(0.82, "simulating the fitted parameters")
    merged = {**params, **result["slider_params"]}
    if not math.isfinite(merged["bending_length_m"]):
        raise InputError("the fit returned no finite bending length")
    return simulate_drape(merged, ctx, seed=seed, label="fitted drape settling")


__all__ = ["command_input", "run_fit", "run_discover", "fitted_simulation"]
