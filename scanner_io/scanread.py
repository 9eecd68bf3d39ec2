"""Reading a processed scan folder as a sample set of one capture (sections, no mesh).

The scan folder layout is in :mod:`scanner_io.scanfolder`; ``sections.npz`` is written by
:func:`scanner_io.pipeline.write_sections`: ``z_m`` (L,) and ``L{k:02d}_xy`` (N, 2) metres per level k.
The sample description comes from ``scan.json``'s ``sample`` object (fields as ``meta.json``).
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
        raise InputError(f"{path}: scan folder without {sf.SECTIONS_NPZ}; process the scan first "
                         f"(workbench scan ... finishes by processing it)")
    try:
        with np.load(npz, allow_pickle=False) as data:
            z = np.asarray(data["z_m"], dtype=float)
            xys = [np.asarray(data[f"L{k:02d}_xy"], dtype=float) for k in range(len(z))]
    except KeyError as exc:
        raise InputError(f"{npz}: missing array {exc} (expected z_m and L00_xy, L01_xy, ...)") from None
    except Exception as exc:
        raise InputError(f"cannot read {npz}: {type(exc).__name__}: {exc}") from None
    sections = []
    for zk, xy in zip(z, xys):
        if zk >= 0 or len(xy) < 20:
            continue  # the pipeline leaves such levels out of the surface too
        sections.append(Section.from_polar(float(zk), np.arctan2(xy[:, 1], xy[:, 0]), np.hypot(xy[:, 0], xy[:, 1])))
    if len(sections) < 2:
        raise InputError(f"{npz}: fewer than two usable levels (need >= 20 points below the pedestal top)")
    name = str((record.get("sample") or {}).get("name") or path.resolve().name)
    return SampleSet([Capture(name=name, sections=sections)], meta, str(path))
