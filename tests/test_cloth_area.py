"""The section-only surface's area leaves out the hem curtain (scanner_io.measure.cloth_area).

The scanner closes a level's open arcs below the hem with a vertical wall (the curtain); the surface through
those levels passes through it, and its area counted the wall as cloth (the README's demo scan: 7.5 % over the
sample's area, a failed area check). On a cylinder the curtain's share is exact to check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scanner_io.measure import cloth_area
from scanner_io.surface import build_surface

R = 0.12
LEVELS = np.array([0.0, -0.01, -0.02, -0.03])  # the rim, then three measured levels


def _cylinder():
    return build_surface(LEVELS, np.full((len(LEVELS), 72), R))


def test_no_curtain_is_the_whole_area():
    surface = _cylinder()
    whole = 2 * math.pi * R * 0.03 + math.pi * R ** 2  # the wall and the flat top
    assert cloth_area(surface, LEVELS[1:], np.zeros((3, 720), bool)) == pytest.approx(whole, rel=1e-3)
    assert surface.area() == pytest.approx(whole, rel=1e-3)


def test_curtain_share_is_left_out():
    surface = _cylinder()
    curtain = np.zeros((3, 720), bool)
    curtain[2] = True  # the lowest level is curtain all round: the hem lies somewhere in the band above it
    band = 2 * math.pi * R * 0.01
    whole = 2 * math.pi * R * 0.03 + math.pi * R ** 2
    assert cloth_area(surface, LEVELS[1:], curtain) == pytest.approx(whole - 0.5 * band, rel=1e-3)
    curtain[1, :360] = True  # half the turn of the level above too: a quarter band more, and half a band more
    expected = whole - 0.5 * band - 0.25 * band - 0.5 * 0.5 * band
    assert cloth_area(surface, LEVELS[1:], curtain) == pytest.approx(expected, rel=2e-3)


def test_analyse_sections_takes_the_curtain_in_the_levels_order():
    from scanner_io.measure import analyse_sections

    phi = np.linspace(0, 2 * math.pi, 360, endpoint=False)
    r = lambda z: 0.10 + 0.02 * (1 - math.exp(z / 0.01)) + 0.004 * np.cos(6 * phi)  # noqa: E731 (a flaring drape)
    z = [-0.01, -0.02, -0.03]
    sections = [(phi, r(zz)) for zz in z]
    curtain = np.zeros((3, 720), bool)
    plain = analyse_sections(z, sections).surface_area_m2
    assert analyse_sections(z, sections, curtain=curtain).surface_area_m2 == pytest.approx(plain, rel=1e-3)
    curtain[2] = True
    cut = analyse_sections(z, sections, curtain=curtain).surface_area_m2
    assert cut < plain * 0.99
    # the same levels given bottom up, with their curtain rows: the same area
    back = analyse_sections(z[::-1], sections[::-1], curtain=curtain[::-1]).surface_area_m2
    assert back == pytest.approx(cut, rel=1e-9)
    with pytest.raises(Exception, match="one row per level"):
        analyse_sections(z, sections, curtain=curtain[:2])
