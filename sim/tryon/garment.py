"""A pattern cut, sewn and placed around the body: the garment's triangle mesh and its initial position.

Placement: a circular skirt is drafted around the body's waist ellipse, so it is laid flat, horizontally,
with its waist edge on the body's waist (the start of a Cusick drape, with the waist as the pedestal).
An A-line panel (seventh round) is the development of the constant-slope surface over the body's waist
ellipse (``patterns.developed_band``), so it is placed on that surface isometrically: pattern point (t, λ)
(foot on the waist at ellipse parameter t, λ below it along the ruling) goes to E(t) + λ·(sin β·n(t),
−cos β); its waist is the body's waist ellipse itself, and the slope is the least that keeps every
section of the surface outside the body's section at the same height by the ease (``a_line_slope``).
The older cone draft (``draft="cone"``) is wrapped onto its round cone, pattern point (ρ, φ) to body
angle θ = θ0 + (φ − φ0)/sin α, radius ρ sin α, height z_waist − (ρ − ρ_in) cos α, and its round waist is
then moved onto the elliptical one at equal arc length, the move fading out over ``WAIST_BLEND``.
The waistband vertices are pinned on the waist. Any remaining overlap with the body is removed by the
solver's contact projection before the first step.

The shift dress is hung from the body's shoulder line: its top row along the crest, the rows below on
pinched half-ellipses above the underarm and on an elliptical tube below it (``place_dress_panel``); that
is not isometric above the underarm, so the solver relaxes it first (``Garment.relax_passes``). Its
shoulder seams are pinned on the shoulder line; its attachments go to the nearest shoulder-seam point.

Sewing: seam vertex pairs are merged (the seam is a line of shared vertices, so bending and stretch act
across it like across any other edge; a real seam is stiffer, which this ignores).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim.tryon.body import ARMPIT_FRACTION, SHOULDER_FRACTION, SHOULDER_TOP_FRACTION, Body, ellipse_semi_axes
from sim.tryon.patterns import Pattern, a_line_cone, a_line_skirt, circular_skirt, shift_dress

WAIST_BLEND = 0.05  # m over which the cone A-line's waistband move onto the waist ellipse fades out
A_LINE_EASE = 0.003  # m: least horizontal clearance of the A-line's sections over the body's (see a_line_slope)
A_LINE_EASE_DEPTH = 0.03  # m below the waist over which that ease grows from 0 (the waistband lies on the body)
GARMENTS = ("skirt", "a-line", "dress")
DRESS_EASE = 0.10  # m: the dress's girth below the arms is the larger of bust and hip plus this
DRESS_ASPECT = 0.72  # depth/width of the elliptical tube the dress is placed on (the hip's)
NECK_WIDTH = 0.8  # the boat neckline's half-width, relative to the half-width of the body's flat top
CLEARANCE = 2.0e-3  # m: the dress's shoulder line is placed this far above the body
DRESS_RELAX_PASSES = 1000  # constraint passes that relax the dress's (non-isometric) placement
DEFAULT_LENGTH = 0.50  # m, waist to hem (knee length on the default body)
DEFAULT_SPACING = 0.02  # m, garment mesh spacing


@dataclasses.dataclass
class Garment:
    name: str
    positions: np.ndarray  # (n, 3) initial positions, m
    faces: np.ndarray  # (f, 3) int
    corner_uv: np.ndarray  # (f, 3, 2) flat pattern coordinates of each face's corners (rest shape), m
    pinned: np.ndarray  # (n,) bool: the waistband (skirts) or the shoulder seams (dress), held on the body
    anchor: np.ndarray  # (n, 3) the waist point nearest each vertex along the pattern (a pinned point)
    tether: np.ndarray  # (n,) distance to it in the flat pattern, m: no unstretched shape puts it farther
    waist: np.ndarray  # ordered vertex indices around the waistband (the dress: its pinned shoulder seams)
    hem: np.ndarray  # ordered vertex indices around the hem
    seams: int  # number of sewn vertex pairs
    pattern: Pattern
    # the placement is not isometric (the dress): the solver first relaxes it this many constraint passes
    # without gravity or velocity (sim.tryon.settle)
    relax_passes: int = 0

    @property
    def n_vertices(self) -> int:
        return len(self.positions)


def make_pattern(garment: str, body: Body, length: float, spacing: float, draft: str = "body",
                 grading: dict | None = None) -> Pattern:
    """``draft`` (A-line only): "body" (drafted to the body, the default) or "cone" (the round cone of the
    sixth round and before, kept for comparison). ``grading`` (circular skirt only): keyword arguments of
    ``patterns.circular_skirt`` that grade or align its mesh (``waist_ratio``, ``refine_depth``,
    ``fine_depth``, ``rulings``)."""
    m = body.measurements
    if grading and garment != "skirt":
        raise ValueError(f"mesh grading is for the circular skirt only, not '{garment}'")
    if garment == "skirt":
        a, b = body.section(body.waist_z)
        return circular_skirt(a, b, m.waist, length, spacing, **(grading or {}))
    if garment == "a-line":
        if draft == "cone":
            hip_a, _ = body.section(body.hip_z)
            return a_line_cone(m.waist, hip_a, body.waist_z - body.hip_z, length, spacing)
        if draft != "body":
            raise ValueError(f"unknown A-line draft '{draft}' (have: body, cone)")
        a, b = body.section(body.waist_z)
        return a_line_skirt(a, b, m.waist, a_line_slope(body, length), length, spacing)
    if garment == "dress":
        return dress_pattern(body, length, spacing)
    raise ValueError(f"unknown garment '{garment}' (have: {', '.join(GARMENTS)})")


def a_line_slope(body: Body, length: float, ease: float = A_LINE_EASE, ease_depth: float = A_LINE_EASE_DEPTH,
                 n_depths: int = 101) -> float:
    """sin β of the least-flared constant-slope surface over the waist ellipse that clears the body.

    At depth d below the waist the surface's section is the waist ellipse offset outward by d·tan β (the
    Minkowski sum with a disk), which contains a point iff the point's distance from the waist ellipse is at
    most d·tan β. So the surface clears the body's section at that height by e(d) iff d·tan β ≥ Δ(d) + e(d),
    with Δ(d) the largest distance of a point of the body's section from the waist ellipse (0 where the body
    is inside it) and e(d) = ``ease``·min(1, d/``ease_depth``); tan β is the largest of (Δ + e)/d over the
    skirt's length. On the default body it is set 6.5 cm below the waist, at the sides, where the hip curve
    is steepest (docs/tryon.md)."""
    a_w, b_w = body.section(body.waist_z)
    t = np.linspace(0.0, 0.5 * math.pi, 257)  # one quadrant: the body and the waist are symmetric in x and y
    waist = np.stack([a_w * np.cos(t), b_w * np.sin(t)], axis=1)
    angles = np.linspace(0.0, 0.5 * math.pi, 65)
    tan_b = 0.0
    for d in np.linspace(0.0, length, n_depths)[1:]:
        a, b = body.section(body.waist_z - d)
        pts = np.stack([a * np.cos(angles), b * np.sin(angles)], axis=1)
        outside = (pts[:, 0] / a_w) ** 2 + (pts[:, 1] / b_w) ** 2 > 1.0
        if not outside.any():
            continue
        gap = np.linalg.norm(pts[outside, None, :] - waist[None, :, :], axis=2).min(axis=1).max()
        tan_b = max(tan_b, (gap + ease * min(1.0, d / ease_depth)) / d)
    if tan_b <= 0:
        raise ValueError("the body is nowhere wider than the waist: an A-line skirt needs a flare")
    return float(tan_b / math.sqrt(1.0 + tan_b**2))


def dress_pattern(body: Body, length: float, spacing: float) -> Pattern:
    """A shift dress drafted to the body (``patterns.shift_dress``): shoulder points at 90 % of the
    shoulders' half-width, a boat neckline across the body's flat top (the mannequin has no neck), panels half of
    max(bust, hip) + ``DRESS_EASE`` wide; ``length`` is from the waist to the hem, as for the skirts. The
    armhole depth is the length of the placed profile at the front centre (so the centre is not stretched
    by the placement)."""
    h = body.measurements.height
    shoulder_half = 0.9 * body.section(SHOULDER_FRACTION * h)[0]
    top_a, _ = body.section(SHOULDER_TOP_FRACTION * h)
    girth = max(body.measurements.bust, body.measurements.hip) + DRESS_EASE
    tube_a, tube_b = ellipse_semi_axes(girth, DRESS_ASPECT)
    dims = {"shoulder_half": shoulder_half, "neck_half": NECK_WIDTH * top_a, "neck_front": 0.0,
            "tube_a": tube_a, "tube_b": tube_b, "z_arm": ARMPIT_FRACTION * h, "armhole_depth": 1.0}
    t = np.linspace(0.0, 1.0, 201)
    centre = _dress_profile(body, dims, np.zeros_like(t), t, np.full_like(t, tube_b))
    dims["armhole_depth"] = float(np.linalg.norm(np.diff(centre[:, 1:], axis=0), axis=1).sum())
    total = dims["armhole_depth"] + dims["z_arm"] - (body.waist_z - length)
    pattern = shift_dress(shoulder_half, dims["neck_half"], girth / 2, dims["armhole_depth"], total, spacing)
    pattern.dims = dims
    return pattern


def _dress_profile(body: Body, dims: dict, x: np.ndarray, t: np.ndarray, y_tube: np.ndarray) -> np.ndarray:
    """Front placement of dress points above the underarm: at fraction t ∈ [0, 1] of the armhole depth,
    plan position x and tube depth ``y_tube`` (for t = 1), returns (x, y, z). The top row (t = 0) lies on
    the shoulder line (y = 0; in front of the neck inside the neckline), then the fabric comes forward
    (pinched tube, depth sin(πt/2)·y_tube) and down (z eases from the shoulder line to the underarm as
    1 − cos(πt/2)), never closer to the body than 1 cm."""
    neck = dims["neck_front"] * np.clip(1.0 - (x / dims["neck_half"]) ** 2, 0.0, None)
    top_y = neck
    z_top = body.top_height(x, top_y)
    z_top = np.where(np.isfinite(z_top), z_top, SHOULDER_FRACTION * body.measurements.height) + CLEARANCE
    z = z_top - (z_top - dims["z_arm"]) * (1.0 - np.cos(0.5 * math.pi * t))
    y = np.maximum(np.sin(0.5 * math.pi * t) * y_tube, neck * (1.0 - t))
    y = np.where(t > 0, np.maximum(y, body.half_depth(x, z) + 0.01), y)  # the top row lies on the line
    return np.stack([x, y, z], axis=1)


def _half_ellipse(a: float, b: float, s: np.ndarray) -> np.ndarray:
    """Points at arc length s from (−a, 0) along the upper half of the ellipse (a, b) to (a, 0)."""
    theta = np.linspace(math.pi, 0.0, 2001)
    pts = np.stack([a * np.cos(theta), b * np.sin(theta)], axis=1)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], axis=1)


def _half_width_a(w: float, b: float) -> float:
    """Semi-axis a of the ellipse (a, b) whose upper half is 2w long (bisection; b < w)."""
    theta = np.linspace(math.pi, 0.0, 801)
    lo, hi = 0.0, w
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        arc = np.linalg.norm(np.diff(np.stack([mid * np.cos(theta), b * np.sin(theta)], 1), axis=0), axis=1).sum()
        lo, hi = (mid, hi) if arc < 2 * w else (lo, mid)
    return 0.5 * (lo + hi)


def place_dress_panel(piece, body: Body, dims: dict, back: bool) -> np.ndarray:
    """3-D positions of a dress panel (front: +y; the back panel is the front mirrored in x and y, seen
    from behind). Each row at depth d is laid along the upper half of an ellipse as long as the row (so
    rows are not stretched): a pinched one (depth sin(πt/2)·tube depth) above the underarm, the dress's
    elliptical tube below it (vertical generators: isometric). Not isometric above the underarm; the
    solver relaxes it (``relax_passes``)."""
    out = np.zeros((len(piece.uv), 3))
    d_arm = dims["armhole_depth"]
    for k in np.unique(piece.ring):
        idx = np.flatnonzero(piece.ring == k)
        u = piece.uv[idx, 0]
        d = float(piece.depth[idx[0]])
        w = float(u.max())
        t = min(d / d_arm, 1.0)
        b_row = math.sin(0.5 * math.pi * t) * dims["tube_b"]
        a_row = _half_width_a(w, b_row) if b_row > 0 else w
        xy = _half_ellipse(a_row, b_row, u + w)
        if t == 0.0:  # the shoulder line: along the crest of the body at equal 3-D arc length
            xs = np.linspace(-1.2 * w, 1.2 * w, 1201)
            zs = _dress_profile(body, dims, xs, np.zeros_like(xs), np.zeros_like(xs))[:, 2]
            arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xs), np.diff(zs)))])
            arc -= np.interp(0.0, xs, arc)
            xy = np.column_stack([np.interp(u, arc, xs), np.zeros(len(u))])
        if t == 0.0:
            pts = _dress_profile(body, dims, xy[:, 0], np.zeros(len(u)), np.zeros(len(u)))
        elif t < 1.0:
            y_tube = xy[:, 1] / max(math.sin(0.5 * math.pi * t), 1e-12)
            pts = _dress_profile(body, dims, xy[:, 0], np.full(len(u), t), y_tube)
        else:
            z = dims["z_arm"] - (d - d_arm)
            pts = np.column_stack([xy, np.full(len(u), z)])
            pts[:, 1] = np.maximum(pts[:, 1], body.half_depth(pts[:, 0], pts[:, 2]) + 0.01)
        out[idx] = pts
    if back:
        out[:, :2] *= -1.0
    return out


def make_garment(garment: str, body: Body, length: float = DEFAULT_LENGTH, spacing: float = 0.02,
                 seed: int = 0, perturbation: float = 2e-3, draft: str = "body",
                 grading: dict | None = None) -> Garment:
    """Cut, place and sew ``garment`` for ``body``. ``perturbation``: amplitude (m) of a seeded smooth
    vertical waviness that breaks the symmetry, as a hand-placed garment is never perfect. ``draft``: the
    A-line's pattern ("body" or the older "cone", ``make_pattern``); ``grading``: the circular skirt's mesh
    grading (``make_pattern``)."""
    if not (0.1 <= length <= 0.95 * body.waist_z):
        raise ValueError(f"garment length {length} m must be between 0.1 m and the waist height")
    pattern = make_pattern(garment, body, length, spacing, draft=draft, grading=grading)
    sin_a, cos_a = pattern.cone_sin, math.sqrt(max(0.0, 1 - pattern.cone_sin**2))
    r_w = pattern.waist_circumference / (2 * math.pi)
    rng = np.random.default_rng(seed)
    harmonics = rng.integers(2, 13, size=4)
    phases = rng.uniform(0, 2 * math.pi, size=4)
    pos, uv, faces, offsets, anchors, tethers = [], [], [], {}, [], []
    n = 0
    for piece in pattern.pieces:
        offsets[piece.name] = n
        depth = piece.depth  # distance from the waist along the pattern
        if pattern.garment == "dress":  # hung from the shoulder line: placed, then relaxed by the solver
            x = place_dress_panel(piece, body, pattern.dims, back=piece.name == "back")
            theta = np.arctan2(x[:, 1], x[:, 0])
            # attachments to the nearest shoulder-seam point of the same panel (the panel is convex, so
            # the straight pattern distance is a path in the cloth); the seam's own points have 0
            seam = np.concatenate([piece.edges["shoulder_plus"], piece.edges["shoulder_minus"]])
            dist = np.linalg.norm(piece.uv[:, None, :] - piece.uv[seam][None, :, :], axis=2)
            nearest = seam[dist.argmin(axis=1)]
            anchors.append(x[nearest])
            depth = dist.min(axis=1)
        elif pattern.dims.get("draft") == "body":  # the A-line's constant-slope surface: isometric
            a_w, b_w = pattern.dims["waist_a"], pattern.dims["waist_b"]
            t = piece.param
            n_plan = np.stack([b_w * np.cos(t), a_w * np.sin(t)], axis=1)
            n_plan /= np.linalg.norm(n_plan, axis=1, keepdims=True)
            foot = np.column_stack([a_w * np.cos(t), b_w * np.sin(t), np.full(len(t), body.waist_z)])
            x = foot + np.column_stack([(depth * sin_a)[:, None] * n_plan, -depth * cos_a])
            theta = np.arctan2(x[:, 1], x[:, 0])
            anchors.append(foot)
        elif piece.rho is None:  # a flat piece drafted around the waist: lay it out as cut
            x = np.column_stack([piece.uv, np.full(len(depth), body.waist_z)])
            theta = np.arctan2(x[:, 1], x[:, 0])
            anchors.append(np.column_stack([piece.foot_uv, np.full(len(depth), body.waist_z)]))
        else:  # a cone development: wrap it, then move its round waist onto the elliptical one
            theta = pattern.theta0[piece.name] + (piece.param - piece.param.min()) / sin_a
            r = piece.rho * sin_a
            x = np.stack([r * np.cos(theta), r * np.sin(theta), body.waist_z - depth * cos_a], axis=1)
            shift = body.waist_point(theta) - np.stack([r_w * np.cos(theta), r_w * np.sin(theta),
                                                        np.full_like(theta, body.waist_z)], axis=1)
            x += shift * np.clip(1 - depth / WAIST_BLEND, 0, 1)[:, None]
            anchors.append(body.waist_point(theta))
        tethers.append(depth)
        wave = sum(np.cos(k * theta + p) for k, p in zip(harmonics, phases)) / 4
        # along the surface's normal (the cone's or the A-line's; vertical for the flat skirt; horizontal for
        # the dress's tube), so that to first order it stretches nothing
        plan = n_plan if pattern.dims.get("draft") == "body" else np.column_stack([np.cos(theta), np.sin(theta)])
        normal = np.column_stack([cos_a * plan, np.full_like(theta, sin_a)])
        x += normal * (perturbation * wave * (depth / max(depth.max(), 1e-9)) ** 2)[:, None]
        pos.append(x)
        uv.append(piece.uv)
        faces.append(piece.faces + n)
        n += len(x)
    positions, all_uv, faces = np.vstack(pos), np.vstack(uv), np.vstack(faces)
    anchor, tether = np.vstack(anchors), np.concatenate(tethers)
    corner_uv = all_uv[faces]
    # sew: every vertex of a seam's second edge becomes the matching vertex of its first edge
    target = np.arange(n)
    seams = 0
    pieces = {p.name: p for p in pattern.pieces}
    for a, ea, b, eb in pattern.seams:
        ia = pieces[a].edges[ea] + offsets[a]
        ib = pieces[b].edges[eb] + offsets[b]
        if len(ia) != len(ib):
            raise ValueError(f"seam {a}.{ea}-{b}.{eb}: {len(ia)} and {len(ib)} vertices do not match")
        target[ib] = ia
        seams += len(ia)
    target = target[target]  # a vertex on two seams (a corner) follows both merges
    keep = np.unique(target)
    new_index = np.full(n, -1)
    new_index[keep] = np.arange(len(keep))
    remap = new_index[target]
    faces = remap[faces]
    positions, anchor, tether = positions[keep], anchor[keep], tether[keep]

    def loop(edge: str) -> np.ndarray:
        order = []
        for piece in pattern.pieces:  # pieces are listed in body-angle order
            for v in remap[piece.edges[edge] + offsets[piece.name]]:
                if not order or order[-1] != v:
                    order.append(v)
        if len(order) > 1 and order[0] == order[-1]:
            order.pop()
        return np.asarray(order)

    hem = loop("hem")
    if garment == "dress":  # held by its shoulder seams on the shoulder line (and by contact elsewhere)
        held = [remap[pieces["front"].edges[e] + offsets["front"]] for e in ("shoulder_minus", "shoulder_plus")]
        waist = np.concatenate(held)
    else:
        waist = loop("waist")
    pinned = np.zeros(len(positions), dtype=bool)
    pinned[waist] = True
    return Garment(name=garment, positions=positions, faces=faces, corner_uv=corner_uv, pinned=pinned,
                   anchor=anchor, tether=tether, waist=waist, hem=hem, seams=seams, pattern=pattern,
                   relax_passes=DRESS_RELAX_PASSES if garment == "dress" else 0)
