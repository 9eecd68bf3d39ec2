"""Bezier/Catmull-Rom surface over (phi, level): interpolation, C1 joins, tessellation and export."""

import numpy as np
import pytest
import trimesh

from scanner_io.errors import InputError
from scanner_io.surface import build_surface


def field(phi, z):
    return 0.09 + 0.6 * (-z) + 0.004 * np.cos(6 * phi) * (-z / 0.05) + 0.002 * np.sin(2 * phi)


@pytest.fixture(scope="module")
def surface():
    z = np.array([0.0, -0.01, -0.018, -0.03, -0.045])  # uneven levels
    phi = np.arange(120) * 2 * np.pi / 120
    return build_surface(z, field(phi[None, :], z[:, None])), z, phi


def test_interpolates_the_level_curves_and_approximates_between(surface):
    surf, z, phi = surface
    assert np.allclose(surf(phi[None, :], z[:, None]), field(phi[None, :], z[:, None]), atol=1e-15)
    pm = (np.arange(120) + 0.5) * 2 * np.pi / 120
    zm = 0.5 * (z[1:] + z[:-1])
    err = np.abs(surf(pm[None, :], zm[:, None]) - field(pm[None, :], zm[:, None])).max()
    assert err < 2e-5  # 0.02 mm between knots of a smooth field


def test_patches_join_with_continuous_first_derivatives(surface):
    surf, z, phi = surface
    h = 1e-7
    for k in (3, 40, 119):
        for zz in (-0.005, -0.024):
            left = (surf(phi[k], zz) - surf(phi[k] - h, zz)) / h
            right = (surf(phi[k] + h, zz) - surf(phi[k], zz)) / h
            assert abs(left - right) < 1e-5 * max(1.0, abs(left))
    for j in (1, 2, 3):
        for p in (0.3, 2.0):
            above = (surf(p, z[j] + h) - surf(p, z[j])) / h
            below = (surf(p, z[j]) - surf(p, z[j] - h)) / h
            assert abs(above - below) < 1e-4 * max(1.0, abs(above))


def test_tessellation_area_and_export(surface, tmp_path):
    # a cylinder of radius 0.1 and height 0.04 has area 2 pi R H; with the top disc add pi R^2
    z = np.array([0.0, -0.02, -0.04])
    cyl = build_surface(z, np.full((3, 64), 0.1))
    assert cyl.area(top_disc=False) == pytest.approx(2 * np.pi * 0.1 * 0.04, rel=1e-3)
    assert cyl.area() == pytest.approx(2 * np.pi * 0.1 * 0.04 + np.pi * 0.01, rel=1e-3)
    surf = surface[0]
    mesh = surf.to_trimesh(n_phi=90, samples_per_cell=2)
    for suffix in ("ply", "obj", "glb"):
        path = surf.export(tmp_path / f"s.{suffix}", n_phi=90, samples_per_cell=2)
        back = trimesh.load(str(path), force="mesh", process=False)
        assert back.area == pytest.approx(mesh.area, rel=1e-4)
    with pytest.raises(InputError):
        surf.export(tmp_path / "s.txt")


def test_bad_surface_input():
    with pytest.raises(InputError, match="decreasing"):
        build_surface([0.0, 0.01], np.ones((2, 8)))
    with pytest.raises(InputError, match="two levels"):
        build_surface([0.0], np.ones((1, 8)))
    with pytest.raises(InputError, match="NaN"):
        build_surface([0.0, -0.01], np.full((2, 8), np.nan))
