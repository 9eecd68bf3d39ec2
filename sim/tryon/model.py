"""The constant data of one garment simulation (Newton-style split: ``build_model`` makes a ``TryonModel``,
``sim.tryon.settle`` advances positions of it).

Physics on a triangle mesh, with the fitted parameters meaning what they mean in the drape simulator:

* **membrane**: every mesh edge is a distance constraint solved by XPBD (Macklin et al. 2016) with
  compliance 1/k_e, k_e = E·t·(A₁ + A₂)/l₀² (A the areas of its triangles, l₀ its rest length). On a
  regular triangle lattice this is the lattice whose 2-D Young's modulus is E·t (k = √3/2 E·t for an
  equilateral lattice); XPBD makes the membrane stiffness independent of the time step, so a real
  fabric's E·t of 10²–10⁴ N/m costs no smaller step (an explicit integrator would need dt ∝ 1/√k).
* **bending**: the quadratic isometric bending energy (Bergou, Wardetzky et al. 2006; Wardetzky et al.
  2007), E = B/2 · Σᵢ |(Lx)ᵢ|²/Aᵢ with L the cotangent Laplacian of the flat rest state and Aᵢ the vertex
  area. For a deformation that keeps lengths it is the integral of ½ B |Δx|² = ½ B (κ₁ + κ₂)², so a
  cylinder of curvature κ stores ½ B κ² per unit area: B is the same N·m as the drape simulator's (tested
  against the analytic cylinder: within 1 % at 3 cm spacing, 0.1 % at 7.5 mm). (The per-edge form of
  Bergou et al., Σₑ 3/(A₁+A₂)|Kₑx|², was tried first: on a grid-split mesh it stores 2.9–4.3 × ½Bκ²,
  depending on the bending direction, so it was dropped.) The energy is quadratic in the
  positions, so the forces are linear and are integrated explicitly, with the step bounded by their
  Gershgorin frequency bound.
* **strain limiting data**: the triangles sorted by colour (no two of a colour share a vertex) and their
  flat-pattern frames Dm, Dm⁻¹, for the per-triangle limit on the principal stretches (``sim.tryon.settle``).
* **mass** w·A/3 per triangle corner; gravity; mass-proportional damping, implicit, as in ``sim.solver``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim.params import ClothParams
from sim.tryon.garment import Garment

DT_MAX = 1e-3  # s: upper bound of the step; XPBD's constraint error per step scales with dt²
DT_SAFETY = 0.9
DEFAULT_MEMBRANE = 2000.0  # N/m, E·t of a woven fabric (not measured by the drape; an assumption)


@dataclasses.dataclass
class TryonModel:
    params: ClothParams
    membrane_stiffness: float  # E·t, N/m
    edges: np.ndarray  # (E, 2) int32, sorted by colour
    rest_length: np.ndarray  # (E,)
    edge_stiffness: np.ndarray  # (E,) N/m
    colour_start: np.ndarray  # (C+1,) edges [start[c], start[c+1]) share no vertex
    bend_start: np.ndarray  # (R+1,) int32: row r of the bending operator is [start[r], start[r+1])
    bend_column: np.ndarray  # (nnz,) int32 vertex of each entry
    bend_weight: np.ndarray  # (nnz,) W entries (1/m), energy = B/2 Σ_r |Σ W x|²
    mass: np.ndarray  # (n,) kg
    inv_mass: np.ndarray  # (n,) 1/kg, 0 for pinned vertices
    dt: float
    dt_bending_limit: float
    # triangles for continuum strain limiting (principal stretches), sorted by colour like the edges
    triangles: np.ndarray | None = None  # (F, 3) int32
    tri_colour_start: np.ndarray | None = None  # (C+1,) triangles [start[c], start[c+1]) share no vertex
    tri_rest: np.ndarray | None = None  # (F, 2, 2) Dm: columns are the rest edges u1 − u0, u2 − u0 (m)
    tri_rest_inv: np.ndarray | None = None  # (F, 2, 2) Dm⁻¹

    @property
    def n_triangle_colours(self) -> int:
        return 0 if self.tri_colour_start is None else len(self.tri_colour_start) - 1

    @property
    def n_colours(self) -> int:
        return len(self.colour_start) - 1


def triangle_areas(corner_uv: np.ndarray) -> np.ndarray:
    a, b, c = corner_uv[:, 0], corner_uv[:, 1], corner_uv[:, 2]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def mesh_edges(faces: np.ndarray, corner_uv: np.ndarray):
    """Unique edges with their rest length, the faces on each side and, per face, the opposite corner.

    Returns (edges (E, 2), rest (E,), face_of (E, 2) with -1 for a boundary edge, opposite (E, 2) vertex)."""
    f = len(faces)
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    opp = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    fid = np.tile(np.arange(f), 3)
    corner = np.repeat([[0, 1], [1, 2], [2, 0]], f, axis=0)
    uv = corner_uv[fid[:, None], corner]
    length = np.linalg.norm(uv[:, 0] - uv[:, 1], axis=1)
    key = np.sort(half, axis=1)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    n_e = len(uniq)
    face_of = np.full((n_e, 2), -1)
    opposite = np.full((n_e, 2), -1)
    rest = np.zeros(n_e)
    slot = np.zeros(n_e, dtype=int)
    for h in range(len(half)):
        e = inverse[h]
        if slot[e] > 1:
            raise ValueError("non-manifold garment mesh: an edge has more than two faces")
        face_of[e, slot[e]] = fid[h]
        opposite[e, slot[e]] = opp[h]
        rest[e] = length[h]
        slot[e] += 1
    return uniq, rest, face_of, opposite


def _cot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cotangent of the angle between 2-D vectors u and v."""
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return (u * v).sum(axis=1) / np.abs(cross)


def bending_stencils(faces: np.ndarray, corner_uv: np.ndarray, n_vertices: int):
    """The quadratic bending energy as rows of a sparse operator W, E = B/2 Σᵢ |Σⱼ Wᵢⱼ xⱼ|².

    Row i (one per interior vertex) is the cotangent Laplacian of the flat rest state divided by √Aᵢ:
    (Lx)ᵢ = ½ Σⱼ (cot αᵢⱼ + cot βᵢⱼ)(xⱼ − xᵢ) is the integrated mean-curvature normal, ≈ Aᵢ Δx, so
    |Lx|ᵢ²/Aᵢ ≈ Aᵢ |Δx|² = Aᵢ (κ₁ + κ₂)² for an isometric deformation (Wardetzky et al. 2007, Bergou et
    al. 2006). Aᵢ is the barycentric area (a third of each incident triangle). Boundary vertices carry no
    row: their Laplacian is not zero even when flat (the boundary's in-plane curvature), and a free edge
    carries no moment. Returns (row_start (R+1,), column (nnz,) int32, weight (nnz,), row_vertex (R,))."""
    f = len(faces)
    cots = np.zeros((f, 3))
    for k in range(3):  # angle at corner k, which lies opposite the edge (k+1, k+2)
        a, b, c = corner_uv[:, k], corner_uv[:, (k + 1) % 3], corner_uv[:, (k + 2) % 3]
        cots[:, k] = _cot(b - a, c - a)
    i = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    w = 0.5 * np.concatenate([cots[:, 0], cots[:, 1], cots[:, 2]])
    area = np.zeros(n_vertices)
    np.add.at(area, faces.ravel(), np.repeat(triangle_areas(corner_uv) / 3.0, 3))
    edges, _, face_of, _ = mesh_edges(faces, corner_uv)
    boundary = np.zeros(n_vertices, dtype=bool)
    boundary[edges[face_of[:, 1] < 0].ravel()] = True
    # off-diagonal entries (both directions), then the diagonal −Σ of each row; sum duplicates by key
    rows = np.concatenate([i, j, np.arange(n_vertices)])
    cols = np.concatenate([j, i, np.arange(n_vertices)])
    diag = np.zeros(n_vertices)
    np.add.at(diag, i, -w)
    np.add.at(diag, j, -w)
    vals = np.concatenate([w, w, diag])
    key, inverse = np.unique(rows * n_vertices + cols, return_inverse=True)
    summed = np.zeros(len(key))
    np.add.at(summed, inverse.ravel(), vals)
    r, c = np.divmod(key, n_vertices)
    keep = ~boundary[r]
    r, c, summed = r[keep], c[keep], summed[keep] / np.sqrt(area[r[keep]])
    row_vertex, row_start = np.unique(r, return_index=True)
    row_start = np.append(row_start, len(r))
    return row_start.astype(np.int32), c.astype(np.int32), summed, row_vertex.astype(np.int32)


def bending_energy(positions: np.ndarray, row_start: np.ndarray, column: np.ndarray, weight: np.ndarray,
                   rigidity: float) -> float:
    """E = B/2 Σᵢ |Σⱼ Wᵢⱼ xⱼ|² (J): the energy whose gradient the kernels apply as forces."""
    rows = np.repeat(np.arange(len(row_start) - 1), np.diff(row_start))
    s = np.zeros((len(row_start) - 1, 3))
    np.add.at(s, rows, weight[:, None] * positions[column])
    return 0.5 * rigidity * float((s**2).sum())


def colour_edges(edges: np.ndarray, n_vertices: int) -> np.ndarray:
    """Greedy colouring of edges (or triangles: any rows of vertex indices): elements of one colour share
    no vertex, so a colour's constraints can be solved in parallel without races (Gauss–Seidel across
    colours)."""
    colour = np.empty(len(edges), dtype=np.int64)
    used = [set() for _ in range(n_vertices)]
    for k, element in enumerate(edges):
        c = 0
        taken = set().union(*(used[v] for v in element))
        while c in taken:
            c += 1
        colour[k] = c
        for v in element:
            used[v].add(c)
    return colour


def rest_frames(corner_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dm (columns u₁ − u₀, u₂ − u₀ of each triangle's flat pattern corners) and Dm⁻¹, so that a
    triangle's deformation gradient is F = [x₁ − x₀, x₂ − x₀]·Dm⁻¹ (3 × 2)."""
    dm = np.stack([corner_uv[:, 1] - corner_uv[:, 0], corner_uv[:, 2] - corner_uv[:, 0]], axis=2)
    return dm, np.linalg.inv(dm)


def principal_stretches(positions: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray) -> np.ndarray:
    """(F, 2): the singular values σ₁ ≥ σ₂ of each triangle's deformation gradient against the flat pattern
    (1 = unstrained; σ₁ − 1 is the largest tension, 1 − σ₂ the largest compression in that triangle)."""
    _, dm_inv = rest_frames(corner_uv)
    x = positions[faces]
    ds = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=2)
    return np.linalg.svd(ds @ dm_inv, compute_uv=False)


def build_model(garment: Garment, params: ClothParams, membrane_stiffness: float = DEFAULT_MEMBRANE,
                dt: float | None = None) -> TryonModel:
    params = params.validate()
    if not (math.isfinite(membrane_stiffness) and membrane_stiffness > 0):
        raise ValueError(f"membrane stiffness must be a positive number of N/m, got {membrane_stiffness}")
    faces, corner_uv = garment.faces, garment.corner_uv
    n = garment.n_vertices
    area = triangle_areas(corner_uv)
    mass = np.zeros(n)
    np.add.at(mass, faces.ravel(), np.repeat(params.areal_density * area / 3.0, 3))
    edges, rest, face_of, _ = mesh_edges(faces, corner_uv)
    side_area = area[face_of[:, 0]] + np.where(face_of[:, 1] >= 0, area[np.maximum(face_of[:, 1], 0)], 0.0)
    stiffness = membrane_stiffness * side_area / rest**2
    colour = colour_edges(edges, n)
    order = np.argsort(colour, kind="stable")
    colour_start = np.searchsorted(colour[order], np.arange(colour.max() + 2))
    bend_start, bend_column, bend_weight, _ = bending_stencils(faces, corner_uv, n)
    # Gershgorin bound of the bending operator B·WᵀW/m per displacement component: row i of WᵀW has
    # absolute sum ≤ Σ_r |W_ri| Σ_j |W_rj|
    row_abs = np.add.reduceat(np.abs(bend_weight), bend_start[:-1]) if len(bend_weight) else np.zeros(0)
    row = np.zeros(n)
    np.add.at(row, bend_column, np.abs(bend_weight) * np.repeat(row_abs, np.diff(bend_start)))
    omega2 = params.bending_rigidity * float((row / mass).max())
    dt_limit = 2.0 / math.sqrt(omega2) if omega2 > 0 else math.inf
    step = dt if dt is not None else min(DT_MAX, DT_SAFETY * dt_limit)
    inv_mass = np.where(garment.pinned, 0.0, 1.0 / mass)
    tri_colour = colour_edges(faces, n)
    tri_order = np.argsort(tri_colour, kind="stable")
    tri_colour_start = np.searchsorted(tri_colour[tri_order], np.arange(tri_colour.max() + 2))
    dm, dm_inv = rest_frames(corner_uv[tri_order])
    return TryonModel(triangles=faces[tri_order].astype(np.int32), tri_colour_start=tri_colour_start,
                      tri_rest=dm, tri_rest_inv=dm_inv,
                      params=params, membrane_stiffness=float(membrane_stiffness),
                      edges=edges[order].astype(np.int32), rest_length=rest[order], edge_stiffness=stiffness[order],
                      colour_start=colour_start, bend_start=bend_start, bend_column=bend_column,
                      bend_weight=bend_weight, mass=mass,
                      inv_mass=inv_mass, dt=float(step), dt_bending_limit=float(dt_limit))
