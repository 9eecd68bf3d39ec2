"""A pattern cut, sewn and placed around the body: the garment's triangle mesh and its initial position.

Placement: a circular skirt is drafted around the body's waist ellipse, so it is laid flat, horizontally,
with its waist edge on the body's waist (the start of a Cusick drape, with the waist as the pedestal).
An A-line panel is the development of a cone about the body's vertical axis, so it is wrapped onto that
cone isometrically: pattern point (ρ, φ) goes to body angle θ = θ0 + (φ − φ0)/sin α, radius ρ sin α,
height z_waist − (ρ − ρ_in) cos α; its waist (a circle of circumference = the waist measurement) is then
moved onto the body's elliptical waist at equal arc length, the move fading out over ``WAIST_BLEND`` so
the initial state is smooth. The waistband vertices are pinned on the waist. Any remaining overlap with
the body is removed by the solver's contact projection before the first step.

Sewing: seam vertex pairs are merged (the seam is a line of shared vertices, so bending and stretch act
across it like across any other edge; a real seam is stiffer, which this ignores).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim.tryon.body import Body
from sim.tryon.patterns import Pattern, a_line_skirt, circular_skirt

WAIST_BLEND = 0.05  # m over which the waistband's move onto the waist ellipse fades out
GARMENTS = ("skirt", "a-line")
DEFAULT_LENGTH = 0.50  # m, waist to hem (knee length on the default body)
DEFAULT_SPACING = 0.02  # m, garment mesh spacing


@dataclasses.dataclass
class Garment:
    name: str
    positions: np.ndarray  # (n, 3) initial positions, m
    faces: np.ndarray  # (f, 3) int
    corner_uv: np.ndarray  # (f, 3, 2) flat pattern coordinates of each face's corners (rest shape), m
    pinned: np.ndarray  # (n,) bool: the waistband, held on the body's waist
    anchor: np.ndarray  # (n, 3) the waist point nearest each vertex along the pattern (a pinned point)
    tether: np.ndarray  # (n,) distance to it in the flat pattern, m: no unstretched shape puts it farther
    waist: np.ndarray  # ordered vertex indices around the waistband
    hem: np.ndarray  # ordered vertex indices around the hem
    seams: int  # number of sewn vertex pairs
    pattern: Pattern

    @property
    def n_vertices(self) -> int:
        return len(self.positions)


def make_pattern(garment: str, body: Body, length: float, spacing: float) -> Pattern:
    m = body.measurements
    if garment == "skirt":
        a, b = body.section(body.waist_z)
        return circular_skirt(a, b, m.waist, length, spacing)
    if garment == "a-line":
        hip_a, _ = body.section(body.hip_z)
        return a_line_skirt(m.waist, hip_a, body.waist_z - body.hip_z, length, spacing)
    raise ValueError(f"unknown garment '{garment}' (have: {', '.join(GARMENTS)})")


def make_garment(garment: str, body: Body, length: float = DEFAULT_LENGTH, spacing: float = 0.02,
                 seed: int = 0, perturbation: float = 2e-3) -> Garment:
    """Cut, place and sew ``garment`` for ``body``. ``perturbation``: amplitude (m) of a seeded smooth
    vertical waviness that breaks the symmetry, as a hand-placed garment is never perfect."""
    if not (0.1 <= length <= 0.95 * body.waist_z):
        raise ValueError(f"garment length {length} m must be between 0.1 m and the waist height")
    pattern = make_pattern(garment, body, length, spacing)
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
        if piece.rho is None:  # a flat piece drafted around the waist: lay it out as cut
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
        # along the cone's normal (vertical for the flat skirt), so that to first order it stretches nothing
        normal = np.stack([cos_a * np.cos(theta), cos_a * np.sin(theta), np.full_like(theta, sin_a)], axis=1)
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

    waist, hem = loop("waist"), loop("hem")
    pinned = np.zeros(len(positions), dtype=bool)
    pinned[waist] = True
    return Garment(name=garment, positions=positions, faces=faces, corner_uv=corner_uv, pinned=pinned,
                   anchor=anchor, tether=tether, waist=waist, hem=hem, seams=seams, pattern=pattern)
