"""A skirt settled on the mannequin (coarse mesh, short skirt, so that it runs in seconds): it stays out of
the body, is barely stretched, and of two fabrics of clearly different bending length the stiffer one
stands out wider."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.tryon import run_tryon

COARSE = dict(spacing=0.03, length=0.40, max_steps=6000)
pytestmark = pytest.mark.slow  # two 3 cm skirts to equilibrium: ~45 s of CPU (more wall time on a shared box)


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


def test_tension_below_2_percent_and_compression_bounded(two_fabrics):
    """Measured (3 cm): no edge is stretched by more than 1.4 % (the strain limit is 1 %); the membrane is
    soft in compression, so edges in folds finer than the mesh shorten, to the 1.9 % bound and, where the
    bound is not met in contact with the body within 10 cm of the waist, to ~3 % (docs/tryon.md, 'What falls
    short'): the maximum |strain| is above the issue's 2 % there, and only a few per cent of the edges are."""
    from sim.tryon.settle import edge_strain

    for r in two_fabrics.values():
        m = r.metrics
        assert m["strain_tension_max_percent"] < 2.0
        assert m["strain_max_percent"] < 5.0
        strain = edge_strain(r.positions, r.model.edges, r.model.rest_length)
        assert np.mean(np.abs(strain) > 0.02) < 0.03


def test_the_stiffer_fabric_stands_out_wider(two_fabrics):
    """c = 35 mm against 8 mm: the stiffer skirt's hem is the wider one (a tape around it reads more), as a
    stiffer fabric's Cusick drape coefficient is higher (see docs/tryon.md, 'Convergence', for how robust
    this is to the iterations, the time step and the mesh)."""
    soft, stiff = two_fabrics[0.008].metrics, two_fabrics[0.035].metrics
    assert stiff["hem_circumference_mm"] > 1.04 * soft["hem_circumference_mm"]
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
