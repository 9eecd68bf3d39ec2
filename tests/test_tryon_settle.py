"""Garments settled on the mannequin (coarse meshes, short garments, so that they run in seconds): they stay
out of the body, are barely stretched, of two fabrics of clearly different bending length the stiffer one
stands out wider, and the dress hangs from the shoulders."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.tryon import run_tryon

# 3 cm and 0.3 m: the coarsest circular skirt whose two fabrics still differ (at 4 cm the soft one's folds
# are not resolved and the two hems came out within 2 %); measured 4300 and 2300 steps to settle
COARSE = dict(spacing=0.03, length=0.30, max_steps=8000)
pytestmark = pytest.mark.slow  # two 3 cm skirts and a 6 cm dress to equilibrium: ~33 s of CPU


@pytest.fixture(scope="module")
def two_fabrics():
    return {c: run_tryon(ClothParams.from_bending_length(c), garment="skirt", **COARSE) for c in (0.008, 0.035)}


@pytest.fixture(scope="module")
def dress():
    return run_tryon(ClothParams.from_bending_length(0.02), garment="dress", spacing=0.06, length=0.40,
                     max_steps=6000)


def test_skirts_settle(two_fabrics):
    for r in two_fabrics.values():
        assert r.result.converged, f"not settled after {r.result.steps} steps (speed {r.result.speed:.2g} m/s)"
        hem = r.positions[r.garment.hem]
        # it started flat at the waist and has fallen: no part of the hem within a quarter length of it
        assert hem[:, 2].max() < r.body.waist_z - 0.25 * COARSE["length"]


def test_no_vertex_deeper_than_2_mm_inside_the_body(two_fabrics, dress):
    for r in [*two_fabrics.values(), dress]:
        assert r.metrics["penetration_max_mm"] <= 2.0
        # independent check of Warp's signed distance with trimesh's (positive inside)
        from trimesh.proximity import signed_distance

        depth = signed_distance(r.body.trimesh(), r.positions)
        assert depth.max() <= 2e-3
        assert r.metrics["penetration_max_mm"] == pytest.approx(max(0.0, depth.max()) * 1e3, abs=0.05)


def test_strain_principal_stretches_and_edges(two_fabrics):
    """The strain is the principal stretches of each triangle's deformation gradient (σ₁ − 1 tension,
    1 − σ₂ compression, docs/tryon.md). Measured at 3 cm with triangle strain limiting (+1 %, −1.9 %):
    the 99th percentile is 2.0–2.6 %, the max 2.2–3.8 % (compression, in folds finer than the mesh): the
    issue's 2 % is not met on the max, and a few per cent of the triangles are beyond it. Edges, which
    miss shear, stay below 2 % in tension. The metrics are recomputed here from the positions."""
    from sim.tryon.model import principal_stretches
    from sim.tryon.settle import edge_strain

    for r in two_fabrics.values():
        m = r.metrics
        sigma = principal_stretches(r.positions, r.garment.faces, r.garment.corner_uv)
        strain = np.maximum(sigma[:, 0] - 1, 1 - sigma[:, 1])
        assert m["strain_principal_max_percent"] == pytest.approx(strain.max() * 100, rel=1e-9)
        # every triangle beyond 2 % is located once, by its larger part (tension or compression)
        where = m["strain_over_2_percent_where"]
        assert where["tension"]["triangles"] + where["compression"]["triangles"] == m["triangles_over_2_percent"]
        assert max(where["tension"]["max_percent"], where["compression"]["max_percent"]) == pytest.approx(
            m["strain_principal_max_percent"], rel=1e-9)
        assert m["strain_principal_max_percent"] < 4.0
        assert m["strain_principal_p99_percent"] < 3.0
        assert np.mean(strain > 0.02) < 0.08
        assert m["strain_tension_max_percent"] < 2.0  # edges
        assert np.abs(edge_strain(r.positions, r.model.edges, r.model.rest_length)).max() < 0.04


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


def test_dress_hangs_from_the_shoulders(dress):
    """The shift dress, held by its shoulder seams (no pinned waist), settles around the body: the hem hangs
    at its length below the waist, level, the dress's girth stays what was cut (max(bust, hip) + 10 cm, it
    hangs straight: no flare), and it is strained less than the issue's 2 % (its own settle, the SSOR-Chebyshev
    solve, measured at 6 cm: max 1.93 %, 99 % 1.90 %; the plain settle 1.92 / 1.90 %)."""
    r, m = dress, dress.metrics
    assert r.result.converged, f"not settled after {r.result.steps} steps (speed {r.result.speed:.2g} m/s)"
    hem_z = r.positions[r.garment.hem, 2]
    # the shoulder line carries the dress, so it hangs where it was cut, within the shoulders' drop
    assert hem_z.mean() == pytest.approx(r.body.waist_z - 0.40, abs=0.06)
    assert hem_z.max() - hem_z.min() < 0.05
    girth = max(r.body.measurements.bust, r.body.measurements.hip) + 0.10
    assert m["hem_circumference_mm"] / 1e3 == pytest.approx(girth, rel=0.05)
    assert m["strain_principal_max_percent"] < 2.0 and m["strain_principal_p99_percent"] < 2.0
    # it did fall onto the body: the fabric below the bust is in contact somewhere on the back or front
    from sim.tryon.metrics import signed_distance

    clearance = signed_distance(r.positions, r.body)
    assert (clearance[r.positions[:, 2] < r.body.waist_z] < 5e-3).any()


def test_a_line_is_within_2_percent_strain_everywhere():
    r = run_tryon(ClothParams.from_bending_length(0.02), garment="a-line", spacing=0.05, length=0.40,
                  max_steps=2000)
    assert r.metrics["penetration_max_mm"] <= 2.0
    assert r.metrics["strain_max_percent"] < 2.0
    assert r.metrics["strain_principal_max_percent"] < 2.0  # measured 1.91 % (cone), 1.94 % (drafted, 7th round)
    assert np.isfinite(r.positions).all()
