"""Flat pattern pieces of the garments, triangulated.

Every piece is a band between a waist curve and the hem at a constant distance from it, triangulated by
rings of points (offset curves) at spacing ≈ h that are zipped into triangles (no Delaunay library needed,
and the waist and hem are exact rings of vertices):

* the circular skirt is the band around the wearer's waist ellipse (perimeter = the waist measurement):
  a full-circle skirt drafted to the body. (A round waist hole, the textbook draft, cannot be sewn to an
  elliptical waist without straining the fabric: a flat band's edge keeps its geodesic curvature 2π/C,
  and a curve in space can bound it without stretching only where its own curvature is at least that;
  the waist ellipse at the front and back is flatter (b/a² ≈ 0.66 × 2π/C for an aspect of 0.75). The
  round hole was tried first and left 4–6 % strain just below the waist.)
* an A-line (flared) skirt panel is drafted to the body (seventh round): the development of half the
  surface of constant slope over the wearer's waist ellipse (``a_line_skirt``, ``developed_band``). That
  surface, the waist ellipse moved out along its plan normal by λ sin β while dropping λ cos β, is
  developable for any convex waist: its flat pattern is the band between a curve of geodesic curvature
  sin β · κ(t) (κ the waist ellipse's curvature, t its arc length) and the offset of that curve by the
  skirt's length; the rulings are the pattern's normals (the side seams are two of them). The older draft,
  half a round truncated cone (an annular sector; ``a_line_cone``), is the special case of a circular
  waist; on the elliptical body it had to be blended onto the waist and was narrower than the hips at the
  sides (docs/tryon.md, "A-line drafted to the body").

Coordinates are metres in the pattern plane.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass
class Piece:
    """One flat piece: vertices in the pattern plane, counter-clockwise triangles, and its named edges."""

    name: str
    uv: np.ndarray  # (n, 2) pattern-plane coordinates, m
    param: np.ndarray  # (n,) the ring parameter: polar angle φ of a sector, ellipse parameter t of a band
    depth: np.ndarray  # (n,) distance from the waist curve, m
    faces: np.ndarray  # (f, 3) int, counter-clockwise in (u, v)
    ring: np.ndarray  # (n,) ring index: 0 is the waist, the last is the hem
    edges: dict  # name -> ordered vertex indices: "waist", "hem", and for sectors "start", "end" (φ0, φ1 sides)
    periodic: bool
    rho: np.ndarray | None = None  # (n,) polar radius of a sector piece (for its placement on a cone)
    foot_uv: np.ndarray | None = None  # (n, 2) the waist point nearest each vertex in the pattern


def polar_piece(name: str, rho_in: float, rho_out: float, phi0: float, phi1: float, spacing: float) -> Piece:
    """Triangulate the polar region; a range of 2π (or more) makes a periodic annulus."""
    if not (0 < rho_in < rho_out and spacing > 0):
        raise ValueError(f"pattern piece {name}: need 0 < inner radius < outer radius and a positive spacing")
    periodic = phi1 - phi0 >= 2 * math.pi - 1e-12
    n_rings = max(2, int(round((rho_out - rho_in) / spacing)) + 1)
    radii = np.linspace(rho_in, rho_out, n_rings)
    rings = []
    for r in radii:
        arc = r * (phi1 - phi0)
        if periodic:
            n = max(6, int(round(arc / spacing)))
            rings.append(phi0 + (np.arange(n) + 0.5 * (len(rings) % 2)) * (2 * math.pi / n))
        else:
            n = max(2, int(round(arc / spacing)) + 1)
            rings.append(np.linspace(phi0, phi1, n))
    rho = np.concatenate([np.full(len(p), r) for p, r in zip(rings, radii)])
    phi = np.concatenate(rings)
    uv = np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=1)
    piece = _ringed_piece(name, rings, uv, rho - rho_in, periodic)
    piece.rho = rho
    piece.foot_uv = rho_in * uv / rho[:, None]
    return piece


def _ringed_piece(name: str, rings: list, uv: np.ndarray, depth: np.ndarray, periodic: bool) -> Piece:
    start = np.cumsum([0] + [len(p) for p in rings])
    faces = []
    for k in range(len(rings) - 1):
        faces.extend(_zip_rings(rings[k], rings[k + 1], start[k], start[k + 1], periodic))
    ring = np.concatenate([np.full(len(p), k) for k, p in enumerate(rings)])
    edges = {"waist": np.arange(start[0], start[1]), "hem": np.arange(start[-2], start[-1])}
    if not periodic:
        edges["start"] = start[:-1].copy()  # first vertex of every ring, waist to hem
        edges["end"] = start[1:] - 1
    return Piece(name=name, uv=uv, param=np.concatenate(rings), depth=depth,
                 faces=np.asarray(faces, dtype=np.int64), ring=ring, edges=edges, periodic=periodic)


def graded_spacing(s: np.ndarray, spacing: float, waist_ratio: float, depth: float,
                   fine_depth: float = 0.0) -> np.ndarray:
    """The local mesh spacing at pattern depth s below the waist: ``waist_ratio``·``spacing`` down to
    ``fine_depth``, then growing linearly to ``spacing`` at ``depth`` and constant below (r = 1: uniform)."""
    if depth <= fine_depth or waist_ratio == 1.0:
        return np.where(s < fine_depth, waist_ratio * spacing, spacing) if fine_depth > 0 \
            else np.full_like(s, spacing)
    grow = np.clip((s - fine_depth) / (depth - fine_depth), 0.0, 1.0)
    return spacing * (waist_ratio + (1.0 - waist_ratio) * grow)


def graded_depths(length: float, spacing: float, waist_ratio: float, depth: float, fine_depth: float = 0.0):
    """Ring depths 0 = s_0 < … < s_K = ``length`` whose gaps follow the local spacing h(s) of
    ``graded_spacing``. Returns (s, h(s))."""
    fine = np.linspace(0.0, length, 2001)
    h = graded_spacing(fine, spacing, waist_ratio, depth, fine_depth)
    u = np.concatenate([[0.0], np.cumsum(np.diff(fine) * 0.5 * (1 / h[1:] + 1 / h[:-1]))])  # ∫ ds / h
    n_rings = max(2, int(round(u[-1])) + 1)
    s = np.interp(np.linspace(0.0, u[-1], n_rings), u, fine)
    return s, np.interp(s, fine, h)


def ellipse_band(name: str, a: float, b: float, length: float, spacing: float, waist_ratio: float = 1.0,
                 refine_depth: float = 0.0, fine_depth: float = 0.0, rulings: bool = False) -> Piece:
    """The closed band between the ellipse (semi-axes a along u, b along v) and its outward offset at
    distance ``length``: rings are offset curves at depths s_k, each sampled at equal arc length and
    parametrised by the ellipse parameter t of the foot point (monotone along every ring of a convex curve).
    With ``waist_ratio`` < 1 the mesh is finer near the waist (spacing ``waist_ratio``·``spacing`` there,
    from ``fine_depth`` and growing linearly to ``spacing`` at ``refine_depth``): see ``circular_skirt``.

    ``rulings``: instead of offsetting alternate rings by half a spacing, consecutive rings share their
    points' foot parameters t, so the mesh has straight edges along the band's rulings (the ellipse's
    normals, along which a circular skirt's folds run) and along the rings, quads split by one diagonal;
    a new family of rulings starts (one zipped transition row) wherever the old one's spacing on a ring
    exceeds √``RULING_STRETCH``·h, at spacing h/√``RULING_STRETCH``."""
    if not (0 < b <= a and length > 0 and spacing > 0 and 0 < waist_ratio <= 1 and 0 <= fine_depth):
        raise ValueError(f"pattern piece {name}: need semi-axes 0 < b <= a, a positive length and spacing")
    fine = np.linspace(0.0, 2 * math.pi, 4097)
    foot = np.stack([a * np.cos(fine), b * np.sin(fine)], axis=1)
    normal = np.stack([b * np.cos(fine), a * np.sin(fine)], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    rings, uv, depth, feet = [], [], [], []
    t = None
    for k, (s, h) in enumerate(zip(*graded_depths(length, spacing, waist_ratio, refine_depth, fine_depth))):
        curve = foot + s * normal
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
        if rulings and t is not None:
            # keep the previous ring's rulings (straight normals in the pattern) while their spacing on this
            # ring stays within RULING_STRETCH of h; then start a new family at equal arc length
            gaps = np.diff(np.concatenate([np.interp(t, fine, arc), [arc[-1]]]))
            gaps[-1] += np.interp(t[0], fine, arc)
            if gaps.max() <= math.sqrt(RULING_STRETCH) * h:
                t = t.copy()
                rings.append(t)
                uv.append(np.stack([np.interp(t, fine, curve[:, 0]), np.interp(t, fine, curve[:, 1])], axis=1))
                depth.append(np.full(len(t), s))
                feet.append(np.stack([a * np.cos(t), b * np.sin(t)], axis=1))
                continue
        # a new family of rulings starts √RULING_STRETCH × closer than h, so its spacing stays within
        # h/√RULING_STRETCH … h·√RULING_STRETCH (about h on average) until the next one
        n = max(6, int(round(arc[-1] / h * (math.sqrt(RULING_STRETCH) if rulings else 1.0))))
        offset = 0.0 if rulings else 0.5 * (k % 2)  # the offset mesh: alternate rings offset by half a spacing
        target = (np.arange(n) + offset) * arc[-1] / n
        t = np.interp(target, arc, fine)
        rings.append(t)
        uv.append(np.stack([np.interp(t, fine, curve[:, 0]), np.interp(t, fine, curve[:, 1])], axis=1))
        depth.append(np.full(n, s))
        feet.append(np.stack([a * np.cos(t), b * np.sin(t)], axis=1))
    piece = _ringed_piece(name, rings, np.vstack(uv), np.concatenate(depth), periodic=True)
    piece.foot_uv = np.vstack(feet)
    return piece


RULING_STRETCH = 1.5  # a ruling-aligned band's spacing along a ring varies by up to this factor (see ellipse_band)


def _zip_rings(pa: np.ndarray, pb: np.ndarray, oa: int, ob: int, periodic: bool) -> list:
    """Triangles between an inner ring (angles ``pa``) and the next ring out (``pb``): walk both in φ and
    always advance the ring whose next point comes first. Triangles (A_i, B_j, A_i+1) and (A_i, B_j, B_j+1)
    are counter-clockwise for ρ outward and φ counter-clockwise."""
    na, nb = len(pa), len(pb)
    if periodic:
        # start both walks at angle phi0 and go once around
        pa_ext = np.concatenate([pa, pa[:1] + 2 * math.pi])
        pb_ext = np.concatenate([pb, pb[:1] + 2 * math.pi])
        ia = lambda i: oa + i % na  # noqa: E731
        ib = lambda j: ob + j % nb  # noqa: E731
        la, lb = na, nb
    else:
        pa_ext, pb_ext = pa, pb
        ia = lambda i: oa + i  # noqa: E731
        ib = lambda j: ob + j  # noqa: E731
        la, lb = na - 1, nb - 1
    tris = []
    i = j = 0
    while i < la or j < lb:
        if j >= lb or (i < la and pa_ext[i + 1] <= pb_ext[j + 1]):
            tris.append((ia(i), ib(j), ia(i + 1)))
            i += 1
        else:
            tris.append((ia(i), ib(j), ib(j + 1)))
            j += 1
    return tris


@dataclasses.dataclass
class Pattern:
    """The pieces of one garment and how they are sewn, and how they are placed on the body.

    ``seams``: (piece a, edge of a, piece b, edge of b): vertex k of the one edge is sewn to vertex k of the
    other. ``cone_sin``: the pieces are developments of a cone with half-opening angle α (sin α; 1 is the
    flat plane of a circular skirt); ``theta0[piece]``: the body angle (from +x, the wearer's left side) at
    which the piece's φ0 edge is placed."""

    garment: str
    pieces: list
    seams: list
    cone_sin: float
    theta0: dict
    waist_circumference: float
    length: float
    dims: dict = dataclasses.field(default_factory=dict)  # placement data of a garment (the dress's)


WAIST_RATIO = 1.0  # circular skirt: mesh spacing at the waist relative to the nominal one (1: uniform; see docs)
REFINE_DEPTH = 0.12  # m below the waist over which it grows back to the nominal spacing
FINE_DEPTH = 0.0  # m below the waist down to which it stays at the waist's spacing before growing
RULINGS = False  # circular skirt: mesh edges along the band's rulings (ellipse_band)


def circular_skirt(waist_a: float, waist_b: float, waist: float, length: float, spacing: float,
                   waist_ratio: float = WAIST_RATIO, refine_depth: float = REFINE_DEPTH,
                   fine_depth: float = FINE_DEPTH, rulings: bool = RULINGS) -> Pattern:
    """A full-circle skirt drafted to the body: one flat band around the waist ellipse (semi-axes
    ``waist_a``, ``waist_b``, perimeter ``waist``), ``length`` wide.

    ``waist_ratio`` < 1 makes the mesh finer just below the waist, where each ring of the band is much
    longer than the body's girth under it (a ring s below the waist is C + 2πs long), so the skirt gathers
    into folds right under the waistband. Tried at 0.5 over 12 cm (3 cm mesh): the largest compression
    stayed the same (3.1 %) and the stiff skirt had not settled after 8000 steps, so it is off by default.
    ``fine_depth`` keeps the fine spacing down to that depth before it grows; ``rulings`` aligns the mesh with
    the band's rulings (``ellipse_band``). Eighth round (docs/tryon.md, "Circular skirts' strain, eighth
    round"): at 2 cm, 1 cm down to 10 cm below the waist makes the limiter's bounds satisfiable near the
    settled yoke, but the default settle's residual grows with the finer rows (max 5.6–6.8 % against
    3.9–6.6 %), so both stay off by default."""
    piece = ellipse_band("skirt", waist_a, waist_b, length, spacing, waist_ratio, refine_depth, fine_depth,
                         rulings)
    return Pattern("skirt", [piece], [], cone_sin=1.0, theta0={"skirt": 0.0}, waist_circumference=waist,
                   length=length)


def _cumulative(values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """∫ values dx from x[0] to every x (trapezoids)."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(x))])


def developed_band(name: str, a: float, b: float, t0: float, t1: float, slope_sin: float, length: float,
                   spacing: float) -> Piece:
    """The flat development of the constant-slope surface over the arc t0 ≤ t ≤ t1 of the ellipse
    (a cos t, b sin t): the surface X(t, λ) = E(t) + λ·(sin β·n(t), −cos β) (n the ellipse's outward plan
    normal, λ the slant distance below it, 0 ≤ λ ≤ ``length``, sin β = ``slope_sin``).

    Its metric is dλ² + (1 + λ sin β κ)² ds² (s the arc length of the ellipse, κ its curvature), that of the
    band between the plane curve C(s) of curvature sin β·κ(s) and its offset curves C + λ·N: so the band is
    the surface's exact development (sin β = 1: the flat band of ``ellipse_band``; a circle: the annular
    sector of a cone). Rings are offset curves at λ_k (spacing ≈ h), sampled at equal arc length from t0 to
    t1 inclusive, so the ring ends lie on the rulings through E(t0) and E(t1) (the "start" and "end"
    edges, straight in the pattern). ``param`` is the ellipse parameter t of each vertex's foot point,
    ``depth`` its λ; ``foot_uv`` the foot in the pattern."""
    if not (0 < b <= a and t0 < t1 and 0 < slope_sin <= 1 and length > 0 and spacing > 0):
        raise ValueError(f"pattern piece {name}: need semi-axes 0 < b <= a, t0 < t1, 0 < sin β <= 1, "
                         "a positive length and spacing")
    t = np.linspace(t0, t1, 4097)
    speed = np.hypot(a * np.sin(t), b * np.cos(t))  # |dE/dt|
    s = _cumulative(speed, t)  # arc length of the waist
    psi = _cumulative(slope_sin * (a * b / speed**3), s)  # tangent angle of C: its curvature is sin β·κ
    psi -= 0.5 * psi[-1]  # symmetric about the pattern's v axis
    curve = np.stack([_cumulative(np.cos(psi), s), _cumulative(np.sin(psi), s)], axis=1)
    curve -= 0.5 * (curve[0] + curve[-1])
    normal = np.stack([np.sin(psi), -np.cos(psi)], axis=1)  # right of a counter-clockwise curve: outward
    rings, uv, depth, feet = [], [], [], []
    for lam in np.linspace(0.0, length, max(2, int(round(length / spacing)) + 1)):
        arc = s + lam * psi  # the ring's arc length ∫ (1 + λ sin β κ) ds, once its start is subtracted
        arc = arc - arc[0]
        n = max(2, int(round(arc[-1] / spacing)) + 1)
        tk = np.interp(np.linspace(0.0, arc[-1], n), arc, t)
        rings.append(tk)
        foot = np.stack([np.interp(tk, t, curve[:, 0]), np.interp(tk, t, curve[:, 1])], axis=1)
        nk = np.stack([np.interp(tk, t, normal[:, 0]), np.interp(tk, t, normal[:, 1])], axis=1)
        nk /= np.linalg.norm(nk, axis=1, keepdims=True)
        uv.append(foot + lam * nk)
        depth.append(np.full(n, lam))
        feet.append(foot)
    piece = _ringed_piece(name, rings, np.vstack(uv), np.concatenate(depth), periodic=False)
    piece.foot_uv = np.vstack(feet)
    return piece


def a_line_skirt(waist_a: float, waist_b: float, waist: float, slope_sin: float, length: float,
                 spacing: float) -> Pattern:
    """An A-line skirt drafted to the body: front and back panels sewn at both sides, each the development
    of half the constant-slope surface over the waist ellipse (semi-axes ``waist_a`` along x, ``waist_b``
    along y; perimeter ``waist``) with slope sin β = ``slope_sin`` (``developed_band``). The front panel
    spans ellipse parameters [0, π] (the wearer's left side, +x, through the front, +y, to the right), the
    back [π, 2π]; the side seams are the rulings at x = ±``waist_a``. The caller chooses the slope so that
    the surface clears the body (``sim.tryon.garment.a_line_slope``)."""
    front = developed_band("front", waist_a, waist_b, 0.0, math.pi, slope_sin, length, spacing)
    back = dataclasses.replace(front, name="back", param=front.param + math.pi,
                               edges={k: v.copy() for k, v in front.edges.items()})  # congruent halves
    seams = [("front", "end", "back", "start"), ("back", "end", "front", "start")]
    return Pattern("a-line", [front, back], seams, cone_sin=slope_sin, theta0={"front": 0.0, "back": math.pi},
                   waist_circumference=waist, length=length,
                   dims={"draft": "body", "waist_a": waist_a, "waist_b": waist_b})


def a_line_cone(waist: float, hip_half_width: float, hip_drop: float, length: float, spacing: float,
                 hip_ease: float = 0.015) -> Pattern:
    """The sixth round's A-line (kept for comparison): front and back panels sewn at both sides.

    The skirt is the truncated cone that has the waist measurement at the waist and clears the widest point
    of the hips (half-width ``hip_half_width``, ``hip_drop`` below the waist) by ``hip_ease``; each panel
    is the development of half of it, an annular sector of angle π·sin α with the cone's half-angle α."""
    r_w = waist / (2 * math.pi)
    tan_a = (hip_half_width + hip_ease - r_w) / hip_drop
    if tan_a <= 0:
        raise ValueError("the hip is not wider than the waist: an A-line skirt needs a flare")
    sin_a = tan_a / math.sqrt(1 + tan_a**2)
    rho_in = r_w / sin_a  # slant distance from the cone's apex to the waist
    half = math.pi * sin_a  # each panel spans half the development angle 2π sin α
    front = polar_piece("front", rho_in, rho_in + length, -0.5 * half, 0.5 * half, spacing)
    back = polar_piece("back", rho_in, rho_in + length, -0.5 * half, 0.5 * half, spacing)
    # front panel centred on +y (the wearer's front), back on -y; sides are seams at x = ±a
    seams = [("front", "end", "back", "start"), ("back", "end", "front", "start")]
    return Pattern("a-line", [front, back], seams, cone_sin=sin_a, theta0={"front": 0.0, "back": math.pi},
                   waist_circumference=waist, length=length)


def row_piece(name: str, half_width, length: float, spacing: float) -> Piece:
    """A flat panel hanging from a straight top edge: rows at depths d = 0 … ``length`` below it (u across,
    v = −d), row d spanning |u| ≤ ``half_width(d)`` at spacing ≈ h and the rows zipped into triangles (the
    polar zipper, rotated by 180°: the next row is the "outer" one, u the angle, so triangles stay
    counter-clockwise). ``half_width`` must be concave in d for the panel to be convex (its straight
    pattern distances are then paths in the cloth, which the attachments rely on). Edges: "waist" (the top
    row), "hem", "start" and "end" (the u < 0 and u > 0 end of every row, top to bottom)."""
    if not (length > 0 and spacing > 0):
        raise ValueError(f"pattern piece {name}: need a positive length and spacing")
    depths = np.linspace(0.0, length, max(2, int(round(length / spacing)) + 1))
    rows, uv = [], []
    for d in depths:
        w = float(half_width(d))
        n = max(2, int(round(2 * w / spacing)) + 1)
        u = np.linspace(-w, w, n)
        rows.append(u)
        uv.append(np.stack([u, np.full(n, -d)], axis=1))
    depth = np.concatenate([np.full(len(u), d) for u, d in zip(rows, depths)])
    return _ringed_piece(name, rows, np.vstack(uv), depth, periodic=False)


def shift_dress(shoulder_half: float, neck_half: float, width: float, armhole_depth: float, length: float,
                spacing: float) -> Pattern:
    """A sleeveless shift dress with a boat neckline: two equal panels (front, back) from the shoulder line
    to the hem. Each panel's top edge is the shoulder line, ``2·shoulder_half`` wide; its outer parts
    (``neck_half`` ≤ |u| ≤ ``shoulder_half``) are the shoulder seams and its middle the neckline. Over
    ``armhole_depth`` the panel widens to ``width`` (the armhole, left open; a sine, so the panel stays
    convex), and below it hangs straight (a shift) to the hem, sewn to the other panel at both sides.
    ``length``: pattern distance from the shoulder line to the hem."""
    if not (0 < neck_half < shoulder_half < width / 2 and 0 < armhole_depth < length):
        raise ValueError("dress pattern: need 0 < neck < shoulder half-widths < half the panel width and "
                         "an armhole shorter than the dress")

    def half_width(d):
        t = min(d / armhole_depth, 1.0)
        return shoulder_half + (width / 2 - shoulder_half) * math.sin(0.5 * math.pi * t)

    pieces = [row_piece(side, half_width, length, spacing) for side in ("front", "back")]
    for p in pieces:
        top = p.edges["waist"]
        u = p.uv[top, 0]
        arm_row = int(np.searchsorted(np.unique(p.depth), armhole_depth - 1e-9))
        # side seams: the row ends from the underarm down; shoulder seams ordered by increasing u
        p.edges["side_start"] = p.edges["start"][arm_row:]
        p.edges["side_end"] = p.edges["end"][arm_row:]
        p.edges["shoulder_plus"] = top[u >= neck_half - 1e-9]
        p.edges["shoulder_minus"] = top[u <= -neck_half + 1e-9]
    # the back panel is seen from behind (its +u is the wearer's right, −x), so its u < 0 shoulder meets
    # the front's u > 0 one, in reverse order, and its start side meets the front's end side
    pieces[1].edges["shoulder_minus_reversed"] = pieces[1].edges["shoulder_minus"][::-1]
    pieces[1].edges["shoulder_plus_reversed"] = pieces[1].edges["shoulder_plus"][::-1]
    seams = [("front", "side_end", "back", "side_start"), ("back", "side_end", "front", "side_start"),
             ("front", "shoulder_plus", "back", "shoulder_minus_reversed"),
             ("front", "shoulder_minus", "back", "shoulder_plus_reversed")]
    return Pattern("dress", pieces, seams, cone_sin=0.0, theta0={"front": 0.0, "back": math.pi},
                   waist_circumference=float("nan"), length=length)
