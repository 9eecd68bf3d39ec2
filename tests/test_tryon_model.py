"""Try-on physics pieces against analytic cases: the bending energy means B (N·m), patterns, body, sewing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.body import BodyError, BodyMeasurements, ellipse_semi_axes, make_body
from sim.tryon.garment import make_garment
from sim.tryon.metrics import convex_hull_perimeter, hem_profile
from sim.tryon.model import bending_energy, bending_stencils, build_model, triangle_areas
from sim.tryon.patterns import ellipse_band, graded_depths, polar_piece


def _roll_onto_cylinder(uv: np.ndarray, radius: float, angle: float) -> np.ndarray:
    """Isometric map of the plane onto a cylinder of the given radius whose axis is at ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    u, v = uv[:, 0] * c + uv[:, 1] * s, -uv[:, 0] * s + uv[:, 1] * c
    return np.stack([radius * np.sin(u / radius), v, radius * (1 - np.cos(u / radius))], axis=1)


@pytest.mark.parametrize("spacing, tolerance", [(0.03, 0.015), (0.015, 0.004)])
@pytest.mark.parametrize("radius", [0.1, 0.3])
@pytest.mark.parametrize("angle", [0.0, 0.7])
def test_bending_energy_of_a_cylinder_is_half_B_kappa_squared_per_area(spacing, tolerance, radius, angle):
    """A flat pattern rolled (isometrically) onto a cylinder of curvature 1/R stores ½ B/R² per unit area of
    the vertices that carry bending, in any direction, and less error at finer spacing."""
    piece = polar_piece("annulus", 0.11, 0.61, 0.0, 2 * math.pi, spacing)
    n = len(piece.uv)
    start, column, weight, rows = bending_stencils(piece.faces, piece.uv[piece.faces], n)
    area = np.zeros(n)
    np.add.at(area, piece.faces.ravel(), np.repeat(triangle_areas(piece.uv[piece.faces]) / 3, 3))
    B = 2.3e-5
    flat = np.column_stack([piece.uv, np.zeros(n)])
    assert bending_energy(flat, start, column, weight, B) < 1e-12 * B  # flat costs nothing
    rolled = _roll_onto_cylinder(piece.uv, radius, angle)
    expected = 0.5 * B / radius**2 * area[rows].sum()
    assert bending_energy(rolled, start, column, weight, B) == pytest.approx(expected, rel=tolerance)


def test_bending_energy_is_invariant_to_rigid_motion_and_quadratic():
    piece = ellipse_band("band", 0.13, 0.095, 0.3, 0.03)
    n = len(piece.uv)
    start, column, weight, _ = bending_stencils(piece.faces, piece.uv[piece.faces], n)
    rng = np.random.default_rng(1)
    x = np.column_stack([piece.uv, np.zeros(n)]) + 0.01 * rng.standard_normal((n, 3))
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    e = bending_energy(x, start, column, weight, 1.0)
    assert bending_energy(x @ q.T + [0.3, -1.0, 2.0], start, column, weight, 1.0) == pytest.approx(e, rel=1e-9)
    flat = np.column_stack([piece.uv, np.zeros(n)])
    assert bending_energy(flat + 2 * (x - flat), start, column, weight, 1.0) == pytest.approx(4 * e, rel=1e-9)


def test_patterns_tile_their_regions():
    sector = polar_piece("panel", 0.4, 0.9, -0.3, 0.3, 0.02)
    area = triangle_areas(sector.uv[sector.faces]).sum()
    assert area == pytest.approx(0.5 * (0.9**2 - 0.4**2) * 0.6, rel=2e-3)
    band = ellipse_band("band", 0.127, 0.095, 0.5, 0.02)
    perimeter = np.linalg.norm(np.diff(np.vstack([band.uv[band.edges["waist"]], band.uv[band.edges["waist"][:1]]]),
                                       axis=0), axis=1).sum()
    # offset band of a convex curve: area = P·L + π L²
    assert triangle_areas(band.uv[band.faces]).sum() == pytest.approx(perimeter * 0.5 + math.pi * 0.25, rel=3e-3)


def test_body_is_closed_and_has_the_measured_girths():
    m = BodyMeasurements(height=1.70, bust=0.92, waist=0.72, hip=1.00)
    body = make_body(m, ring_spacing=0.02, n_around=48)
    mesh = body.trimesh()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    for z, girth in ((body.waist_z, m.waist), (body.hip_z, m.hip)):
        a, b = body.section(z)
        t = np.linspace(0, 2 * np.pi, 20001)
        perimeter = np.linalg.norm(np.diff(np.stack([a * np.cos(t), b * np.sin(t)], 1), axis=0), axis=1).sum()
        assert perimeter == pytest.approx(girth, rel=1e-4)
    a, b = ellipse_semi_axes(1.0, 0.6)
    assert b == pytest.approx(0.6 * a)
    with pytest.raises(BodyError):
        BodyMeasurements.parse("height=168")  # centimetres, not metres
    with pytest.raises(BodyError):
        BodyMeasurements.parse("waist=abc")


@pytest.mark.parametrize("garment", ["skirt", "a-line"])
def test_garment_is_sewn_placed_without_strain_and_fits_the_waist(garment):
    body = make_body(ring_spacing=0.02, n_around=48)
    g = make_garment(garment, body, spacing=0.03)
    model = build_model(g, ClothParams.from_bending_length(0.02))
    # one connected piece: sewn seams leave no duplicate vertices along the sides
    import trimesh

    mesh = trimesh.Trimesh(g.positions, g.faces, process=False)
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.euler_number == 0  # a tube (annulus topology): waist and hem are the two boundary loops
    if garment == "a-line":
        assert g.seams > 0
    waist = g.positions[g.waist]
    band = np.linalg.norm(np.diff(np.vstack([waist, waist[:1]]), axis=0), axis=1).sum()
    assert band == pytest.approx(body.measurements.waist, rel=0.01)
    strain = np.linalg.norm(g.positions[model.edges[:, 0]] - g.positions[model.edges[:, 1]], axis=1) / model.rest_length - 1
    # both are placed isometrically (the A-line drafted to the body needs no waist blend since the seventh
    # round): only chords and the 2 mm waviness, well inside ±1 %
    assert np.abs(strain).max() < 6e-3
    # every vertex is its pattern distance from its anchor on the waist (along the flat band or the ruling)
    assert np.linalg.norm(g.positions - g.anchor, axis=1) == pytest.approx(g.tether, abs=2.5e-3)
    assert np.all(g.tether >= 0) and np.all(g.tether[g.pinned] == 0)
    assert model.dt <= model.dt_bending_limit


def test_hem_measures_of_known_curves():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = np.stack([0.3 * np.cos(t), 0.3 * np.sin(t), np.zeros_like(t)], 1)
    assert convex_hull_perimeter(circle[:, :2]) == pytest.approx(2 * np.pi * 0.3, rel=1e-3)
    assert hem_profile(circle) == pytest.approx(np.full(360, 0.3), rel=1e-3)
    from scanner_io.metrics import find_nodes

    wavy = np.stack([(0.3 + 0.03 * np.cos(7 * t)) * np.cos(t), (0.3 + 0.03 * np.cos(7 * t)) * np.sin(t), 0 * t], 1)
    assert len(find_nodes(hem_profile(wavy))) == 7


def test_circular_skirt_mesh_is_finer_at_the_waist():
    """The band's rings follow h(s) = h·(r + (1 − r)·min(s/D, 1)): spacing r·h at the waist, h from D on,
    both along the band (ring gaps) and around it (vertices per ring), and the rings still span the band."""
    h, ratio, depth, length = 0.03, 0.5, 0.12, 0.4
    s, local = graded_depths(length, h, ratio, depth)
    assert s[0] == 0.0 and s[-1] == pytest.approx(length)
    gaps = np.diff(s)
    assert gaps[0] == pytest.approx(ratio * h, rel=0.15)
    assert gaps[-1] == pytest.approx(h, rel=0.15)
    assert np.all(np.diff(gaps[s[1:] < depth]) > -1e-9)  # coarsens monotonically down to the depth D
    piece = ellipse_band("skirt", 0.13, 0.10, length, h, ratio, depth)
    uniform = ellipse_band("skirt", 0.13, 0.10, length, h)
    waist_ring, hem_ring = (piece.ring == 0).sum(), (piece.ring == piece.ring.max()).sum()
    assert waist_ring == pytest.approx(2 * (uniform.ring == 0).sum(), abs=1)
    assert hem_ring == (uniform.ring == uniform.ring.max()).sum()
    waist = piece.uv[piece.edges["waist"]]
    perimeter = np.linalg.norm(np.diff(np.vstack([waist, waist[:1]]), axis=0), axis=1).sum()
    # the graded rings still tile the offset band: area = P·L + π L²
    assert triangle_areas(piece.uv[piece.faces]).sum() == pytest.approx(perimeter * length + math.pi * length**2,
                                                                        rel=3e-3)


def test_principal_stretches_of_known_deformations():
    """σ₁ ≥ σ₂ of F against the flat pattern: a rotated anisotropic stretch gives its two factors exactly,
    and a pure shear, which leaves the axis-aligned edges of a grid unstretched, is caught by them."""
    from sim.tryon.model import principal_stretches

    piece = polar_piece("sector", 0.3, 0.6, 0.0, 1.0, 0.05)
    flat = np.column_stack([piece.uv, np.zeros(len(piece.uv))])
    q, _ = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))
    stretched = (flat * [1.015, 0.99, 1.0]) @ q.T
    sigma = principal_stretches(stretched, piece.faces, piece.uv[piece.faces])
    np.testing.assert_allclose(sigma, np.tile([1.015, 0.99], (len(sigma), 1)), atol=1e-9)
    gamma = 0.04
    sheared = flat + np.column_stack([gamma * flat[:, 1], 0 * flat[:, 0], 0 * flat[:, 0]])
    sigma = principal_stretches(sheared, piece.faces, piece.uv[piece.faces])
    root = math.sqrt(4 + gamma**2)
    expected = [math.sqrt((2 + gamma**2 + gamma * root) / 2), math.sqrt((2 + gamma**2 - gamma * root) / 2)]
    np.testing.assert_allclose(sigma, np.tile(expected, (len(sigma), 1)), atol=1e-9)


@pytest.mark.parametrize("scale", [1.06, 0.94])
def test_triangle_strain_limit_brings_a_free_sheet_within_its_bounds(scale):
    """The limiting kernel (Gauss–Seidel over triangle colours) takes a sheet stretched or compressed by 6 %
    (and a little sheared) back within [1 − 1.9 %, 1 + 1 %] in every direction of every triangle. (Slowly:
    ~200 passes for this 20 cm sector; a settle makes 4 per step.)"""
    import warp as wp

    from sim.tryon import kernels as K
    from sim.tryon.model import colour_edges, principal_stretches, rest_frames
    from sim.tryon.settle import load_kernels

    load_kernels("cpu")
    piece = polar_piece("sector", 0.3, 0.5, 0.0, 1.0, 0.03)
    faces, corner_uv = piece.faces, piece.uv[piece.faces]
    colour = colour_edges(faces, len(piece.uv))
    order = np.argsort(colour, kind="stable")
    start = np.searchsorted(colour[order], np.arange(colour.max() + 2))
    dm, dm_inv = rest_frames(corner_uv[order])
    u, v = piece.uv[:, 0], piece.uv[:, 1]
    x0 = np.column_stack([scale * u + 0.02 * v, scale * v, 0.01 * np.sin(20 * u)])
    assert (np.abs(principal_stretches(x0, faces, corner_uv) - 1) > 0.05).any()
    x = wp.array(x0.astype(np.float32), dtype=wp.vec3)
    args = [wp.ones(len(u), dtype=float), wp.array(faces[order].astype(np.int32), dtype=wp.int32),
            wp.array(dm.astype(np.float32), dtype=wp.mat22), wp.array(dm_inv.astype(np.float32), dtype=wp.mat22),
            0.01, 0.019]
    for _ in range(300):
        for c in range(len(start) - 1):
            wp.launch(K.limit_triangles, dim=int(start[c + 1] - start[c]), inputs=[x, *args, int(start[c]), 1.0, 1.0])
    sigma = principal_stretches(x.numpy().astype(np.float64), faces, corner_uv)
    assert sigma[:, 0].max() < 1.0101 and sigma[:, 1].min() > 1 - 0.0191


def test_dress_is_two_panels_sewn_at_sides_and_shoulders_hung_on_the_shoulder_line():
    import trimesh

    body = make_body(ring_spacing=0.02, n_around=48)
    g = make_garment("dress", body, length=0.5, spacing=0.05)
    mesh = trimesh.Trimesh(g.positions, g.faces, process=False)
    assert len(mesh.split(only_watertight=False)) == 1 and mesh.is_winding_consistent
    # a sphere with four holes: neckline, two armholes, hem
    assert mesh.euler_number == -2
    front = g.pattern.pieces[0]
    sides = len(front.edges["side_start"])
    shoulders = len(front.edges["shoulder_plus"]) + len(front.edges["shoulder_minus"])
    assert g.seams == 2 * sides + shoulders
    # held by the shoulder seams, which lie on the body's shoulder line (just above it)
    held = g.positions[g.pinned]
    assert len(held) == shoulders and np.all(np.abs(held[:, 1]) < 1e-9)
    np.testing.assert_allclose(held[:, 2], body.top_height(held[:, 0], held[:, 1]) + 2e-3, atol=1e-3)
    # the hem hangs the asked length below the waist, and is the dress's girth (max(bust, hip) + ease)
    assert g.positions[g.hem, 2] == pytest.approx(body.waist_z - 0.5, abs=1e-6)
    hem = g.positions[g.hem]
    around = np.linalg.norm(np.diff(np.vstack([hem, hem[:1]]), axis=0), axis=1).sum()
    assert around == pytest.approx(max(body.measurements.bust, body.measurements.hip) + 0.10, rel=0.02)
    model = build_model(g, ClothParams.from_bending_length(0.02))
    assert model.n_triangle_colours >= 6 and len(model.triangles) == len(g.faces)
