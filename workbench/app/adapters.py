"""Small adapters from the controller to the rest of the pipeline (GUI-free, no viser import).

Each function is a few lines around one public API of another part (scanner_io, sim, workbench.runner,
workbench.catalogue). When that part has not been built yet, the function raises :class:`Unavailable` with
a message naming what is missing, and the GUI shows it as a notification instead of faking a result.
"""

from __future__ import annotations

import importlib
import importlib.util
import io
from pathlib import Path

import numpy as np

from scanner_io.errors import InputError

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb")
CAMERA_COLOURS = ((230, 60, 60), (60, 170, 60), (50, 60, 225), (220, 170, 30))  # cameras 0..3
MAX_LISTED = 400


class Cancelled(Exception):
    """Stop was pressed: the job ends cleanly at its next progress call."""


class Unavailable(Exception):
    """A capability another engineer has not built yet (or that is missing from this install)."""


def need(module: str, *names: str, what: str):
    """Import ``module`` (and check ``names`` on it) or raise :class:`Unavailable` saying ``what`` is not built.

    Only a *missing* module counts as unavailable; a module that exists but fails to import is a bug and
    its exception propagates, so it is not disguised as "not built yet".
    """
    try:
        spec = importlib.util.find_spec(module)
    except ModuleNotFoundError:
        spec = None
    if spec is None:
        raise Unavailable(f"{what} is not built yet (needs {module})")
    mod = importlib.import_module(module)
    missing = [n for n in names if not hasattr(mod, n)]
    if missing:
        raise Unavailable(f"{what} is not built yet (needs {module}.{', '.join(missing)})")
    return mod


def default_params() -> dict:
    """Slider start values: a medium fabric (bending length 3 cm, 0.2 kg/m2, isotropic)."""
    return {"bending_length_m": 0.03, "areal_density_kg_m2": 0.2, "anisotropy": 1.0, "axis_deg": 0.0}


# ------------------------------------------------------------------------------------------- files
def list_inputs(data_dirs) -> dict[str, Path]:
    """Every openable INPUT under the data folders (mesh files, ``*.npz`` sets, sample-set and scan folders).

    Keys are ``<folder name>/<relative path>``: the browser only ever sends such a key back, never a path.
    """
    found: dict[str, Path] = {}
    for root in data_dirs:
        root = Path(root)
        label = root.name or str(root)
        for path in sorted(root.rglob("*")):
            rel = path.relative_to(root)
            if any(part.startswith(".") for part in rel.parts) or len(rel.parts) > 4:
                continue
            is_input = (path.is_file() and path.suffix.lower() in MESH_SUFFIXES + (".npz",)
                        and path.name != "sections.npz") or \
                       (path.is_dir() and ((path / "meta.json").is_file() or (path / "scan.json").is_file()))
            if is_input and not any(parent in found.values() for parent in path.parents if (parent / "scan.json").is_file()):
                found[f"{label}/{rel.as_posix()}"] = path
            if len(found) >= MAX_LISTED:
                return found
    return found


def list_catalogue(catalogue) -> dict[str, Path]:
    """Scans in the SQLite catalogue, keyed by a label the browser shows and sends back."""
    mod = need("workbench.catalogue", what="The scan catalogue")
    if catalogue is None:
        return {}
    with mod.Catalogue(catalogue) as cat:
        return {f"{s.id}: {s.label}": Path(s.path) for s in cat.list_scans()}


# ------------------------------------------------------------------------------------------- measured
def load_measured(path: Path, progress, capture: int = 0) -> dict:
    """Load an INPUT and analyse one of its captures for the views: sections per level with their Fourier
    series, the Bezier surface and the ``measure`` JSON of that capture (``workbench measure`` does all)."""
    meshio = need("scanner_io.meshio", "load_sample_set", "input_warnings", what="Opening meshes and sample sets")
    measure = need("scanner_io.measure", "analyse_mesh", "analyse_sections", "summarise",
                   what="Measuring drapes (DC, nodes, sections)")
    if (Path(path) / "scan.json").is_file():
        need("scanner_io.scanread", "load_scan_folder", what="Reading scan folders (sections of a scan)")
    sample_set = meshio.load_sample_set(path)
    if not 0 <= capture < len(sample_set.captures):
        raise InputError(f"{path.name} has captures 0..{len(sample_set.captures) - 1}, not {capture}")
    cap = sample_set.captures[capture]
    progress(0.3, f"{len(sample_set.captures)} capture(s) loaded; measuring {cap.name}")
    if cap.mesh is not None:
        analysis = measure.analyse_mesh(cap.mesh, sample_set.meta, name=cap.name, check=False)
    else:
        analysis = measure.analyse_sections(None, cap.sections, sample_set.meta, name=cap.name)
    result = analysis.to_dict()
    progress(0.9, "building the views")
    levels = [level_view(sec, ser) for sec, ser in zip(analysis.sections, analysis.series)]
    if (Path(path) / "sections.npz").is_file():
        _camera_points(Path(path) / "sections.npz", levels)
    return {"sample_set": sample_set, "capture": capture, "levels": levels,
            "measurement": {"source": str(path), "captures": [result], "summary": measure.summarise([result]),
                            "warnings": meshio.input_warnings(sample_set)},
            "surface": analysis.surface.to_trimesh(), "mesh": cap.mesh}


def level_view(section, series) -> dict:
    """What the scene draws of one level: points (N, 3), the camera of each point (or None), Fourier a, b."""
    xy = np.asarray(section.xy, float)
    camera = getattr(section, "camera", None)
    return {"z_m": float(section.z), "points": np.column_stack([xy, np.full(len(xy), section.z)]),
            "camera": None if camera is None else np.asarray(camera, int),
            "a": np.asarray(series.a, float), "b": np.asarray(series.b, float)}


def _camera_points(npz: Path, levels: list[dict]) -> None:
    """Replace each scanned level's points by the scan's own, with the camera that saw each point
    (``L{k}_xy`` / ``L{k}_camera`` in sections.npz), so the point clouds can be coloured by camera."""
    with np.load(npz, allow_pickle=False) as data:
        if "z_m" not in data.files:
            return
        by_z = {round(float(z), 6): k for k, z in enumerate(data["z_m"])}
        for level in levels:
            k = by_z.get(round(level["z_m"], 6))
            if k is None or f"L{k:02d}_xy" not in data.files or f"L{k:02d}_camera" not in data.files:
                continue
            xy = np.asarray(data[f"L{k:02d}_xy"], float)
            level["points"] = np.column_stack([xy, np.full(len(xy), level["z_m"])])
            level["camera"] = np.asarray(data[f"L{k:02d}_camera"], int)


def fourier_curve(a, b, z: float, n: int = 180) -> np.ndarray:
    """Closed polyline (n, 3) of R(phi) (Eq. 5) at height z, for drawing over the section points."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    i = np.arange(1, len(a))
    r = a[0] / 2 + np.cos(np.outer(phi, i)) @ a[1:] + np.sin(np.outer(phi, i)) @ b[1:]
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), np.full(n, z)])


def spectrum(a, b) -> np.ndarray:
    """Harmonic amplitudes sqrt(a_i^2 + b_i^2) for i = 1..n (metres)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.hypot(a[1:], b[1:])


# ------------------------------------------------------------------------------------------- rig
def make_rig(kind: str, seed: int = 0, **options):
    """The frame + cameras behind Home/Jog/Laser/Capture: virtual by default, serial when asked."""
    from workbench.app.rig import RigAdapter  # noqa: PLC0415 - keeps this module import-light

    return RigAdapter.create(kind, seed=seed, **options)


def calibrate(rig, progress) -> dict:
    """Detect the calibration quad in every camera and fit the homographies (paper Eq. 1-4)."""
    return rig.calibrate(progress)


def scan(rig, out: Path, levels, ctx, seed: int = 0, on_frames=None, catalogue=None) -> Path:
    """Scan every level into the scan folder ``out`` with the scan runner (progress and Stop honoured);
    ``on_frames`` receives each level's laser-on frames as they are taken (the live view); the scan is
    recorded in ``catalogue`` (SQLite path) when given."""
    return rig.scan(out, levels, ctx, seed=seed, on_frames=on_frames, catalogue=catalogue)


# ------------------------------------------------------------------------------------------- sim
def simulate(params: dict, ctx, seed: int = 0) -> dict:
    """Simulate a Cusick drape for ``params``, streaming intermediate meshes as ``sim`` events."""
    from workbench.app.simulation import simulate_drape  # noqa: PLC0415

    return simulate_drape(params, ctx, seed=seed)


def residuals(levels: list[dict], sim: dict) -> dict:
    """Per-level radial residuals (measured Fourier curve minus simulated section) in mm."""
    from workbench.app.simulation import level_residuals  # noqa: PLC0415

    return level_residuals(levels, sim)


def fit(source, params: dict, ctx, on_iteration, seed: int = 0, extra_args=()) -> dict:
    """Fit the simulation parameters to the measured drape at ``source`` (the fit dict, DESIGN §5), then
    simulate the fitted parameters (``result["sim"]``) for the side-by-side view."""
    from workbench.app.fitting import fitted_simulation, run_fit  # noqa: PLC0415

    result = run_fit(source, ctx, on_iteration, seed=seed, extra_args=extra_args)
    result["sim"] = fitted_simulation(result, params, ctx, seed=seed)
    return result


def command_input(source, measurement, work_dir):
    """What to pass to ``workbench fit``/``discover`` for the opened drape (a scan: its measure JSON)."""
    from workbench.app.fitting import command_input as _command_input  # noqa: PLC0415

    return _command_input(source, measurement, work_dir)


def discover(source, ctx, seed: int = 0, extra_args=()) -> dict:
    """Model discovery: which named cause explains the residual (the discover CLI's result dict)."""
    from workbench.app.fitting import run_discover  # noqa: PLC0415

    return run_discover(source, ctx, seed=seed, extra_args=extra_args)


# ------------------------------------------------------------------------------------------- export
def export(session, params: dict, what: str) -> tuple[str, bytes]:
    """(file name, bytes) of ``params`` JSON, the ``surface`` mesh (PLY) or a JSON ``report``."""
    stem = (Path(session.name).stem if session.name else "workbench").replace(" ", "_")
    if what == "params":
        body = {"params": session.fit["params"] if session.fit else params,
                "fitted": session.fit is not None, "source": session.name,
                "model": session.fit.get("model") if session.fit else None,
                "quality": session.fit.get("quality") if session.fit else None,
                "simulator": session.fit.get("export") if session.fit else None}  # workbench fit's block
        return f"{stem}-params.json", _json_bytes(body)
    if what == "surface":
        mesh = session.surface if session.surface is not None else None
        if mesh is None:
            raise InputError("no surface to export: open or scan a drape first (and the surface must be built)")
        buffer = io.BytesIO()
        mesh.export(buffer, file_type="ply")
        return f"{stem}-surface.ply", buffer.getvalue()
    if what == "report":
        if session.measurement is None and session.sim is None:
            raise InputError("nothing to report yet: open, scan or simulate a drape first")
        body = {"source": session.name, "measure": session.measurement, "fit": session.fit,
                "discover": session.discover,
                "simulation": None if session.sim is None else {"metrics": session.sim["metrics"],
                                                                "params": session.sim.get("params")},
                "dc_history": [{"label": k, "dc_percent": v} for k, v in session.dc_history]}
        return f"{stem}-report.json", _json_bytes(body)
    raise InputError(f"unknown export '{what}': use params, surface or report")


def _json_bytes(obj) -> bytes:
    from workbench.cli import json_text  # noqa: PLC0415 - same JSON rules as the CLI

    return (json_text(obj) + "\n").encode()
