"""Synthetic drape meshes with a known shadow, for tests and benchmarks.

Public API::

    from scanner_io.synthetic import synthetic_drape, synthetic_shadow_area

``synthetic_drape(hem_r, hem_z)`` builds a flat disc on the pedestal plus a ruled skirt: straight
meridians from the pedestal rim (R_pedestal, z = 0) to the hem point (hem_r(phi), hem_z(phi)) at the same
angle. Every meridian flares outwards, so the shadow is exactly the polygon of the hem points, whose area
:func:`synthetic_shadow_area` returns. ``hem_r`` and ``hem_z`` are callables of phi (rad) in metres.
"""

from __future__ import annotations

import numpy as np
import trimesh


def _hem(n_phi: int, hem_r, hem_z):
    phi = np.arange(n_phi) * 2 * np.pi / n_phi
    return phi, np.asarray(hem_r(phi), dtype=float), np.asarray(hem_z(phi), dtype=float)


def synthetic_drape(hem_r, hem_z, pedestal_radius: float = 0.09, n_phi: int = 360, n_skirt: int = 12,
                    n_disc: int = 6) -> trimesh.Trimesh:
    """A drape-like open sheet in the pedestal frame (metres): disc rings ``n_disc``, skirt rows ``n_skirt``."""
    phi, rh, zh = _hem(n_phi, hem_r, hem_z)
    rings = [np.zeros((1, 3))]
    for k in range(1, n_disc + 1):
        rr = pedestal_radius * k / n_disc
        rings.append(np.column_stack([rr * np.cos(phi), rr * np.sin(phi), np.zeros(n_phi)]))
    for k in range(1, n_skirt + 1):
        t = k / n_skirt
        rr = pedestal_radius + t * (rh - pedestal_radius)
        rings.append(np.column_stack([rr * np.cos(phi), rr * np.sin(phi), t * zh]))
    verts = np.vstack(rings)
    faces = [np.column_stack([np.zeros(n_phi, int), 1 + np.arange(n_phi), 1 + (np.arange(n_phi) + 1) % n_phi])]
    for ring in range(1, n_disc + n_skirt):
        a = 1 + (ring - 1) * n_phi + np.arange(n_phi)
        b = 1 + (ring - 1) * n_phi + (np.arange(n_phi) + 1) % n_phi
        c, d = a + n_phi, b + n_phi
        faces += [np.column_stack([a, c, b]), np.column_stack([b, c, d])]
    return trimesh.Trimesh(verts, np.vstack(faces), process=False)


def synthetic_shadow_area(hem_r, n_phi: int = 360, hem_z=None) -> float:
    """Exact shadow area (m^2) of :func:`synthetic_drape` with the same ``hem_r`` and ``n_phi``: the
    polygon through the hem points."""
    phi, rh, _ = _hem(n_phi, hem_r, lambda p: np.zeros_like(p))
    x, y = rh * np.cos(phi), rh * np.sin(phi)
    return float(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
