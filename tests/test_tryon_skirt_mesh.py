"""The circular skirt's mesh options (eighth round, docs/tryon.md "Circular skirts' strain, eighth round"):
a graded band (finer in the yoke, with a plateau) and a ruling-aligned band. Geometry only: fast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.tryon.body import make_body
from sim.tryon.garment import make_garment, make_pattern
from sim.tryon.patterns import RULING_STRETCH, ellipse_band, graded_depths

A, B, LENGTH, H = 0.127, 0.095, 0.5, 0.02


def _ellipse_perimeter(a: float, b: float) -> float:
    t = np.linspace(0.0, 2 * math.pi, 20001)
    return float(np.linalg.norm(np.diff(np.stack([a * np.cos(t), b * np.sin(t)], 1), axis=0), axis=1).sum())


def _check_band(piece) -> np.ndarray:
    """Counter-clockwise triangles, a topological annulus, the Steiner area L·P + πL² of the offset band;
    returns the pattern edge lengths."""
    tri = piece.uv[piece.faces]
    cross = ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
             - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
    assert (cross > 0).all()
    edges = {tuple(sorted(e)) for f in piece.faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert len(piece.uv) - len(edges) + len(piece.faces) == 0  # Euler characteristic of an annulus
    area = 0.5 * cross.sum()
    # chords inscribed in the curved rings lose a little area (~h²κ/12 per unit length)
    assert area == pytest.approx(LENGTH * _ellipse_perimeter(A, B) + math.pi * LENGTH**2, rel=5e-3)
    return np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)


def test_graded_depths_follow_the_plateau_then_grow():
    s, h = graded_depths(LENGTH, H, 0.5, 0.20, fine_depth=0.10)
    gaps = np.diff(s)
    assert s[0] == 0.0 and s[-1] == pytest.approx(LENGTH)
    assert np.allclose(gaps[s[1:] <= 0.10], 0.01, rtol=0.03)  # the plateau: half the spacing
    assert np.allclose(gaps[s[:-1] >= 0.20], 0.02, rtol=0.03)  # below the grading: the nominal spacing
    grow = gaps[(s[:-1] > 0.10) & (s[1:] < 0.20)]
    assert len(grow) >= 3 and (np.diff(grow) > 0).all()
    # no plateau gives back the earlier linear grading from the waist
    s0, _ = graded_depths(LENGTH, H, 0.5, 0.12)
    assert np.diff(s0)[0] == pytest.approx(0.01, rel=0.1) and np.diff(s0)[-1] == pytest.approx(0.02, rel=0.03)


def test_graded_band_is_fine_in_the_yoke_only():
    piece = ellipse_band("skirt", A, B, LENGTH, H, waist_ratio=0.5, refine_depth=0.20, fine_depth=0.10)
    lengths = _check_band(piece)
    depth = piece.depth[piece.faces].max(axis=1)
    # the rings of the plateau are sampled at its spacing along the ring too
    for k in np.unique(piece.ring[piece.depth <= 0.10]):
        ring_uv = piece.uv[piece.ring == k]
        gap = np.linalg.norm(np.diff(np.vstack([ring_uv, ring_uv[:1]]), axis=0), axis=1)
        assert gap.max() < 1.1 * 0.01
    assert lengths[depth <= 0.10].max() < 1.6 * 0.01  # triangles of the yoke: 1 cm legs (diagonals < √2)
    assert lengths[depth > 0.21].min() > 0.9 * H


def test_ruling_band_has_straight_rulings_and_bounded_spacing():
    piece = ellipse_band("skirt", A, B, LENGTH, H, rulings=True)
    _check_band(piece)
    ring_t = [piece.param[piece.ring == k] for k in np.unique(piece.ring)]
    shared = 0
    for k in range(len(ring_t) - 1):
        if len(ring_t[k]) == len(ring_t[k + 1]) and np.array_equal(ring_t[k], ring_t[k + 1]):
            shared += 1
            ia, ib = np.flatnonzero(piece.ring == k), np.flatnonzero(piece.ring == k + 1)
            d = piece.uv[ib] - piece.uv[ia]
            t = ring_t[k]
            normal = np.stack([B * np.cos(t), A * np.sin(t)], 1)
            normal /= np.linalg.norm(normal, axis=1, keepdims=True)
            # the edge between the two rings is the ruling: along the ellipse's normal at t
            assert np.abs(d[:, 0] * normal[:, 1] - d[:, 1] * normal[:, 0]).max() < 1e-3 * H
            edge_set = {tuple(sorted(e)) for f in piece.faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
            assert all((int(a), int(b)) in edge_set for a, b in zip(ia, ib))
    assert shared >= len(ring_t) // 2  # most rows are aligned; the others start a new family of rulings
    root = math.sqrt(RULING_STRETCH)
    for k, t in enumerate(ring_t):
        ring_uv = piece.uv[piece.ring == k]
        gap = np.linalg.norm(np.diff(np.vstack([ring_uv, ring_uv[:1]]), axis=0), axis=1)
        assert gap.max() <= 1.02 * root * H and gap.min() >= 0.98 * H / root / 1.1


def test_grading_reaches_the_garment_and_is_refused_elsewhere():
    body = make_body(None)
    uniform = make_garment("skirt", body, length=0.3, spacing=0.04)
    graded = make_garment("skirt", body, length=0.3, spacing=0.04,
                          grading={"waist_ratio": 0.5, "fine_depth": 0.08, "refine_depth": 0.16})
    assert graded.n_vertices > uniform.n_vertices
    # the waistband is still the body's waist, pinned, with the waist measurement's girth
    band = graded.positions[graded.waist]
    girth = np.linalg.norm(np.diff(np.vstack([band, band[:1]]), axis=0), axis=1).sum()
    assert girth == pytest.approx(body.measurements.waist, rel=0.01)
    assert graded.pinned.sum() == len(graded.waist)
    with pytest.raises(ValueError, match="circular skirt only"):
        make_pattern("a-line", body, 0.3, 0.04, grading={"waist_ratio": 0.5})
