"""Drape behaviour through the measurement pipeline: DC rises and nodes fall with bending length, the
equilibrium depends on B and w only through the dimensionless groups, and the seed matters."""

from __future__ import annotations

import numpy as np
import pytest

from sim.builder import build_drape_model
from sim.drape import simulate_drapes
from sim.params import ClothParams
from sim.solver import solve

COARSE = 0.008
DRAPE = 0.006  # m: the default spacing; at 8 mm (R_c / h = 11) the clamp staircase locks every drape to 8 nodes


def test_dimensional_invariance_of_equilibrium():
    # scaling w, B and both spring constants by the same factor scales every force and mass alike: the
    # motion, and so the equilibrium, must not change (a w-dependence hidden in friction, contact, mass
    # or dt would show up here)
    a = ClothParams.from_bending_length(0.02, 0.1, stretch_stiffness=30.0, shear_stiffness=15.0)
    b = ClothParams.from_bending_length(0.02, 0.3, stretch_stiffness=90.0, shear_stiffness=45.0)
    ra = [solve(*build_drape_model([p], [5], spacing=COARSE), max_steps=1500, speed_tol=0.0) for p in (a, b)]
    assert np.abs(ra[0].positions - ra[1].positions).max() < 2e-4
    c = ClothParams.from_bending_length(0.02, 0.3)  # heavier with the same springs: not the same drape
    rc = solve(*build_drape_model([c], [5], spacing=COARSE), max_steps=1500, speed_tol=0.0)
    assert np.abs(ra[0].positions - rc.positions).max() > 1e-3


@pytest.mark.slow
def test_dc_rises_and_nodes_fall_with_bending_length():
    lengths = [0.008, 0.015, 0.03]
    params = [ClothParams.from_bending_length(c) for c in lengths for _ in range(2)]
    batch = simulate_drapes(params, [0, 1] * len(lengths), spacing=DRAPE)
    assert all(d.converged for d in batch.drapes)
    dc = np.array([d.dc_percent for d in batch.drapes]).reshape(len(lengths), 2).mean(axis=1)
    nodes = np.array([d.nodes for d in batch.drapes]).reshape(len(lengths), 2).mean(axis=1)
    assert np.all(np.diff(dc) > 5), dc
    assert dc[0] < 35 and dc[-1] > 65, dc
    assert np.all(np.diff(nodes) < 0), nodes


def test_simulated_mesh_is_measured_like_a_scan():
    batch = simulate_drapes([ClothParams.from_bending_length(0.025)], [1], spacing=0.01)
    d = batch.drapes[0]
    m = d.metrics
    assert d.converged and m["levels"] and 0 < m["dc_percent"] < 100
    # the mesh shadow and the Fourier-surface outline of the same drape agree (same code as measured meshes)
    assert abs(m["dc_percent_mesh"] - m["dc_percent_surface"]) < 3
