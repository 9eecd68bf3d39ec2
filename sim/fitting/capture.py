"""Measuring drapes for fitting: every drape (measured or simulated) is sliced at the SAME absolute levels.

The expert database and the fit compare Fourier coefficients level by level (Eq. 9), so a measured and a
simulated drape must be cut at the same heights. We use a fixed set of absolute heights (``FIT_LEVELS_Z_M``,
from 5 mm to 55 mm below the pedestal top) rather than levels spaced down to each drape's own lowest point,
which would put the same level name at different heights on a stiff and a limp fabric.

A stiff drape ends above the lower levels. Below its hem the drape is continued by the hem curtain (the hem
dropped vertically, :func:`scanner_io.sections.add_hem_curtain`), so those levels are the outline of the
hem: still closed curves, and the same definition for a measured and a simulated mesh. The curtain does not
change the shadow, so DC and node count are those of the drape.

The Fourier order is fixed (``FIT_ORDER``) so that every stored drape has the same coefficient vector.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from scanner_io.errors import InputError

FIT_LEVELS_Z_M = (-0.005, -0.015, -0.025, -0.035, -0.045, -0.055)
FIT_ORDER = 20
_CURTAIN_MARGIN_M = 0.005


def measure_at_levels(mesh, meta, levels_z_m: Sequence[float] = FIT_LEVELS_Z_M, order: int = FIT_ORDER,
                      name: str = "mesh", check: bool = True) -> dict:
    """Measure one drape mesh at fixed absolute levels. Returns a capture dict (``workbench measure``
    fields used by fitting: ``name``, ``dc_percent``, ``nodes``, ``levels`` [{"z_m", "a", "b"}])."""
    from scanner_io.measure import analyse_mesh
    from scanner_io.meshio import check_drape_mesh
    from scanner_io.sections import add_hem_curtain

    levels = np.asarray(levels_z_m, dtype=float)
    if levels.ndim != 1 or len(levels) < 2:
        raise InputError("fitting needs at least 2 levels")
    if check:
        check_drape_mesh(mesh, meta, name=name)
    bottom = min(float(levels.min()), float(np.asarray(mesh.vertices)[:, 2].min())) - _CURTAIN_MARGIN_M
    extended = add_hem_curtain(mesh, bottom=bottom)
    analysis = analyse_mesh(extended, meta, levels=levels, order=order, check=False, name=name)
    # DC from the original mesh's shadow equals the extended one's (a vertical curtain has no shadow of its own)
    return {"name": name, "dc_percent": float(analysis.dc_percent), "nodes": int(len(analysis.nodes)),
            "drape_height_mm": 1000.0 * float(-np.asarray(mesh.vertices)[:, 2].min()),
            "levels": [{"z_m": float(z), "a": s.a.tolist(), "b": s.b.tolist()}
                       for z, s in zip(levels, analysis.series)]}


def sections_surface_mesh(sections, meta, name: str = "sections"):
    """The drape surface through a scan's sections (Bezier + Catmull-Rom, ``scanner_io.surface``), as a
    mesh, so that a scan folder is fitted like a mesh: measured at the fit levels, which are not the
    scan's. On the demo drape's 6-level virtual scan the fit-level mean radii come within 0.8 mm of the
    demo mesh's own (coefficient rms 0.17 mm; docs/audit_session13.md)."""
    from scanner_io.measure import analyse_sections

    return analyse_sections(None, sections, meta, name=name).surface.to_trimesh()


def check_capture(capture: dict, name: str = "capture") -> dict:
    """Validate a capture dict from JSON (``workbench measure`` output): at least 2 finite levels below the
    pedestal top, a DC and a node count. Raises InputError naming the problem."""
    levels = capture.get("levels")
    if not isinstance(levels, list) or len(levels) == 0:
        raise InputError(f"{name}: no levels; a capture needs per-level Fourier coefficients 'levels'")
    if len(levels) < 2:
        raise InputError(f"{name}: only one level (z = {levels[0].get('z_m')} m); fitting needs at least 2 levels "
                         "to compare the drape's shape, re-measure with more levels")
    for k, level in enumerate(levels):
        try:
            z = float(level["z_m"])
            a = np.asarray(level["a"], dtype=float)
            b = np.asarray(level["b"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{name}: level {k} needs numeric 'z_m', 'a' and 'b'") from None
        if not np.all(np.isfinite(a)) or not np.all(np.isfinite(b)) or not np.isfinite(z):
            raise InputError(f"{name}: level {k} (z = {z} m) has NaN or infinite Fourier coefficients: the section "
                             "is empty or broken; re-measure or drop that level")
        if z >= 0:
            raise InputError(f"{name}: level {k} is at z = {z} m, but levels must lie below the pedestal top (z < 0)")
        if a.shape != b.shape or a.ndim != 1 or len(a) < 2:
            raise InputError(f"{name}: level {k}: 'a' and 'b' must be equal-length lists of at least 2 coefficients")
        if not a[0] > 0:
            raise InputError(f"{name}: level {k} has a non-positive mean radius a0/2 = {a[0] / 2} m")
    for key in ("dc_percent", "nodes"):
        value = capture.get(key)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value):
            raise InputError(f"{name}: '{key}' must be a finite number, got {value!r}")
    zs = [float(l["z_m"]) for l in levels]
    if len(set(zs)) != len(zs):
        raise InputError(f"{name}: two levels share a height; levels must be distinct")
    return capture


def same_levels(captures: Sequence[dict]) -> list[float]:
    """The common level heights of several captures (they must agree to 1 µm)."""
    first = [float(l["z_m"]) for l in captures[0]["levels"]]
    for c in captures[1:]:
        zs = [float(l["z_m"]) for l in c["levels"]]
        if len(zs) != len(first) or np.max(np.abs(np.subtract(zs, first))) > 1e-6:
            raise InputError(f"capture {c.get('name')} is measured at other levels than {captures[0].get('name')}; "
                             "all captures of one fabric must share their levels")
    return first
