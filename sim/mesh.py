"""The simulated grid as a triangle mesh whose boundary is the sample's circle (numpy only).

The simulated nodes are cell centres, so the cloth reaches about half a spacing beyond the outermost node.
A mesh through the nodes alone would lose a strip of width ~h/2 all round (a DC bias of several points at
h = 6 mm that changes with resolution). So the mesh adds one ring of boundary vertices: every grid node
outside the sample that touches it gets the material point where the circle is (its material position
pulled radially onto the circle) and is placed by a first-order extrapolation of the deformation of its
nearest sample node, x_g = x_a + F_a (U_g - U_a), with F_a the grid's deformation gradient at that node.
"""

from __future__ import annotations

import numpy as np

from sim.model import Grid


def _deformation_gradient(pos: np.ndarray, active: np.ndarray, nx: int, ny: int, h: float):
    """(ny, nx, 3) columns dx/du and dx/dv from central differences, one-sided where a neighbour is missing."""
    p = pos.reshape(ny, nx, 3)
    a = active.reshape(ny, nx)
    grads = []
    for axis in (1, 0):  # u runs along i (axis 1), v along j (axis 0)
        fwd = np.zeros_like(p)
        bwd = np.zeros_like(p)
        af = np.zeros_like(a)
        ab = np.zeros_like(a)
        sl_hi = [slice(None)] * 2
        sl_lo = [slice(None)] * 2
        sl_hi[axis] = slice(1, None)
        sl_lo[axis] = slice(None, -1)
        fwd[tuple(sl_lo)] = p[tuple(sl_hi)] - p[tuple(sl_lo)]
        af[tuple(sl_lo)] = a[tuple(sl_hi)] & a[tuple(sl_lo)]
        bwd[tuple(sl_hi)] = p[tuple(sl_hi)] - p[tuple(sl_lo)]
        ab[tuple(sl_hi)] = a[tuple(sl_hi)] & a[tuple(sl_lo)]
        n = af.astype(float) + ab.astype(float)
        g = (fwd * af[..., None] + bwd * ab[..., None]) / np.maximum(n, 1)[..., None] / h
        grads.append(g)
    return grads[0].reshape(-1, 3), grads[1].reshape(-1, 3)


def grid_mesh(grid: Grid, positions: np.ndarray, radius: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and faces (F, 3) of one cloth. ``positions`` is (ncell, 3) for every grid node
    (inactive ones are ignored). ``radius``: the sample radius for the boundary ring (None: no ring)."""
    nx, ny, h = grid.nx, grid.ny, grid.h
    active = grid.active
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    uv = grid.material_coords()
    use = active.copy()
    vert = np.where(active[:, None], pos, np.nan)
    if radius is not None:
        a2 = active.reshape(ny, nx)
        pad = np.zeros((ny + 2, nx + 2), dtype=bool)
        pad[1:-1, 1:-1] = a2
        # for each outside node, its nearest sample neighbour (axial first, then diagonal)
        nearest = np.full(ny * nx, -1)
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)):
            nb = pad[1 + dj:1 + dj + ny, 1 + di:1 + di + nx].reshape(-1)
            idx = np.arange(ny * nx) + dj * nx + di
            pick = (~active) & nb & (nearest < 0)
            nearest[pick] = idx[pick]
        ghost = nearest >= 0
        fu, fv = _deformation_gradient(pos, active, nx, ny, h)
        g = np.flatnonzero(ghost)
        a = nearest[g]
        target = uv[g] * (radius / np.linalg.norm(uv[g], axis=1))[:, None]  # the circle, in material coordinates
        du = target - uv[a]
        vert[g] = pos[a] + fu[a] * du[:, :1] + fv[a] * du[:, 1:]
        use |= ghost
    # cells with four usable corners and at least one simulated one, split along alternating diagonals
    u2 = use.reshape(ny, nx)
    a2 = active.reshape(ny, nx)
    c00, c10, c01, c11 = u2[:-1, :-1], u2[:-1, 1:], u2[1:, :-1], u2[1:, 1:]
    cells = c00 & c10 & c01 & c11 & (a2[:-1, :-1] | a2[:-1, 1:] | a2[1:, :-1] | a2[1:, 1:])
    jj, ii = np.nonzero(cells)
    i00 = jj * nx + ii
    i10, i01, i11 = i00 + 1, i00 + nx, i00 + nx + 1
    flip = ((ii + jj) % 2).astype(bool)  # alternate the diagonal so the triangulation has no preferred shear
    t1 = np.where(flip[:, None], np.stack([i00, i10, i01], 1), np.stack([i00, i10, i11], 1))
    t2 = np.where(flip[:, None], np.stack([i10, i11, i01], 1), np.stack([i00, i11, i01], 1))
    faces = np.concatenate([t1, t2])
    keep = np.flatnonzero(use)
    remap = np.full(ny * nx, -1)
    remap[keep] = np.arange(len(keep))
    return vert[keep], remap[faces].astype(np.int64)


def to_trimesh(grid: Grid, positions: np.ndarray, radius: float | None):
    import trimesh

    v, f = grid_mesh(grid, positions, radius)
    return trimesh.Trimesh(vertices=v, faces=f, process=False)
