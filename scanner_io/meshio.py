"""Loading drape meshes and sample sets, and checking that a mesh is a drape in the pedestal frame.

Public API (other parts import these names)::

    from scanner_io.meshio import load_mesh, load_sample_set, SampleSet, Capture, SampleMeta, check_drape_mesh

Inputs (DESIGN §4):

- a mesh file (OBJ, PLY, STL, GLB, anything trimesh reads): a sample set of one capture;
- a sample-set folder: mesh files plus an optional ``meta.json``;
- the shared ``fabric_NN.npz`` format of ../shared/data/cusick_bdp (every capture of one fabric);
- a scan folder (``scan.json`` + ``sections.npz``): see :func:`load_sample_set`; it has no mesh, so its
  captures carry sections instead (``Capture.sections``), measured by ``measure_sections``.

Every mesh is in the pedestal frame, in metres: pedestal top at z = 0, z up, pedestal axis at x = y = 0.
:func:`check_drape_mesh` refuses (``InputError``) a mesh that is plainly not: millimetres, off-centre, top
not at z = 0, empty, NaN, several pieces, non-manifold. It never rescales or moves a mesh silently.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from scanner_io.errors import InputError

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")

# Tolerances of the frame check. A drape hangs from the pedestal top, so its highest point is the pedestal
# top (z = 0) up to the cloth thickness / a simulator's collision margin.
TOP_TOLERANCE_M = 0.005
# The pedestal must be on the axis to within this (the scanner's centring error is ~1 mm).
AXIS_TOLERANCE_M = 0.01


@dataclass
class SampleMeta:
    """Sample description of a sample set (``meta.json``); every field may be missing, with these defaults.

    ``areal_density_assumed`` says that the density is DESIGN §4's default, filled in because the INPUT gave
    none (no meta.json, or one without ``areal_density_kg_m2``): measure reports it so that a reader does not
    take 0.2 kg/m² for a measured value. A density given (or given as null, unknown) is not assumed. Loaders
    make "nothing given" with :meth:`assumed_defaults`; ``SampleMeta()`` in code states its values.
    """

    sample_diameter_m: float = 0.30
    pedestal_diameter_m: float = 0.18
    areal_density_kg_m2: float | None = 0.2
    warp_angle_deg: float = 0.0
    areal_density_assumed: bool = field(default=False, compare=False)

    @classmethod
    def assumed_defaults(cls) -> "SampleMeta":
        """The defaults for an INPUT that states nothing (a mesh file, npz or sections CSV without a meta.json)."""
        return cls.from_dict({}, "defaults")

    @property
    def sample_radius_m(self) -> float:
        return 0.5 * self.sample_diameter_m

    @property
    def pedestal_radius_m(self) -> float:
        return 0.5 * self.pedestal_diameter_m

    @property
    def sample_area_m2(self) -> float:
        return math.pi * self.sample_radius_m ** 2

    @property
    def pedestal_area_m2(self) -> float:
        return math.pi * self.pedestal_radius_m ** 2

    def to_dict(self) -> dict:
        """The meta.json fields, plus ``areal_density_assumed``; :meth:`from_dict` reads it back (a measure
        JSON's ``meta`` is an INPUT of fit and discover)."""
        return {"sample_diameter_m": self.sample_diameter_m, "pedestal_diameter_m": self.pedestal_diameter_m,
                "areal_density_kg_m2": self.areal_density_kg_m2, "warp_angle_deg": self.warp_angle_deg,
                "areal_density_assumed": self.areal_density_assumed}

    @classmethod
    def from_dict(cls, data: dict, source: str = "meta.json") -> "SampleMeta":
        """Validate a meta.json dictionary; unknown keys are refused so that a typo is not ignored."""
        if not isinstance(data, dict):
            raise InputError(f"{source}: expected a JSON object like {{\"sample_diameter_m\": 0.30}}, "
                             f"got {type(data).__name__}")
        known = {"sample_diameter_m", "pedestal_diameter_m", "areal_density_kg_m2", "warp_angle_deg",
                 "areal_density_assumed"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"{source}: unknown field(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        meta = cls()
        for key in ("sample_diameter_m", "pedestal_diameter_m", "warp_angle_deg"):
            if key in data:
                setattr(meta, key, _finite_number(data[key], f"{source}: {key}"))
        if "areal_density_kg_m2" in data:
            value = data["areal_density_kg_m2"]
            meta.areal_density_kg_m2 = None if value is None else _finite_number(value, f"{source}: areal_density_kg_m2")
            if meta.areal_density_kg_m2 is not None and meta.areal_density_kg_m2 <= 0:
                raise InputError(f"{source}: areal_density_kg_m2 must be positive or null, got {value}")
            assumed = data.get("areal_density_assumed", False)
            if not isinstance(assumed, bool):
                raise InputError(f"{source}: areal_density_assumed must be true or false, got {assumed!r}")
            meta.areal_density_assumed = assumed and meta.areal_density_kg_m2 is not None
        else:  # not given: the default density is filled in, and said to be
            meta.areal_density_assumed = True
        if not 0 < meta.pedestal_diameter_m < meta.sample_diameter_m:
            raise InputError(f"{source}: need 0 < pedestal_diameter_m < sample_diameter_m, got "
                             f"{meta.pedestal_diameter_m} and {meta.sample_diameter_m}")
        if meta.sample_diameter_m > 2.0:
            raise InputError(f"{source}: sample_diameter_m = {meta.sample_diameter_m} is not in metres "
                             f"(a Cusick sample is 0.30 m); give diameters in metres")
        return meta


def _finite_number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{what} must be a finite number, got {value!r}")
    return float(value)


@dataclass
class Capture:
    """One drape of a sample set: a mesh (pedestal frame, metres), or, from a scanner, sections only.

    ``sections`` (scan folders) is a list of ``(z, phi, r)`` tuples or :class:`scanner_io.sections.Section`.
    """

    name: str
    mesh: trimesh.Trimesh | None = None
    sections: list | None = None


@dataclass
class SampleSet:
    """Several captures (re-drapes) of one fabric and their common sample description."""

    captures: list[Capture]
    meta: SampleMeta = field(default_factory=SampleMeta)
    source: str = ""

    def __len__(self) -> int:
        return len(self.captures)


def input_warnings(sample_set: "SampleSet") -> list[str]:
    """What a result measured from ``sample_set`` rests on that its INPUT did not say, or said was doubtful:
    an areal density filled in from DESIGN §4's default (the drape's shape fixes only B/w, so the density
    matters to anything that reads B from it), and, for a processed scan folder, the warnings its processing
    recorded in metrics.json (e.g. levels that sample the hem too coarsely for the DC). ``workbench measure``
    prints them and the browser workbench shows them when the input is opened."""
    out = []
    meta = sample_set.meta
    if meta.areal_density_assumed:
        out.append(f"areal_density_kg_m2 {meta.areal_density_kg_m2:g} is assumed (DESIGN's default): "
                   f"{sample_set.source} states no density; state it as areal_density_kg_m2 in meta.json "
                   f"(null if unknown; a scan: --density)")
    metrics = Path(sample_set.source) / "metrics.json"
    if metrics.is_file():
        try:
            scan = json.loads(metrics.read_text()).get("scan") or {}
        except (OSError, ValueError, AttributeError):
            scan = {}
        out += [f"scan: {w}" for w in scan.get("warnings", []) if isinstance(w, str)]
    return out


def read_meta(path: str | Path) -> SampleMeta:
    """Read and validate a ``meta.json`` file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} is not valid JSON ({exc}); expected e.g. "
                         f"{{\"sample_diameter_m\": 0.30, \"pedestal_diameter_m\": 0.18}}") from None
    return SampleMeta.from_dict(data, str(path))


def load_mesh(path: str | Path, meta: SampleMeta | None = None, check: bool = True) -> trimesh.Trimesh:
    """Read one drape mesh file through trimesh (a scene is merged into one mesh) and check it.

    With ``check`` the mesh must be a drape in the pedestal frame (see :func:`check_drape_mesh`).
    Faces are kept as stored; coincident vertices are welded (STL stores every triangle separately).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"mesh file {path} does not exist")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format '{path.suffix}' (use one of {', '.join(MESH_SUFFIXES)})")
    try:
        loaded = trimesh.load(str(path), process=False, force=None)
    except Exception as exc:  # trimesh raises many types for a corrupt file
        raise InputError(f"cannot read mesh {path}: {type(exc).__name__}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        loaded = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{path} holds no triangle mesh (got {type(loaded).__name__}, e.g. a point cloud)")
    if len(loaded.faces) and np.all(np.isfinite(loaded.vertices)):  # NaN is reported by the check below
        # STL (and OBJ/GLB with UV or normal seams) store coincident vertices separately; weld them so
        # that the sheet is one connected piece. Only exact coincidences are merged.
        loaded.merge_vertices(merge_tex=True, merge_norm=True)
    if check:
        check_drape_mesh(loaded, meta or SampleMeta(), name=str(path))
        check_drape_hangs(loaded, name=str(path))
    return loaded


def check_drape_mesh(mesh: trimesh.Trimesh, meta: SampleMeta | None = None, name: str = "mesh") -> None:
    """Raise ``InputError`` if ``mesh`` is not plainly a drape sheet in the pedestal frame, in metres.

    Checked, in order: faces exist; coordinates are finite; the size fits the sample (millimetres are
    caught here); the part lying on the pedestal (near the axis) is at z = 0 and the rest hangs below it;
    the flat top is centred on the pedestal axis; the mesh is one connected sheet without non-manifold
    edges. A real drape is an open surface (its hem is a boundary),
    so an open mesh is expected; a closed (watertight) solid is refused because it is not a fabric sheet.
    """
    meta = meta or SampleMeta()
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces)
    if len(f) == 0 or len(v) < 3:
        raise InputError(f"{name}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name}: {int((~np.isfinite(v)).any(axis=1).sum())} vertices have NaN or infinite "
                         f"coordinates; repair or re-export the mesh")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(f"{name}: faces refer to vertices that do not exist")
    used = v[np.unique(f)]
    r = np.hypot(used[:, 0], used[:, 1])
    r_max, rs = float(r.max()), meta.sample_radius_m
    if r_max > 20 * rs:
        scale = " (looks like millimetres: multiply by 0.001)" if 200 * rs < r_max < 2000 * rs else ""
        raise InputError(f"{name}: the mesh reaches {r_max:.4g} units from the axis, but a {meta.sample_diameter_m:g} m "
                         f"sample reaches at most {rs:g} m; meshes must be in metres{scale}")
    if r_max > 1.5 * rs:
        raise InputError(f"{name}: the mesh reaches {r_max:.3f} m from the pedestal axis, more than the sample radius "
                         f"{rs:.3f} m; is it centred on the pedestal (x = y = 0) and in metres, and is meta.json's "
                         f"sample_diameter_m right?")
    if r_max < 0.5 * meta.pedestal_radius_m:
        raise InputError(f"{name}: the mesh reaches only {r_max:.4g} units from the axis, smaller than the pedestal "
                         f"({meta.pedestal_radius_m:g} m); meshes must be in metres")
    # The pedestal-top plane: where the sample lies on the pedestal, near the axis. Not the highest
    # point: a real fold can turn up above the pedestal plane (fabric 8 of the Cusick data has one).
    near_axis = used[r < 0.5 * meta.pedestal_radius_m]
    if len(near_axis) == 0:
        raise InputError(f"{name}: no part of the mesh lies over the middle of the pedestal; the mesh is not "
                         f"centred on the pedestal axis (x = y = 0) or does not include the sample on the pedestal")
    z_plane = float(np.median(near_axis[:, 2]))
    if abs(z_plane) > TOP_TOLERANCE_M:
        raise InputError(f"{name}: the part on the pedestal lies at z = {z_plane * 1000:.1f} mm, but the pedestal "
                         f"top must be z = 0 (pedestal frame, z up); translate the mesh by {-z_plane:.4f} m in z")
    outer = used[r > 1.1 * meta.pedestal_radius_m]
    if len(outer) and float(np.median(outer[:, 2])) > 0:
        raise InputError(f"{name}: the drape hangs upwards (z up, pedestal top at z = 0, cloth below it); "
                         f"flip the mesh (z -> -z)")
    # Centring: the pedestal is a solid cylinder, so no cloth hangs inside its radius. On all 480 real
    # captures the hanging part (z < -5 mm) stays outside 0.0897 m of the axis (pedestal radius 0.09 m);
    # a mesh off the axis by d puts hanging cloth at about R_pedestal - d.
    hanging = used[used[:, 2] < z_plane - 0.005]
    if len(hanging):
        r_hang = np.hypot(hanging[:, 0], hanging[:, 1])
        if float(r_hang.min()) < meta.pedestal_radius_m - AXIS_TOLERANCE_M:
            cx, cy = _inner_circle_centre(hanging)
            raise InputError(f"{name}: cloth hangs {1000 * (meta.pedestal_radius_m - float(r_hang.min())):.0f} mm "
                             f"inside the pedestal radius, so the mesh is not centred on the pedestal axis "
                             f"(x = y = 0): its pedestal centre looks like ({1000 * cx:.1f}, {1000 * cy:.1f}) mm; "
                             f"translate the mesh by ({-cx:.4f}, {-cy:.4f}, 0) m")
    _check_topology(f, len(v), name)


HANG_MIN_M = 0.005  # a measured drape hangs centimetres; a file whose cloth hangs less is not a drape


def check_drape_hangs(mesh: trimesh.Trimesh, name: str = "mesh") -> None:
    """Raise ``InputError`` if no cloth of a measured drape (a file) hangs 5 mm below the pedestal top.

    A flat sheet (or one sagging a few mm) is not a drape: ``measure`` refused it, but ``fit`` added its hem
    curtain and fitted it (DC 100 %) as if it were one. Only files are checked (load_mesh, load_npz_set):
    a simulated drape early in its settle, or on a short step budget, hangs less and is still measured.
    """
    v = np.asarray(mesh.vertices, dtype=float)
    used = v[np.unique(np.asarray(mesh.faces))] if len(mesh.faces) else v
    if len(used) and float(used[:, 2].min()) > -HANG_MIN_M:
        raise InputError(f"{name}: no cloth hangs more than {1000 * HANG_MIN_M:.0f} mm below the pedestal top "
                         f"(lowest point z = {1000 * float(used[:, 2].min()):.1f} mm); a drape hangs down from the "
                         f"pedestal (pedestal frame: top at z = 0, z up)")


def _inner_circle_centre(points: np.ndarray, bins: int = 72) -> tuple[float, float]:
    """Centre of the circle through the innermost hanging point per angular bin (the pedestal edge the
    cloth hangs from), by an algebraic least-squares circle fit. Only used to suggest a fix."""
    ang = np.arctan2(points[:, 1], points[:, 0])
    k = np.floor((ang + np.pi) / (2 * np.pi) * bins).astype(int) % bins
    r = np.hypot(points[:, 0], points[:, 1])
    order = np.lexsort((r, k))
    first = order[np.concatenate([[True], np.diff(k[order]) != 0])]
    x, y = points[first, 0], points[first, 1]
    a = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, -(x ** 2 + y ** 2), rcond=None)
    return float(-sol[0] / 2), float(-sol[1] / 2)


def _check_topology(faces: np.ndarray, n_vertices: int, name: str) -> None:
    from scanner_io.sections import edge_table

    table = edge_table(faces, n_vertices)
    edges, counts = table.edges, table.counts
    if (counts > 2).any():
        raise InputError(f"{name}: {int((counts > 2).sum())} non-manifold edges (shared by more than two "
                         f"triangles); a fabric sheet has none; repair the mesh")
    if not (counts == 1).any():
        raise InputError(f"{name}: the mesh is closed (no boundary), so it is a solid, not a draped fabric "
                         f"sheet with a hem")
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    adjacency = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    used = np.unique(faces)
    _, labels = connected_components(adjacency, directed=False)
    n_pieces = len(np.unique(labels[used]))
    if n_pieces > 1:
        raise InputError(f"{name}: the mesh has {n_pieces} separate pieces; a drape is one connected sheet "
                         f"(remove stray fragments or measure the pieces separately)")


def mesh_from_arrays(vertices, faces) -> trimesh.Trimesh:
    """A trimesh from arrays, without merging or reordering (float64 vertices)."""
    return trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)


def load_npz_set(path: str | Path, meta: SampleMeta | None = None, check: bool = True) -> SampleSet:
    """Read the shared ``fabric_NN.npz`` format (all captures of one fabric; see ../shared/data/README.md)."""
    path = Path(path)
    if path.is_file() and not zipfile.is_zipfile(path):
        # else numpy tries it as a pickle and advises loading it "unsafely" with allow_pickle=True
        raise InputError(f"{path} is not an npz file (an npz is a zip archive of arrays; this one is truncated or "
                         f"another kind of file)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in ("vertices", "faces", "v_start", "f_start", "names")}
    except KeyError as exc:
        raise InputError(f"{path}: not a fabric npz (missing array {exc}); expected vertices, faces, v_start, "
                         f"f_start, names") from None
    except Exception as exc:
        raise InputError(f"cannot read {path}: {type(exc).__name__}: {exc}") from None
    meta = meta or SampleMeta.assumed_defaults()
    vs, fs, names = arrays["v_start"], arrays["f_start"], arrays["names"]
    if len(vs) != len(fs) or len(vs) != len(names) + 1:
        raise InputError(f"{path}: v_start, f_start and names disagree on the number of captures")
    captures = []
    for k in range(len(names)):
        mesh = mesh_from_arrays(arrays["vertices"][vs[k]:vs[k + 1]], arrays["faces"][fs[k]:fs[k + 1]])
        name = str(names[k])
        if check:
            check_drape_mesh(mesh, meta, name=f"{path.name}:{name}")
            check_drape_hangs(mesh, name=f"{path.name}:{name}")
        captures.append(Capture(name=name, mesh=mesh))
    return SampleSet(captures=captures, meta=meta, source=str(path))


def load_sample_set(path: str | Path, meta: SampleMeta | None = None, check: bool = True) -> SampleSet:
    """Read any measure INPUT as a :class:`SampleSet`.

    - mesh file: one capture (meta from ``meta.json`` beside it if present, else ``meta`` or defaults);
    - ``*.npz`` in the shared format: every capture of one fabric;
    - ``*.csv``: one drape's sections from another scanner (:mod:`scanner_io.sectionscsv`: an angle column and
      one radius column per level, units in the header), a capture with sections and no mesh;
    - folder with ``scan.json``: a scan folder, read by :func:`scanner_io.scanread.load_scan_folder`
      (the hook for the scanner: it yields captures with sections and no mesh);
    - other folder: every mesh file in it (sorted by name) plus ``meta.json``, which must exist (``{}``
      gives the defaults) so that a folder of unknown samples is not measured with guessed sizes.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path} does not exist (expected a mesh file, a sample-set folder, a fabric_NN.npz, "
                         f"a sections CSV or a scan folder)")
    if path.is_dir():
        from scanner_io.scanfolder import is_scan_folder
        if is_scan_folder(path):
            from scanner_io.scanread import load_scan_folder
            return load_scan_folder(path, meta=meta)
        meta_path = path / "meta.json"
        if meta is not None:
            folder_meta = meta
        elif meta_path.exists():
            folder_meta = read_meta(meta_path)
        else:
            raise InputError(f"{path}: a sample-set folder needs a meta.json (write {{}} to use the defaults "
                             f"sample_diameter_m 0.30, pedestal_diameter_m 0.18, areal_density_kg_m2 0.2, "
                             f"warp_angle_deg 0)")
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
        npzs = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() == ".npz")
        if not files and npzs:
            sets = [load_npz_set(p, folder_meta, check) for p in npzs]
            return SampleSet([c for s in sets for c in s.captures], folder_meta, str(path))
        if not files:
            raise InputError(f"{path}: no mesh files ({', '.join(MESH_SUFFIXES)}) in this folder")
        captures = [Capture(p.stem, load_mesh(p, folder_meta, check)) for p in files]
        return SampleSet(captures=captures, meta=folder_meta, source=str(path))
    if path.suffix.lower() == ".csv":  # sections from another scanner (scanner_io.sectionscsv)
        from scanner_io.sectionscsv import read_sections_csv

        meta_path = path.parent / "meta.json"
        file_meta = meta or (read_meta(meta_path) if meta_path.exists() else SampleMeta.assumed_defaults())
        return SampleSet([Capture(path.stem, sections=read_sections_csv(path))], file_meta, str(path))
    if path.suffix.lower() == ".npz":
        meta_path = path.parent / "meta.json"
        return load_npz_set(path, read_meta(meta_path) if meta is None and meta_path.exists() else meta, check)
    meta_path = path.parent / "meta.json"
    file_meta = meta or (read_meta(meta_path) if meta_path.exists() else SampleMeta.assumed_defaults())
    return SampleSet([Capture(path.stem, load_mesh(path, file_meta, check))], file_meta, str(path))
