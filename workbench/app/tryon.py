"""The Try on button: two fabrics' garments settled on the same body (issue #9), off the GUI thread.

The numerics are ``sim.tryon.tryon.run_tryon`` (what ``workbench tryon`` runs); here are only the glue
to the GUI: where each fabric's parameters come from (the current fit, a parameters JSON in the data
folders, the sliders), and a worker process that settles both garments, so that Stop ends it at once (the
settle loop has no cancellation hook) and its progress lines become the job's progress. The worker sends
back plain arrays (:func:`workbench.app.tryon_view.tryon_payload`), not the Warp-backed result.

The GUI's defaults are a small, fast setting (a coarse mesh, few steps: about 3 s of CPU per fabric on
the shared 2-core development machine); ``workbench tryon`` defaults to the full 2 cm mesh and settles to
equilibrium.
"""

from __future__ import annotations

import re
from pathlib import Path

from scanner_io.errors import InputError
from workbench.app.adapters import need
from workbench.app.worker import run_in_worker

GARMENTS = ("a-line", "skirt")  # sim.tryon.garment.GARMENTS, A-line first: its two fabrics part soonest
DEFAULT_GARMENT = "a-line"
DEFAULT_SPACING_M = 0.05  # garment mesh spacing (the CLI's default is 0.02 m)
DEFAULT_LENGTH_M = 0.40  # waist to hem
DEFAULT_MAX_STEPS = 1500  # the garments hang and the two fabrics differ, but are not settled to 1 mm/s

SOURCE_FIT = "Current fit"
SOURCE_SLIDERS = "Sliders"
PARAMS_PREFIX = "JSON: "  # a parameters file from the data folders: "JSON: <folder>/<relative path>"
MAX_PARAM_FILES = 200


def list_param_files(data_dirs) -> dict[str, Path]:
    """Cloth-parameter JSON files under the data folders (the JSON of ``workbench fit`` or its export
    block, what ``workbench tryon --params`` reads), keyed by the label the browser shows and sends back."""
    found: dict[str, Path] = {}
    for root in data_dirs:
        root = Path(root)
        for path in sorted(root.rglob("*.json")):
            rel = path.relative_to(root)
            if any(part.startswith(".") for part in rel.parts) or len(rel.parts) > 4 or not _holds_params(path):
                continue
            found[f"{PARAMS_PREFIX}{root.name or root}/{rel.as_posix()}"] = path
            if len(found) >= MAX_PARAM_FILES:
                return found
    return found


def _holds_params(path: Path) -> bool:
    """A cheap look before listing: small JSON with a ``bending_rigidity`` (scan.json, meta.json are not)."""
    try:
        if path.stat().st_size > 2_000_000:
            return False
        return re.search(r'"bending_rigidity"\s*:', path.read_text(errors="replace")) is not None
    except OSError:
        return False


def params_from_fit(fit: dict | None, work_dir: Path) -> object:
    """ClothParams of the current fit, read the way ``workbench tryon --params FIT.json`` reads them: the
    fit's JSON is written to ``work_dir/tryon-fit.json`` and loaded by the same function."""
    if not fit:
        raise InputError("no fit yet; press Fit first, or choose the sliders or a parameters JSON")
    loader = need("sim.fitting.export", "load_cloth_params", what="Reading fitted parameters")
    from workbench.cli import write_json  # noqa: PLC0415 - the fit command's own JSON writer

    path = Path(work_dir) / "tryon-fit.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(fit, str(path))
    return loader.load_cloth_params(path)


def params_from_sliders(params: dict) -> object:
    from workbench.app.simulation import cloth_params  # noqa: PLC0415

    return cloth_params(params)


def params_from_file(path: Path) -> object:
    loader = need("sim.fitting.export", "load_cloth_params", what="Reading fitted parameters")
    return loader.load_cloth_params(path)


def _tryon_worker(q, cloths: list, garment: str, spacing: float, length: float, max_steps: int, seed: int) -> list:
    """In the worker process: settle ``garment`` once per ClothParams in ``cloths`` on the default body.
    Module level: the spawned process imports it by name."""
    import sys  # noqa: PLC0415

    from sim.solver import InstabilityError, quiet_warp  # noqa: PLC0415

    quiet_warp()
    from sim.tryon.tryon import run_tryon  # noqa: PLC0415
    from workbench.app.tryon_view import tryon_payload  # noqa: PLC0415

    out = []
    for k, params in enumerate(cloths):
        sys.stderr.write(f"tryon: fabric {k + 1} of {len(cloths)}: c = {params.bending_length * 1e3:.1f} mm\n")
        try:
            result = run_tryon(params, garment=garment, spacing=spacing, length=length, seed=seed,
                               max_steps=max_steps, progress=True)
        except InstabilityError as exc:
            raise InputError(f"fabric {k + 1}: {exc}") from None
        except ValueError as exc:  # a garment that cannot be cut for this body (as the CLI reports it)
            raise InputError(str(exc)) from None
        out.append(tryon_payload(result))
    return out


def run_tryon_pair(cloths: list, ctx, garment: str = DEFAULT_GARMENT, spacing: float = DEFAULT_SPACING_M,
                   length: float = DEFAULT_LENGTH_M, max_steps: int = DEFAULT_MAX_STEPS, seed: int = 0) -> list:
    """Settle ``garment`` for each ClothParams of ``cloths`` in a worker process (Stop terminates it);
    returns one :func:`tryon_payload` dict per fabric."""
    need("sim.tryon.tryon", "run_tryon", what="Virtual fitting (sim.tryon)")
    if garment not in GARMENTS:
        raise InputError(f"unknown garment '{garment}' (have: {', '.join(GARMENTS)})")
    if not (0.02 <= spacing <= 0.1):
        raise InputError(f"mesh spacing must be 2-10 cm, got {spacing * 100:.1f} cm")
    if int(max_steps) < 2:
        raise InputError("Try on needs at least 2 steps")
    n = len(cloths)
    state = {"fabric": 0, "within": 0.0}

    def on_message(kind, payload):
        if kind != "line":
            return
        m = re.match(r"tryon: fabric (\d+) of", payload)
        if m:
            state["fabric"], state["within"] = int(m.group(1)) - 1, 0.0
        steps = re.match(r"tryon: (\d+) steps", payload)
        if steps:  # never backwards: a garment settled in two stages counts past its per-stage budget
            state["within"] = max(state["within"], min(int(steps.group(1)) / max(int(max_steps), 1), 1.0))
        ctx.progress(0.05 + 0.9 * (state["fabric"] + state["within"]) / n, payload.removeprefix("tryon: "))

    ctx.progress(0.02, f"settling {n} garments ({garment}, {spacing * 100:.0f} cm mesh, {int(max_steps)} steps)")
    return run_in_worker(_tryon_worker, (list(cloths), garment, float(spacing), float(length), int(max_steps),
                                         int(seed)), ctx, on_message, name="workbench-tryon")


def describe(payload: dict) -> str:
    """One line of the panel: the fabric and the measurable drape (hem circumference, nodes)."""
    nodes = payload["hem_nodes"] if payload["hem_nodes"] is not None else "?"
    return (f"{payload['source']}: c = {payload['bending_length_mm']:.1f} mm → hem "
            f"**{payload['hem_circumference_mm']:.0f} mm**, **{nodes}** nodes, {payload['vertices']} vertices, "
            f"{payload['steps']} steps{'' if payload['converged'] else ' (not settled)'}")


__all__ = ["GARMENTS", "list_param_files", "params_from_fit", "params_from_sliders", "params_from_file",
           "run_tryon_pair", "describe"]
