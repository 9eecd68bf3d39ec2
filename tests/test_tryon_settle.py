"""A skirt settled on the mannequin (coarse mesh, short skirt, so that it runs in seconds): it stays out of
the body, is barely strained, and two fabrics of clearly different bending length hang measurably
differently."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.tryon import run_tryon

COARSE = dict(spacing=0.03, length=0.40, max_steps=6000)
pytestmark = pytest.mark.slow  # two 3 cm skirts to equilibrium: ~20 s of CPU (more wall time on a shared box)


@pytest.fixture(scope="module")
def two_fabrics():
    return {c: run_tryon(ClothParams.from_bending_length(c), garment="skirt", **COARSE) for c in (0.008, 0.035)}


def test_skirts_settle(two_fabrics):
    for r in two_fabrics.values():
        assert r.result.converged, f"not settled after {r.result.steps} steps (speed {r.result.speed:.2g} m/s)"
        hem = r.positions[r.garment.hem]
        # it started flat at the waist and has fallen: no part of the hem within a quarter length of it
        assert hem[:, 2].max() < r.body.waist_z - 0.25 * COARSE["length"]


def test_no_vertex_deeper_than_2_mm_inside_the_body(two_fabrics):
    for r in two_fabrics.values():
        assert r.metrics["penetration_max_mm"] <= 2.0
        # independent check of Warp's signed distance with trimesh's (positive inside)
        from trimesh.proximity import signed_distance

        depth = signed_distance(r.body.trimesh(), r.positions)
        assert depth.max() <= 2e-3
        assert r.metrics["penetration_max_mm"] == pytest.approx(max(0.0, depth.max()) * 1e3, abs=0.05)


def test_strain_below_2_percent_except_at_the_waist_turn(two_fabrics):
    """Measured: below the first 10 cm under the waist every edge is within 2 % (the strain limit is 1 %);
    the maximum over all edges is asserted only loosely here, because where the flat skirt turns from the
    waist to hanging the coarse mesh locks (docs/tryon.md, 'What falls short')."""
    for r in two_fabrics.values():
        m = r.metrics
        assert m["strain_max_below_yoke_percent"] < 2.0
        assert m["strain_p99_percent"] < 2.0
        assert m["strain_max_percent"] < 5.0


def test_two_bending_lengths_drape_differently(two_fabrics):
    """c = 8 mm and 35 mm give a measurably different hem. Only the difference is asserted, not its sign:
    at this coarse mesh the soft skirt's hem is the wider one (its fine folds are not resolved, so it
    flares), at the benchmark's 2 cm mesh the stiff one is (docs/tryon.md)."""
    soft, stiff = two_fabrics[0.008].metrics, two_fabrics[0.035].metrics
    mean = 0.5 * (soft["hem_circumference_mm"] + stiff["hem_circumference_mm"])
    assert abs(stiff["hem_circumference_mm"] - soft["hem_circumference_mm"]) > 0.03 * mean
    assert abs(stiff["hem_mean_radius_mm"] - soft["hem_mean_radius_mm"]) > 10
    for m in (soft, stiff):
        assert m["hem_nodes"] >= 3
        # folds: a tape around the hanging hem is much shorter than the cut hem
        assert m["hem_circumference_mm"] < 0.9 * m["hem_length_3d_mm"]


def test_a_line_is_within_2_percent_strain_everywhere():
    r = run_tryon(ClothParams.from_bending_length(0.02), garment="a-line", spacing=0.05, length=0.40,
                  max_steps=2000)
    assert r.metrics["penetration_max_mm"] <= 2.0
    assert r.metrics["strain_max_percent"] < 2.0
    assert np.isfinite(r.positions).all()
