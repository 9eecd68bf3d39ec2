"""The reconstructed drape surface: bicubic Bezier patches over (phi, level), joined C1 (paper §3.3).

Public API::

    from scanner_io.surface import DrapeSurface, build_surface

The surface is the radius as a function of angle and height, R(phi, z), so every horizontal cut of it is
a closed star-shaped curve like the Fourier sections it is built from. The data points are the level
curves R_j(phi_k) sampled at ``K`` evenly spaced angles (periodic) and at the levels z_j (any spacing).
Each cell [phi_k, phi_k+1] x [z_j, z_j+1] is one bicubic Bezier patch whose 4 x 4 control net comes from
the Catmull-Rom tangents at its corners: along phi the central difference (R_k+1 - R_k-1) / (2 dphi),
along z the central difference over the neighbouring levels (one-sided at the first and last level).
Shared corner values and tangents make neighbouring patches meet with continuous first derivatives.

:meth:`DrapeSurface.to_trimesh` tessellates it (optionally with the flat top disc) for export to PLY, OBJ
or GLB (:meth:`DrapeSurface.export`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from scanner_io.errors import InputError

TWO_PI = 2 * np.pi


def readable(path: Path) -> Path:
    """Give a file written through a temporary file (mode 0600) the usual permissions (0666 & ~umask)."""
    import os

    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)
    return Path(path)


def _bernstein(t: np.ndarray) -> np.ndarray:
    """Cubic Bernstein basis (..., 4) at t in [0, 1]."""
    s = 1.0 - t
    return np.stack([s ** 3, 3 * s * s * t, 3 * s * t * t, t ** 3], axis=-1)


@dataclass
class DrapeSurface:
    """Bezier control nets ``nets`` (J-1, K, 4, 4) over levels ``z`` (J, strictly decreasing) and the
    angle grid phi_k = k 2 pi / K. ``nets[j, k, a, b]`` is control value a along z, b along phi."""

    z: np.ndarray
    nets: np.ndarray

    @property
    def n_phi(self) -> int:
        return self.nets.shape[1]

    def __call__(self, phi, z) -> np.ndarray:
        """R(phi, z) (m), broadcasting ``phi`` and ``z``; z outside the levels is clamped to them."""
        phi, z = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(z, dtype=float))
        k_count = self.n_phi
        x = np.mod(phi, TWO_PI) / (TWO_PI / k_count)
        k = np.minimum(np.floor(x).astype(int), k_count - 1)
        u = x - k
        # levels decrease downwards; search on -z
        zs = -self.z
        zz = np.clip(-z, zs[0], zs[-1])
        j = np.clip(np.searchsorted(zs, zz, side="right") - 1, 0, len(zs) - 2)
        v = (zz - zs[j]) / (zs[j + 1] - zs[j])
        bu, bv = _bernstein(u), _bernstein(v)
        net = self.nets[j, k]
        return np.sum(np.sum(net * bu[..., None, :], axis=-1) * bv, axis=-1)

    def envelope(self, n_phi: int = 720, samples_per_cell: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """The outline of the surface seen from above: max over z of R(phi, z), at phi_k = (k + 1/2) 2pi/n_phi,
        with ``samples_per_cell`` heights per patch row (and the last level)."""
        phi = (np.arange(n_phi) + 0.5) * TWO_PI / n_phi
        if n_phi % self.n_phi:
            z = self.sample_z(samples_per_cell)
            return phi, self(phi[None, :], z[:, None]).max(axis=0)
        m = n_phi // self.n_phi
        bu = _bernstein((np.arange(m) + 0.5) / m)  # (m, 4): the rays inside one patch column
        bv = _bernstein(np.arange(samples_per_cell) / samples_per_cell)  # (s, 4)
        # every patch at every sample in one contraction: (rows, s, columns, m)
        vals = np.einsum("sa,jkab,tb->jskt", bv, self.nets, bu, optimize=True)
        last = np.einsum("a,kab,tb->kt", _bernstein(np.array(1.0))[()], self.nets[-1], bu, optimize=True)
        env = np.maximum(vals.max(axis=(0, 1)), last)
        return phi, env.reshape(-1)

    def level_values(self, n_phi: int = 720) -> np.ndarray:
        """R on every level row (J, n_phi) at phi_k = (k + 1/2) 2 pi / n_phi (the Catmull-Rom interpolation
        of each level curve between the surface's angles); ``n_phi`` a multiple of the surface's angles."""
        if n_phi % self.n_phi:
            phi = (np.arange(n_phi) + 0.5) * TWO_PI / n_phi
            return self(phi[None, :], self.z[:, None])
        m = n_phi // self.n_phi
        bu = _bernstein((np.arange(m) + 0.5) / m)
        rows = np.concatenate([self.nets[:, :, 0, :], self.nets[-1:, :, 3, :]])  # (J, K, 4) along phi
        return np.einsum("jkb,tb->jkt", rows, bu).reshape(len(self.z), -1)

    def sample_z(self, samples_per_cell: int) -> np.ndarray:
        t = np.arange(samples_per_cell) / samples_per_cell
        zz = [self.z[j] + t * (self.z[j + 1] - self.z[j]) for j in range(len(self.z) - 1)]
        return np.concatenate(zz + [self.z[-1:]])

    def to_trimesh(self, n_phi: int = 360, samples_per_cell: int = 4, top_disc: bool = True) -> trimesh.Trimesh:
        """Tessellate: a (phi, z) grid of quads split into triangles, closed around the axis. With
        ``top_disc`` and a first level at z = 0 (the pedestal rim), a fan over the flat top is added."""
        phi = np.arange(n_phi) * TWO_PI / n_phi
        z = self.sample_z(samples_per_cell)
        r = self(phi[None, :], z[:, None])
        verts = np.stack([r * np.cos(phi), r * np.sin(phi), np.broadcast_to(z[:, None], r.shape)], axis=-1)
        verts = verts.reshape(-1, 3)
        rows, cols = len(z), n_phi
        idx = np.arange(rows * cols).reshape(rows, cols)
        a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
        c, d = idx[1:], np.roll(idx[1:], -1, axis=1)
        faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
        if top_disc and abs(self.z[0]) < 1e-9:
            centre = len(verts)
            verts = np.vstack([verts, [[0.0, 0.0, 0.0]]])
            ring = idx[0]
            faces = np.vstack([faces, np.column_stack([np.full(cols, centre), ring, np.roll(ring, -1)])])
        return trimesh.Trimesh(verts, faces, process=False)

    def area(self, n_phi: int = 720, samples_per_cell: int = 8, top_disc: bool = True) -> float:
        """Surface area (m^2) of a fine tessellation (with the top disc when the first level is the rim)."""
        return float(self.to_trimesh(n_phi, samples_per_cell, top_disc).area)

    def export(self, path: str | Path, **tessellation) -> Path:
        """Write the tessellated surface as PLY, OBJ or GLB (by suffix), atomically."""
        from scanner_io.atomic import atomic_write_bytes

        path = Path(path)
        kind = path.suffix.lower().lstrip(".")
        if kind not in ("ply", "obj", "glb"):
            raise InputError(f"{path}: export the surface as .ply, .obj or .glb")
        data = self.to_trimesh(**tessellation).export(file_type=kind)
        atomic_write_bytes(path, data if isinstance(data, bytes) else data.encode())
        return readable(path)


def build_surface(z_levels, radii: np.ndarray) -> DrapeSurface:
    """Bezier/Catmull-Rom surface through level curves ``radii`` (J, K) sampled at phi_k = k 2 pi / K on
    the levels ``z_levels`` (J, strictly decreasing: from the top down). Needs J >= 2 and K >= 4."""
    z = np.asarray(z_levels, dtype=float)
    r = np.asarray(radii, dtype=float)
    if r.ndim != 2 or r.shape[0] != len(z) or len(z) < 2 or r.shape[1] < 4:
        raise InputError("a surface needs at least two levels and four angles per level")
    if not np.all(np.diff(z) < 0):
        raise InputError("surface levels must be strictly decreasing (top to bottom)")
    if not np.all(np.isfinite(r)):
        raise InputError("surface level curves contain NaN")
    n_levels, n_phi = r.shape
    # tangents per unit parameter (one cell = 1): along phi, central differences (periodic)
    t_phi = 0.5 * (np.roll(r, -1, axis=1) - np.roll(r, 1, axis=1))
    # along z: dR/dz by central differences over uneven levels, one-sided at the ends
    dz = np.zeros_like(r)
    dz[1:-1] = (r[2:] - r[:-2]) / (z[2:] - z[:-2])[:, None]
    dz[0] = (r[1] - r[0]) / (z[1] - z[0])
    dz[-1] = (r[-1] - r[-2]) / (z[-1] - z[-2])
    h = np.diff(z)  # cell heights (negative), per unit v
    # the twist (cross derivative) from the phi tangents' z differences, as in a Catmull-Rom surface
    t_phi_z = np.zeros_like(r)
    t_phi_z[1:-1] = (t_phi[2:] - t_phi[:-2]) / (z[2:] - z[:-2])[:, None]
    t_phi_z[0] = (t_phi[1] - t_phi[0]) / (z[1] - z[0])
    t_phi_z[-1] = (t_phi[-1] - t_phi[-2]) / (z[-1] - z[-2])

    nets = np.empty((n_levels - 1, n_phi, 4, 4))
    j = np.arange(n_levels - 1)
    k = np.arange(n_phi)
    k1 = (k + 1) % n_phi
    for a_idx, (jj, sign_v) in enumerate(((j, 0), (j + 1, 1))):
        for b_idx, (kk, sign_u) in enumerate(((k, 0), (k1, 1))):
            p = r[jj][:, kk]
            pu = t_phi[jj][:, kk]
            pv = dz[jj][:, kk] * h[:, None]
            puv = t_phi_z[jj][:, kk] * h[:, None]
            su = 1.0 / 3.0 * (1 if sign_u == 0 else -1)
            sv = 1.0 / 3.0 * (1 if sign_v == 0 else -1)
            ia, ib = 3 * a_idx, 3 * b_idx
            inner_a, inner_b = 1 if a_idx == 0 else 2, 1 if b_idx == 0 else 2
            nets[:, :, ia, ib] = p
            nets[:, :, ia, inner_b] = p + su * pu
            nets[:, :, inner_a, ib] = p + sv * pv
            nets[:, :, inner_a, inner_b] = p + su * pu + sv * pv + su * sv * puv
    return DrapeSurface(z=z, nets=nets)
