"""The A-line drafted to the body (seventh round, docs/tryon.md "A-line drafted to the body"): its panels are
exact developments of the constant-slope surface over the waist ellipse, the slope is the least that clears
the body by the ease at every depth, and the placed skirt has no vertex inside the body (the round cone of
the sixth round had 69 at 2 cm)."""

import math

import numpy as np
import pytest

from sim.tryon.body import BodyMeasurements, make_body
from sim.tryon.garment import A_LINE_EASE, a_line_slope, make_garment, make_pattern
from sim.tryon.metrics import signed_distance
from sim.tryon.patterns import a_line_skirt, developed_band

BODIES = [BodyMeasurements(), BodyMeasurements(height=1.6, bust=0.9, waist=0.75, hip=1.0)]


@pytest.fixture(scope="module", params=range(len(BODIES)), ids=["default body", "other body"])
def body(request):
    return make_body(BODIES[request.param], ring_spacing=0.01)


def _clearance(body, draft, spacing=0.03):
    g = make_garment("a-line", body, length=0.5, spacing=spacing, draft=draft)
    return g, signed_distance(g.positions, body)


def test_the_drafted_a_line_clears_the_body_at_placement_and_the_cone_does_not(body):
    g, sd = _clearance(body, "body")
    depth = body.waist_z - g.positions[:, 2]
    # no vertex inside at any depth (the waistband lies on the body: distance 0 to rounding)
    assert sd.min() > -1e-6
    # below the ease's 3 cm ramp the ease is kept along the normal too (the hip's slope makes the normal
    # clearance a little less than the horizontal ease)
    assert sd[depth > 0.03].min() > 0.6 * A_LINE_EASE
    # the sixth round's round cone, placed the same way, is inside the body over the hips: what the test
    # would catch if the draft regressed
    _, sd_cone = _clearance(body, "cone")
    assert (sd_cone < -1e-3).sum() > 10 and sd_cone.min() < -5e-3


def test_the_slope_is_the_least_that_clears_every_section_by_the_ease(body):
    """Independent of the code's distance computation (which measures from the body's section to the waist
    ellipse): the surface's section at depth d is the waist ellipse moved out along its plan normal by
    d·tan β; its horizontal clearance from the body's section at that height (the nearest distance between
    the two curves, negative where the skirt's is inside) must be at least the ease (ramped in over the
    first 3 cm) at every depth, and with a slope 10 % smaller it must fall short somewhere by over 1 mm."""
    sin_b = a_line_slope(body, 0.5)
    tan_b = sin_b / math.sqrt(1 - sin_b**2)
    a_w, b_w = body.section(body.waist_z)
    t = np.linspace(0, 0.5 * math.pi, 181)  # one quadrant: the body is symmetric in x and y
    normal = np.stack([b_w * np.cos(t), a_w * np.sin(t)], 1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    waist = np.stack([a_w * np.cos(t), b_w * np.sin(t)], 1)
    fine = np.linspace(0, 0.5 * math.pi, 2001)

    def shortfall(tan):
        worst = np.inf
        for d in np.linspace(0.005, 0.5, 100):
            a, b = body.section(body.waist_z - d)
            p = waist + d * tan * normal
            curve = np.stack([a * np.cos(fine), b * np.sin(fine)], 1)
            gap = np.linalg.norm(p[:, None, :] - curve[None], axis=2).min(axis=1)
            gap = np.where((p[:, 0] / a) ** 2 + (p[:, 1] / b) ** 2 < 1.0, -gap, gap)
            worst = min(worst, gap.min() - A_LINE_EASE * min(1.0, d / 0.03))
        return worst

    assert shortfall(tan_b) > -2e-4
    assert shortfall(0.9 * tan_b) < -1e-3
    assert 0.2 < sin_b < 0.7  # an A-line, not a circular skirt nor a tube


def test_the_panels_are_isometric_developments_and_the_seams_match(body):
    # a fine mesh: an edge is a chord both in the pattern and on the curved surface, and the chords differ
    # at second order in the edge length (0.5 % at 3 cm on the hips' curvature, under 0.1 % at 1 cm)
    g = make_garment("a-line", body, length=0.25, spacing=0.01, perturbation=0.0)
    # rest lengths from the pattern (per face corner, so seams use each panel's own coordinates)
    rest, placed = [], []
    for k in range(3):
        a, b = g.faces[:, k], g.faces[:, (k + 1) % 3]
        rest.append(np.linalg.norm(g.corner_uv[:, k] - g.corner_uv[:, (k + 1) % 3], axis=1))
        placed.append(np.linalg.norm(g.positions[a] - g.positions[b], axis=1))
    strain = np.concatenate(placed) / np.concatenate(rest) - 1
    assert np.abs(strain).max() < 1.5e-3  # wrapped without stretch, waistband included (no blend)
    # the waistband is the body's waist: its girth is the measurement and it lies on the waist ellipse
    waist = g.positions[g.waist]
    girth = np.linalg.norm(np.diff(np.vstack([waist, waist[:1]]), axis=0), axis=1).sum()
    assert girth == pytest.approx(body.measurements.waist, rel=5e-3)
    a_w, b_w = body.section(body.waist_z)
    assert (waist[:, 0] / a_w) ** 2 + (waist[:, 1] / b_w) ** 2 == pytest.approx(1.0, abs=1e-9)
    # seams: the front's and back's side edges have as many vertices, at the same pattern depths and
    # pattern spacings, and are sewn into one tube whose sides lie on the rulings at y = 0
    pattern = g.pattern
    front, back = pattern.pieces
    for fa, ea, fb, eb in pattern.seams:
        pa, pb = {"front": front, "back": back}[fa], {"front": front, "back": back}[fb]
        ia, ib = pa.edges[ea], pb.edges[eb]
        assert len(ia) == len(ib) and len(ia) == len(np.unique(front.ring))
        np.testing.assert_allclose(pa.depth[ia], pb.depth[ib], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.diff(pa.uv[ia], axis=0), axis=1),
                                   np.linalg.norm(np.diff(pb.uv[ib], axis=0), axis=1), rtol=1e-9)
    assert g.seams == 2 * len(np.unique(front.ring))
    import trimesh

    mesh = trimesh.Trimesh(g.positions, g.faces, process=False)
    assert len(mesh.split(only_watertight=False)) == 1 and mesh.euler_number == 0
    side = np.abs(g.positions[:, 1]) < 1e-9
    sin_b = pattern.cone_sin
    drop = body.waist_z - g.positions[side, 2]
    np.testing.assert_allclose(np.abs(g.positions[side, 0]), a_w + drop * sin_b / math.sqrt(1 - sin_b**2),
                               atol=1e-6)


def _circle_fit(points):
    """Centre and radius of the least-squares circle x² + y² + D x + E y + F = 0 through the points."""
    A = np.column_stack([points, np.ones(len(points))])
    (d, e, f), *_ = np.linalg.lstsq(A, -(points**2).sum(axis=1), rcond=None)
    centre = -0.5 * np.array([d, e])
    return centre, math.sqrt(centre @ centre - f)


def test_the_development_of_a_circle_is_the_cone_sector():
    """For a circular waist the constant-slope surface is the round cone: the development is its annular
    sector, waist radius r / sin β and hem radius r / sin β + length about one centre (the sixth round's
    draft), spanning the angle π sin β."""
    r, sin_b, length = 0.11, 0.45, 0.3
    p = developed_band("p", r, r, 0.0, math.pi, sin_b, length, 0.02)
    centre, radius = _circle_fit(p.uv[p.edges["waist"]])
    assert radius == pytest.approx(r / sin_b, rel=1e-4)
    hem_centre, hem_radius = _circle_fit(p.uv[p.edges["hem"]])
    assert hem_radius == pytest.approx(r / sin_b + length, rel=1e-4)
    np.testing.assert_allclose(hem_centre, centre, atol=1e-5)
    ends = p.uv[p.edges["waist"][[0, -1]]] - centre
    angle = math.acos(np.dot(ends[0], ends[1]) / np.linalg.norm(ends[0]) / np.linalg.norm(ends[1]))
    assert angle == pytest.approx(math.pi * sin_b, rel=1e-4)


def test_bad_a_line_input_is_a_clear_error():
    body = make_body(None, ring_spacing=0.02, n_around=32)
    with pytest.raises(ValueError, match="draft"):
        make_pattern("a-line", body, 0.4, 0.03, draft="tube")
    with pytest.raises(ValueError, match="sin"):
        a_line_skirt(0.12, 0.09, 0.7, 0.0, 0.4, 0.03)
    with pytest.raises(ValueError, match="semi-axes"):
        developed_band("p", 0.09, 0.12, 0.0, math.pi, 0.4, 0.4, 0.03)
