"""Reading a processed scan folder as a sample set of one capture (sections, no mesh).

The scan folder layout is in :mod:`scanner_io.scanfolder`; ``sections.npz`` is written by
:func:`scanner_io.pipeline.write_sections`. A processed scan holds the closed outer profiles its Fourier
series were fitted to (``profile_z_m`` (M,), ``profile_phi`` (B,), ``profile_r`` (M, B) m, NaN where no
view saw the level); those are read, so that measuring a scan folder again gives the scan's own sections.
The raw merged stripe points (``z_m``, ``L{k:02d}_xy``) are open arcs below the hem and are only used for
an older scan without profiles. The sample description comes from ``scan.json``'s ``sample`` object
(fields as ``meta.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from scanner_io import scanfolder as sf
from scanner_io.errors import InputError
from scanner_io.meshio import Capture, SampleMeta, SampleSet


def load_scan_folder(path: str | Path, meta: SampleMeta | None = None) -> SampleSet:
    """The scan's sections as one :class:`Capture` (``sections``: list of ``(z, phi, r)`` Section objects).

    Raises ``InputError`` when the scan has not been processed yet (no sections.npz) or is malformed.
    """
    from scanner_io.sections import Section

    path = Path(path)
    try:
        record = json.loads((path / sf.SCAN_JSON).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path / sf.SCAN_JSON}: cannot read the scan record ({exc})") from None
    if meta is None:
        sample = {k: v for k, v in (record.get("sample") or {}).items()
                  if k in ("sample_diameter_m", "pedestal_diameter_m", "areal_density_kg_m2", "warp_angle_deg")
                  and v is not None}
        meta = SampleMeta.from_dict(sample, f"{path / sf.SCAN_JSON} sample")
    npz = path / sf.SECTIONS_NPZ
    if not npz.is_file():
        # the runner's own status says which: captured (--no-process) or interrupted; --resume does both
        status = record.get("status") if isinstance(record, dict) else None
        raise InputError(f"{path}: scan folder without {sf.SECTIONS_NPZ} (status {status}); process the scan "
                         f"first: 'workbench scan --out {path} --resume'")
    try:
        with np.load(npz, allow_pickle=False) as data:
            if "profile_r" in data.files:
                levels = _profile_levels(data)
            else:
                z = np.asarray(data["z_m"], dtype=float)
                levels = []
                for k, zk in enumerate(z):
                    xy = np.asarray(data[f"L{k:02d}_xy"], dtype=float)
                    levels.append((float(zk), np.arctan2(xy[:, 1], xy[:, 0]), np.hypot(xy[:, 0], xy[:, 1])))
    except KeyError as exc:
        raise InputError(f"{npz}: missing array {exc} (expected profile_z_m/profile_phi/profile_r, or z_m and "
                         "L00_xy, L01_xy, ...)") from None
    except Exception as exc:
        raise InputError(f"cannot read {npz}: {type(exc).__name__}: {exc}") from None
    sections = []
    for zk, phi, r in levels:
        if zk >= 0 or len(r) < 20:
            continue  # the pipeline leaves such levels out of the surface too
        sections.append(Section.from_polar(zk, phi, r))
    if len(sections) < 2:
        raise InputError(f"{npz}: fewer than two usable levels (need >= 20 points below the pedestal top)")
    name = str((record.get("sample") or {}).get("name") or path.resolve().name)
    return SampleSet([Capture(name=name, sections=sections)], meta, str(path))


def _profile_levels(data) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(z, phi, r) of each closed profile in a processed scan's sections.npz, without the unseen angles."""
    z = np.asarray(data["profile_z_m"], dtype=float)
    phi = np.asarray(data["profile_phi"], dtype=float)
    r = np.asarray(data["profile_r"], dtype=float)
    if r.shape != (len(z), len(phi)):
        raise InputError(f"sections.npz: profile_r has shape {r.shape}, expected ({len(z)}, {len(phi)})")
    levels = []
    for zk, rk in zip(z, r):
        seen = np.isfinite(rk)
        levels.append((float(zk), phi[seen], rk[seen]))
    return levels
