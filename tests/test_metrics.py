"""Drape measures: shadow area (raster vs exact union), DC, nodes and their shape, drape distance ratio."""

import numpy as np
import pytest

from scanner_io.errors import InputError
from scanner_io.meshio import load_sample_set
from scanner_io.metrics import (drape_coefficient, drape_distance_ratio, find_nodes, polar_area,
                                shadow_area_mesh)
from scanner_io.synthetic import synthetic_drape, synthetic_shadow_area


def hem_r(phi):
    return 0.125 + 0.012 * np.cos(6 * phi)


def test_dc_definition():
    a_p, a_s = np.pi * 0.09 ** 2, np.pi * 0.15 ** 2
    assert drape_coefficient(a_p) == pytest.approx(0.0)
    assert drape_coefficient(a_s) == pytest.approx(100.0)
    assert drape_coefficient(0.5 * (a_p + a_s)) == pytest.approx(50.0)


def test_shadow_of_a_synthetic_drape_is_its_hem_polygon():
    mesh = synthetic_drape(hem_r, lambda p: -0.05 + 0.01 * np.cos(3 * p), n_phi=360)
    exact = synthetic_shadow_area(hem_r, 360)
    assert shadow_area_mesh(mesh, "exact") == pytest.approx(exact, rel=1e-9)
    # raster: within 0.01 DC points (1 DC point = 452 mm^2)
    assert abs(shadow_area_mesh(mesh, "raster") - exact) < 0.01 * 0.01 * np.pi * (0.15 ** 2 - 0.09 ** 2)


def test_raster_shadow_agrees_with_exact_union_on_real_captures(shared_data):
    ss = load_sample_set(shared_data / "cusick_bdp" / "fabric_05.npz")
    for cap in ss.captures[::16]:
        exact = drape_coefficient(shadow_area_mesh(cap.mesh, "exact"))
        fast = drape_coefficient(shadow_area_mesh(cap.mesh, "raster"))
        assert abs(fast - exact) < 0.1, cap.name  # measured on all 480: see benchmarks/results/cusick_measure.md
    with pytest.raises(InputError):
        shadow_area_mesh(ss.captures[0].mesh, "guess")


def test_nodes_of_a_cosine_profile_with_noise():
    rng = np.random.default_rng(0)
    phi = (np.arange(720) + 0.5) * 2 * np.pi / 720
    r = 0.12 + 0.01 * np.cos(7 * (phi - 0.05)) + 0.0003 * rng.standard_normal(720)
    r = np.convolve(np.concatenate([r[-5:], r, r[:5]]), np.ones(11) / 11, mode="valid")  # smooth the noise a little
    nodes = find_nodes(r)
    assert len(nodes) == 7
    for n in nodes:
        assert n.amplitude_m == pytest.approx(0.01, rel=0.1)
        assert n.wavelength_m == pytest.approx(2 * np.pi / 7 * 0.12, rel=0.05)
        assert n.severity == pytest.approx(2 * 0.01 / (2 * np.pi / 7 * 0.12), rel=0.12)
    # a peak straddling phi = 0 is counted once
    wrapped = 0.12 + 0.01 * np.cos(5 * phi)
    assert len(find_nodes(wrapped)) == 5


def test_small_bumps_and_circles_are_not_nodes():
    phi = (np.arange(720) + 0.5) * 2 * np.pi / 720
    six = 0.12 + 0.01 * np.cos(6 * phi) + 0.0005 * np.cos(40 * phi)  # ripples 5 % of the range
    assert len(find_nodes(six)) == 6
    nearly_round = 0.15 - 0.0005 * np.cos(8 * phi)
    assert find_nodes(nearly_round) == []
    with pytest.raises(InputError):
        find_nodes(np.array([0.1, np.nan] * 8))


def test_polar_area_and_drape_distance_ratio():
    assert polar_area(np.full(100, 0.1)) == pytest.approx(np.pi * 0.01)
    assert drape_distance_ratio(0.15, 0.15, 0.09) == pytest.approx(0.0)
    assert drape_distance_ratio(0.09, 0.15, 0.09) == pytest.approx(100.0)


def test_raster_counts_overlapping_layers_once():
    """A fold that lies over another part of the sheet: the shadow is the union, not the even-odd area."""
    import trimesh

    # two triangles sharing the edge x = 0.1; the second is folded back over the first (a book, nearly shut)
    v = np.array([[0.1, -0.05, 0.0], [0.1, 0.05, 0.0], [0.0, 0.0, 0.0], [0.02, 0.0, -0.01]])
    mesh = trimesh.Trimesh(v, [[0, 1, 2], [1, 0, 3]], process=False)
    exact = shadow_area_mesh(mesh, "exact")
    assert exact == pytest.approx(0.5 * 0.1 * 0.1)  # the second triangle lies inside the first
    assert shadow_area_mesh(mesh, "raster") == pytest.approx(exact, rel=2e-3)


def test_covered_disc_shortcut_keeps_the_area():
    from scanner_io.metrics import _covered_radius

    mesh = synthetic_drape(hem_r, lambda p: -0.05 + 0.01 * np.cos(3 * p), n_phi=360)
    assert _covered_radius(np.asarray(mesh.vertices), np.asarray(mesh.faces)) == pytest.approx(0.113, abs=1e-4)
    # a sheet whose boundary does not go round the axis gets no shortcut
    flat = synthetic_drape(hem_r, lambda p: -0.05 + 0.0 * p, n_phi=360)
    faces = np.asarray(flat.faces)
    half = faces[np.asarray(flat.vertices)[faces][:, :, 1].min(axis=1) > 0.001]
    piece = trimesh_piece(flat, half)
    assert _covered_radius(np.asarray(piece.vertices), np.asarray(piece.faces)) == 0.0
    assert shadow_area_mesh(piece, "raster") == pytest.approx(shadow_area_mesh(piece, "exact"), rel=1e-3)


def trimesh_piece(mesh, faces):
    import trimesh

    return trimesh.Trimesh(np.asarray(mesh.vertices), faces, process=False)
