"""Horizontal sections of a drape mesh, in polar form about the pedestal axis.

Public API::

    from scanner_io.sections import Section, slice_mesh, slice_levels, choose_levels, add_hem_curtain

A :class:`Section` is the cut of the drape by the plane z = level. Its polar form is the *outer polar
profile*: for each of ``bins`` evenly spaced angles phi_k (default 720, every 0.5 deg), the largest
distance from the axis at which the cut crosses the ray at phi_k. Where a fold turns back on itself the
cut is not single-valued in phi; the outer profile is what the shadow sees, and measured and simulated
drapes use the same definition (DESIGN §1). Angles the cut does not reach are ``gaps``.

The hem. Above the highest point of the hem a section is one closed loop around the axis; below it the
cut is a set of open arcs (the drape has ended at the other angles). :func:`add_hem_curtain` continues the
drape below its hem as a vertical curtain (the hem dropped straight down to the lowest level). A vertical
wall projects onto the hem itself, so it does not change the shadow, and with it every section down to the
lowest point is a closed curve whose outer profile is the outline of all that hangs at or above that
level. ``slice_mesh(..., curtain=True)`` (the default of :func:`slice_levels`) uses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from scanner_io.errors import InputError

DEFAULT_BINS = 720
TWO_PI = 2 * np.pi


@dataclass
class Section:
    """One level of a drape: ``z`` (m), the polar profile ``phi`` (rad, in [0, 2 pi)), ``r`` (m).

    ``segments`` (S, 2, 2) holds the raw cut in xy (m) when it came from a mesh; ``gaps`` lists the
    uncovered angular intervals ``(start, end)`` in radians (counter-clockwise from start to end).
    """

    z: float
    phi: np.ndarray
    r: np.ndarray
    segments: np.ndarray | None = None
    gaps: list = field(default_factory=list)

    @property
    def closed(self) -> bool:
        return not self.gaps and len(self.phi) > 0

    @property
    def coverage(self) -> float:
        """Fraction of the full turn that the section covers."""
        missing = sum((e - s) % TWO_PI for s, e in self.gaps)
        return max(0.0, 1.0 - missing / TWO_PI)

    @property
    def xy(self) -> np.ndarray:
        return np.column_stack([self.r * np.cos(self.phi), self.r * np.sin(self.phi)])

    @classmethod
    def from_polar(cls, z: float, phi, r) -> "Section":
        """A section from measured polar points (any order; NaN points are dropped). Gaps are the
        stretches between neighbouring points wider than 4x the median spacing."""
        phi = np.mod(np.asarray(phi, dtype=float).ravel(), TWO_PI)
        r = np.asarray(r, dtype=float).ravel()
        if phi.shape != r.shape:
            raise InputError(f"section at z = {z}: phi and r differ in length ({len(phi)} and {len(r)})")
        keep = np.isfinite(phi) & np.isfinite(r)
        phi, r = phi[keep], r[keep]
        if len(phi) < 3:
            raise InputError(f"section at z = {z}: fewer than 3 valid points")
        if np.any(r <= 0):
            raise InputError(f"section at z = {z}: radii must be positive (metres from the pedestal axis)")
        order = np.argsort(phi)
        phi, r = phi[order], r[order]
        steps = np.diff(np.concatenate([phi, [phi[0] + TWO_PI]]))
        wide = np.flatnonzero(steps > 4 * np.median(steps))
        gaps = [(float(phi[k]), float((phi[k] + steps[k]) % TWO_PI)) for k in wide]
        return cls(z=float(z), phi=phi, r=r, gaps=gaps)


@dataclass(frozen=True)
class EdgeTable:
    """The unique edges of a triangle mesh: ``edges`` (E, 2) vertex pairs (sorted), ``face_edges`` (F, 3)
    the edge index of each face side, ``counts`` (E,) how many faces share each edge."""

    edges: np.ndarray
    face_edges: np.ndarray
    counts: np.ndarray

    @property
    def boundary(self) -> np.ndarray:
        return self.edges[self.counts == 1]


_EDGE_CACHE: dict = {}


def edge_table(faces: np.ndarray, n_vertices: int) -> EdgeTable:
    """Unique edges of ``faces``, cached by topology: a simulator measures many meshes of one topology,
    and one measurement needs the table several times (frame check, hem, slicing)."""
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    key = (faces.shape, int(n_vertices), hash(faces.tobytes()))
    table = _EDGE_CACHE.get(key)
    if table is None:
        all_edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        code = all_edges[:, 0] * n_vertices + all_edges[:, 1]
        uniq, inverse, counts = np.unique(code, return_inverse=True, return_counts=True)
        edges = np.column_stack([uniq // n_vertices, uniq % n_vertices])
        table = EdgeTable(edges=edges, face_edges=inverse.reshape(3, -1).T, counts=counts)
        if len(_EDGE_CACHE) >= 8:
            _EDGE_CACHE.pop(next(iter(_EDGE_CACHE)))
        _EDGE_CACHE[key] = table
    return table


def _boundary_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    return edge_table(faces, n_vertices).boundary


def hem_edges(mesh: trimesh.Trimesh) -> np.ndarray:
    """Vertex pairs (E, 2) of the hem: the boundary loop that reaches farthest from the axis.

    Other boundary loops (holes in a scanned surface) are not the hem and are left alone.
    """
    faces = np.asarray(mesh.faces)
    v = np.asarray(mesh.vertices)
    be = _boundary_edges(faces, len(v))
    if len(be) == 0:
        return be
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    graph = coo_matrix((np.ones(len(be)), (be[:, 0], be[:, 1])), shape=(len(v), len(v)))
    _, labels = connected_components(graph, directed=False)
    loop = labels[be[:, 0]]
    r = np.hypot(v[be[:, 0], 0], v[be[:, 0], 1])
    best = loop[np.argmax(r)]
    return be[loop == best]


def add_hem_curtain(mesh: trimesh.Trimesh, bottom: float | None = None, hem: np.ndarray | None = None) -> trimesh.Trimesh:
    """The mesh plus a vertical curtain hanging from its hem (``hem``: its edges, default
    :func:`hem_edges`) down to ``bottom`` (default: 1 mm below the lowest vertex). The curtain does not
    change the shadow; see the module notes."""
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces)
    hem = hem_edges(mesh) if hem is None else hem
    if len(hem) == 0:
        return mesh
    z_bottom = float(v[:, 2].min()) - 0.001 if bottom is None else float(bottom)
    hv = np.unique(hem)
    new_index = np.full(len(v), -1)
    new_index[hv] = len(v) + np.arange(len(hv))
    dropped = v[hv].copy()
    dropped[:, 2] = z_bottom
    i, j = hem[:, 0], hem[:, 1]
    ii, jj = new_index[i], new_index[j]
    curtain = np.concatenate([np.column_stack([i, j, jj]), np.column_stack([i, jj, ii])])
    return trimesh.Trimesh(np.vstack([v, dropped]), np.vstack([f, curtain]), process=False)


def _cut_segments(vertices: np.ndarray, edges: np.ndarray, face_edges: np.ndarray, z: float) -> np.ndarray:
    """Segments (S, 2, 2) in xy where the plane z cuts the triangles. A vertex exactly at z counts as
    above, so that every cut triangle has exactly two cut edges."""
    above = vertices[:, 2] >= z
    cut = above[edges[:, 0]] != above[edges[:, 1]]
    fcut = cut[face_edges]
    faces = np.flatnonzero(fcut.sum(axis=1) == 2)
    if len(faces) == 0:
        return np.zeros((0, 2, 2))
    p0, p1 = vertices[edges[:, 0]], vertices[edges[:, 1]]
    ce = np.flatnonzero(cut)
    t = (z - p0[ce, 2]) / (p1[ce, 2] - p0[ce, 2])
    points = np.zeros((len(edges), 2))
    points[ce] = p0[ce, :2] + t[:, None] * (p1[ce, :2] - p0[ce, :2])
    fe = face_edges[faces]
    which = fcut[faces]
    # the two cut edges of each face, in column order
    first = np.argmax(which, axis=1)
    last = 2 - np.argmax(which[:, ::-1], axis=1)
    rows = np.arange(len(faces))
    return np.stack([points[fe[rows, first]], points[fe[rows, last]]], axis=1)


def polar_profile(segments: np.ndarray, bins: int = DEFAULT_BINS):
    """Outer polar profile of a set of xy segments: for the ray at each bin angle phi_k = (k + 1/2) 2pi/bins,
    the largest distance at which a segment crosses it (NaN where none does)."""
    step = TWO_PI / bins
    r_out = np.full(bins, np.nan)
    if len(segments) == 0:
        return (np.arange(bins) + 0.5) * step, r_out
    p, q = segments[:, 0], segments[:, 1]
    phi_p = np.mod(np.arctan2(p[:, 1], p[:, 0]), TWO_PI)
    dphi = np.arctan2(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0], (p * q).sum(axis=1))
    lo = np.where(dphi >= 0, phi_p, phi_p + dphi)
    span = np.abs(dphi)
    k_first = np.ceil(lo / step - 0.5).astype(np.int64)
    k_last = np.floor((lo + span) / step - 0.5).astype(np.int64)
    count = np.maximum(k_last - k_first + 1, 0)
    seg = np.repeat(np.arange(len(segments)), count)
    offs = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    k = k_first[seg] + offs
    theta = (k + 0.5) * step
    u = np.column_stack([np.cos(theta), np.sin(theta)])
    d = q[seg] - p[seg]
    num = p[seg, 0] * d[:, 1] - p[seg, 1] * d[:, 0]
    den = u[:, 0] * d[:, 1] - u[:, 1] * d[:, 0]
    ok = np.abs(den) > 1e-15
    t = np.where(ok, num / np.where(ok, den, 1.0), np.nan)
    good = ok & (t > 0)
    kb = np.mod(k[good], bins)
    tmp = np.full(bins, -np.inf)
    np.maximum.at(tmp, kb, t[good])
    r_out[np.isfinite(tmp)] = tmp[np.isfinite(tmp)]
    return (np.arange(bins) + 0.5) * step, r_out


def _gaps_from_bins(phi: np.ndarray, covered: np.ndarray) -> list:
    """Uncovered runs of bins as ``(start, end)`` angles (start of the first missing bin to the end of
    the last one), wrapping around 2 pi."""
    if covered.all():
        return []
    if not covered.any():
        return [(0.0, TWO_PI)]
    step = phi[1] - phi[0]
    n = len(covered)
    start = int(np.argmax(covered))  # rotate so the sequence starts covered
    rolled = np.roll(~covered, -start)
    gaps, k = [], 0
    while k < n:
        if rolled[k]:
            j = k
            while j < n and rolled[j]:
                j += 1
            a = phi[(k + start) % n] - 0.5 * step
            b = phi[(j - 1 + start) % n] + 0.5 * step
            gaps.append((float(a % TWO_PI), float(b % TWO_PI)))
            k = j
        else:
            k += 1
    return gaps


class _Slicer:
    """Edge tables of a mesh, built once and reused for every level."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.vertices = np.asarray(mesh.vertices, dtype=float)
        table = edge_table(np.asarray(mesh.faces), len(self.vertices))
        self.edges = table.edges
        self.face_edges = table.face_edges

    def section(self, z: float, bins: int) -> Section:
        segments = _cut_segments(self.vertices, self.edges, self.face_edges, float(z))
        phi, r = polar_profile(segments, bins)
        covered = np.isfinite(r)
        return Section(z=float(z), phi=phi[covered], r=r[covered], segments=segments,
                       gaps=_gaps_from_bins(phi, covered))


def slice_mesh(mesh: trimesh.Trimesh, z: float, bins: int = DEFAULT_BINS, curtain: bool = False) -> Section:
    """The section of ``mesh`` at height ``z`` (m). With ``curtain`` the hem is first continued downwards
    (:func:`add_hem_curtain`), which closes the sections below the highest point of the hem."""
    return slice_levels(mesh, [z], bins=bins, curtain=curtain)[0]


def slice_levels(mesh: trimesh.Trimesh, levels, bins: int = DEFAULT_BINS, curtain: bool = True,
                 hem: np.ndarray | None = None) -> list[Section]:
    """Sections at several heights, sharing one edge table (fast for many levels). With ``curtain`` the
    curtain reaches 1 mm below the lowest vertex or the lowest level, whichever is lower, so a level
    below the drape is the outline of its hem. ``hem``: the hem edges if already known."""
    levels = np.atleast_1d(np.asarray(levels, dtype=float))
    if not np.all(np.isfinite(levels)):
        raise InputError("levels must be finite heights in metres")
    if curtain:
        bottom = min(float(np.asarray(mesh.vertices)[:, 2].min()), float(levels.min())) - 0.001
        mesh = add_hem_curtain(mesh, bottom=bottom, hem=hem)
    slicer = _Slicer(mesh)
    return [slicer.section(z, bins) for z in levels]


def choose_levels(mesh_or_zmin, n: int = 10) -> np.ndarray:
    """The default levels (heights, m, from the top down): ``n`` levels evenly spaced from the pedestal
    top (excluded) to just above the lowest point of the drape, z_k = z_bottom k / n.

    With the hem curtain every level is a closed curve, and the lowest one is the outline of everything
    that hangs in the hem zone. The outline used for DC is taken level by level where the measured
    sections reach farthest (``scanner_io.measure.surface_outline``), so levels in the hem zone do not
    bias it; see docs/geometry.md. ``mesh_or_zmin``: a mesh or its lowest height (m, < 0).
    """
    n = int(n)
    if n < 1:
        raise InputError(f"need at least one level, got {n}")
    if isinstance(mesh_or_zmin, trimesh.Trimesh):
        z_min = float(np.asarray(mesh_or_zmin.vertices)[:, 2].min())
    else:
        z_min = float(mesh_or_zmin)
    if not z_min < 0:
        raise InputError(f"the drape does not hang below the pedestal top (lowest point z = {z_min:.4f} m)")
    # the lowest level sits a hair above the lowest vertex so that the cut is not empty there
    z_bottom = z_min + min(1e-4, 0.01 * abs(z_min))
    return z_bottom * np.arange(1, n + 1) / n
