"""Sections of drape meshes: polar profiles, gaps below the hem, the hem curtain, level choice."""

import numpy as np
import pytest

from scanner_io.errors import InputError
from scanner_io.sections import (Section, add_hem_curtain, choose_levels, hem_edges, polar_profile, slice_levels,
                                 slice_mesh)
from scanner_io.synthetic import synthetic_drape


def hem_r(phi):
    return 0.125 + 0.012 * np.cos(6 * phi)


def hem_z(phi):
    return -0.05 + 0.01 * np.cos(3 * phi)  # hem between 40 and 60 mm below the top


@pytest.fixture(scope="module")
def drape():
    return synthetic_drape(hem_r, hem_z, n_phi=720, n_skirt=10)


def exact_radius(phi, z):
    """On the ruled synthetic skirt the meridian at phi reaches z at t = z / hem_z(phi)."""
    t = z / hem_z(phi)
    return 0.09 + t * (hem_r(phi) - 0.09)


def test_closed_section_matches_the_analytic_profile(drape):
    sec = slice_mesh(drape, -0.03)
    assert sec.closed and sec.coverage == 1.0 and len(sec.phi) == 720
    assert np.max(np.abs(sec.r - exact_radius(sec.phi, -0.03))) < 2e-5  # 0.02 mm: chord error of 0.5 deg meridians


def test_below_the_hem_top_the_cut_has_gaps_and_the_curtain_closes_it(drape):
    z = -0.05
    raw = slice_mesh(drape, z, curtain=False)
    assert not raw.closed
    # the hem is above z = -0.05 where cos(3 phi) > 0: half the turn is missing
    assert raw.coverage == pytest.approx(0.5, abs=0.02)
    assert len(raw.gaps) == 3
    for start, end in raw.gaps:
        mid = start + ((end - start) % (2 * np.pi)) / 2
        assert np.cos(3 * mid) > 0.9
    closed = slice_mesh(drape, z, curtain=True)
    assert closed.closed
    gap_bins = np.cos(3 * closed.phi) > 0.2
    # in the gaps the curtain hangs straight below the hem: R is the hem radius
    assert np.max(np.abs(closed.r[gap_bins] - hem_r(closed.phi[gap_bins]))) < 1e-4
    reach = np.cos(3 * closed.phi) < -0.2
    assert np.max(np.abs(closed.r[reach] - exact_radius(closed.phi[reach], z))) < 1e-4


def test_curtain_only_on_the_hem_and_levels(drape):
    hem = hem_edges(drape)
    assert len(hem) == 720
    r = np.hypot(*np.asarray(drape.vertices)[np.unique(hem), :2].T)
    assert r.min() > 0.11
    curtained = add_hem_curtain(drape)
    assert len(curtained.faces) == len(drape.faces) + 2 * len(hem)
    levels = choose_levels(drape, 5)
    assert len(levels) == 5 and np.all(np.diff(levels) < 0)
    assert np.allclose(np.diff(levels), levels[0])  # evenly spaced from the top
    assert levels[-1] == pytest.approx(-0.06, abs=2e-4)  # down to the lowest point
    assert all(s.closed for s in slice_levels(drape, levels))


def test_polar_profile_takes_the_outer_crossing():
    # a square around the axis plus an inner fold segment: the outer square wins on every ray
    sq = np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    segs = np.stack([sq, np.roll(sq, -1, axis=0)], axis=1)
    inner = np.array([[[0.05, -0.05], [0.05, 0.05]]])
    phi, r = polar_profile(np.concatenate([segs, inner]), 360)
    expected = 0.1 / np.maximum(np.abs(np.cos(phi)), np.abs(np.sin(phi)))
    assert np.allclose(r, expected, rtol=1e-12)


def test_section_from_points_finds_gaps():
    phi = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    keep = (phi < 1.0) | (phi > 1.0 + np.pi / 2)
    sec = Section.from_polar(-0.02, phi[keep], np.full(keep.sum(), 0.11))
    assert len(sec.gaps) == 1 and sec.coverage == pytest.approx(0.75, abs=0.01)
    with pytest.raises(InputError, match="positive"):
        Section.from_polar(-0.02, phi, -np.ones_like(phi))


def test_level_errors(drape):
    with pytest.raises(InputError):
        choose_levels(drape, 0)
    with pytest.raises(InputError, match="finite"):
        slice_levels(drape, [np.nan])
