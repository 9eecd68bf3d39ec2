"""Where the sample was laid on the pedestal, read from the draped mesh alone (no simulation).

Why this works without a model: the fabric on the pedestal top covers the whole pedestal disk whatever the
offset, so its area moment about the pedestal axis is zero; what hangs over the edge at azimuth phi is the
flat annulus between the pedestal rim and the hem, whose hem lies at R_s + d cos(phi - alpha) for a sample of
radius R_s laid with its centre at d e^{i alpha}. Fabric is nearly inextensible and hangs roughly along its
radii, so the hanging area per radian is (R(phi)^2 - R_p^2) / 2 ~ const + R_s d cos(phi - alpha), and the
first azimuthal moment of the hanging area

    S_1 = sum over hanging faces of area x e^{i phi}  =  pi R_s d e^{i alpha}

gives the offset directly: w = S_1 / (pi R_s). R_s is taken from the mesh's own area (pi R_s^2), so a
shrunk or trimmed sample does not bias it. The nodes redistribute the hanging area azimuthally, which adds
capture-to-capture scatter (random node positions) to w, not a bias; measured on simulated drapes of 10 mm
spacing: within 0.3 mm at bending length 13 mm, 10 % low at 30 mm (docs/discovery.md).

Whether a placement offset is systematic (the cause ``off_centre``) or the random re-laying of each
capture is decided across captures: :func:`mean_offset_test`.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError


def hanging_area_offset(vertices: np.ndarray, faces: np.ndarray, pedestal_radius_m: float) -> complex:
    """Placement offset ``dx + i dy`` (m, pedestal frame) of one draped mesh (pedestal axis at x = y = 0)."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError("a placement estimate needs a triangle mesh (vertices (N, 3), faces (F, 3))")
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    centre = tri.mean(axis=1)
    r = np.hypot(centre[:, 0], centre[:, 1])
    total = float(area.sum())
    if not total > 0:
        raise InputError("the mesh has no area; cannot estimate where the sample was laid")
    hanging = r > pedestal_radius_m
    if not hanging.any():
        raise InputError("no part of the mesh hangs over the pedestal rim; is the pedestal axis at x = y = 0?")
    s1 = complex(np.sum(area[hanging] * np.exp(1j * np.arctan2(centre[hanging, 1], centre[hanging, 0]))))
    sample_radius = math.sqrt(total / math.pi)
    return s1 / (math.pi * sample_radius)


def mesh_offset(mesh, meta) -> complex:
    """:func:`hanging_area_offset` of a trimesh-like mesh (``.vertices``, ``.faces``) and its SampleMeta."""
    return hanging_area_offset(mesh.vertices, mesh.faces, 0.5 * meta.pedestal_diameter_m)


def measure_placed_capture(mesh, meta, name: str) -> dict:
    """A capture dict of one draped mesh as discovery reads it: its sections at the fit's levels
    (:func:`sim.fitting.capture.measure_at_levels`) and where it was laid, ``placement_offset_m`` = [dx, dy]
    read off the mesh, model-free (:func:`mesh_offset`)."""
    from sim.fitting.capture import FIT_LEVELS_Z_M, measure_at_levels

    cap = measure_at_levels(mesh, meta, FIT_LEVELS_Z_M, name=name, check=False)
    w = mesh_offset(mesh, meta)
    cap["placement_offset_m"] = [w.real, w.imag]
    return cap


def capture_offsets(captures: Sequence[dict]) -> np.ndarray | None:
    """(M,) complex offsets stored in the capture dicts (``placement_offset_m`` = [dx, dy]); None when any
    capture lacks one (a measure JSON carries sections only)."""
    out = []
    for c in captures:
        w = c.get("placement_offset_m")
        if w is None:
            return None
        out.append(complex(float(w[0]), float(w[1])))
    return np.asarray(out, dtype=complex)


def mean_offset_test(w: np.ndarray) -> tuple[float, float, float]:
    """Is the mean placement offset of M captures non-zero? ``(F, p, per-axis sd)``: the F test of
    :func:`sim.discovery.repeatability.isotropic_mean_test` (re-laying errors prefer no direction)."""
    from sim.discovery.repeatability import isotropic_mean_test

    return isotropic_mean_test(w)
