"""The cell-shear membrane (ClothParams.shear_model = "cell", sim/kernels.py shear_cell): one shear-angle energy
per grid cell in place of the two diagonal springs (docs/simulator.md, "Membrane locking")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from sim import kernels as K
from sim.builder import build_drape_model, disc_grid
from sim.params import ClothParams
from sim.solver import solve
from tests.test_sim_physics_membrane import assert_membrane_free_and_accurate
from tests.test_sim_speed import membrane_stiffness


def cell_shear_stiffness(active: np.ndarray, nx: int, ny: int, kc: float) -> sp.csr_matrix:
    """Linearised flat-lattice stiffness (3N x 3N) of the cell-shear energy k_c/2 (d e1_y + d e2_x)^2 of every
    cell with four active corners (no stress at rest, so no geometric term)."""
    idx = -np.ones(nx * ny, dtype=int)
    idx[active] = np.arange(active.sum())
    j, i = np.divmod(np.arange(nx * ny), nx)
    ok = (i < nx - 1) & (j < ny - 1)
    c00 = np.flatnonzero(ok)
    corners = np.stack([c00, c00 + 1, c00 + nx, c00 + nx + 1], axis=1)  # 00, 10, 01, 11
    full = (idx[corners] >= 0).all(axis=1)
    dofs = np.concatenate([3 * idx[corners[full]] + 0, 3 * idx[corners[full]] + 1], axis=1)  # x of 4, y of 4
    g = np.array([-0.5, -0.5, 0.5, 0.5, -0.5, 0.5, -0.5, 0.5])  # d e2_x (x dofs) + d e1_y (y dofs)
    block = kc * np.outer(g, g)
    rows = np.repeat(dofs, 8, axis=1).ravel()
    cols = np.tile(dofs, (1, 8)).ravel()
    vals = np.tile(block.ravel(), len(dofs))
    m = 3 * int(active.sum())
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, m))


def test_cell_shear_membrane_eigenvalue_keeps_the_time_step_bound():
    # stable_dt uses 4 k_s + 4 k_d for the membrane; the cell term's largest eigenvalue on the infinite
    # lattice is 4 k_c (the mode u_x = (-1)^j), so the bound holds whichever shear model carries k_d
    ks, kc = 60.0, 30.0
    g = disc_grid(0.30, 0.012)
    axial = membrane_stiffness(g.active, g.nx, g.ny, ks, 0.0)
    cell = cell_shear_stiffness(g.active, g.nx, g.ny, kc)
    lam_cell = eigsh(cell, k=1, which="LA", return_eigenvectors=False)[0]
    assert 0.95 * 4 * kc < lam_cell <= 4 * kc + 1e-9
    lam = eigsh(axial + cell, k=1, which="LA", return_eigenvectors=False)[0]
    assert lam <= 4 * ks + 4 * kc + 1e-9


def test_cell_shear_has_no_in_plane_zero_modes_but_rigid_motions():
    # axial springs alone leave the square lattice free to shear (a mechanism); with the cell term only the
    # three in-plane rigid motions (two translations, one rotation) cost nothing
    g = disc_grid(0.30, 0.03)
    k = (membrane_stiffness(g.active, g.nx, g.ny, 60.0, 0.0) + cell_shear_stiffness(g.active, g.nx, g.ny, 30.0)).toarray()
    inplane = np.sort(np.r_[np.arange(0, len(k), 3), np.arange(1, len(k), 3)])
    ev = np.linalg.eigvalsh(k[np.ix_(inplane, inplane)])
    assert np.sum(ev < 1e-8) == 3
    ev_axial = np.linalg.eigvalsh(membrane_stiffness(g.active, g.nx, g.ny, 60.0, 0.0).toarray()[np.ix_(inplane, inplane)])
    assert np.sum(ev_axial < 1e-8) > 3


def test_cell_shear_force_is_the_gradient_of_its_energy():
    # simulate one step from a random in-plane and out-of-plane deformation with only the cell term and gravity
    # off; the velocity change is -dt/m grad E: compare with a finite-difference gradient of E
    p = dataclasses.replace(ClothParams.from_bending_length(0.02), shear_model="cell", stretch_stiffness=1e-9,
                            bending_rigidity=1e-15, gravity=1e-12, damping=0.0, clamp=False, perturbation=0.0)
    model, init = build_drape_model([p], [0], spacing=0.03, dt=1e-4)  # the force changes by < 1 % in 2 steps
    g = model.grid
    rng = np.random.default_rng(1)
    # lifted 10 cm off the pedestal: no contact
    x0 = init + (0.004 * rng.standard_normal(init.shape) + np.array([0.0, 0.0, 0.1])) * g.active[:, None]
    h, kc = g.h, p.shear_stiffness

    def energy(x):
        x = x.reshape(g.ny, g.nx, 3)
        a = g.active.reshape(g.ny, g.nx)
        cell = a[:-1, :-1] & a[:-1, 1:] & a[1:, :-1] & a[1:, 1:]
        e1 = 0.5 * (x[:-1, 1:] + x[1:, 1:] - x[:-1, :-1] - x[1:, :-1])
        e2 = 0.5 * (x[1:, :-1] + x[1:, 1:] - x[:-1, :-1] - x[:-1, 1:])
        return 0.5 * kc / h**2 * np.sum(np.einsum("ijk,ijk->ij", e1, e2)[cell] ** 2)

    res = solve(model, x0, max_steps=2, check_every=2, speed_tol=0.0, tail_damping=None, raise_on_failure=False)
    dt, mass = float(model.prm[0, K.P_DT]), float(model.prm[0, K.P_MASS])
    # two steps of symplectic Euler from rest: x2 = x0 + dt^2 (2 a0 + a1) with a = F/m; F changes little
    moved = (res.positions[0] - x0)[g.active]
    eps = 1e-7
    node = np.flatnonzero(g.active & ~(model.clamp[:, 2] > 0.5))[len(np.flatnonzero(g.active)) // 3]
    grad = np.zeros(3)
    for d in range(3):
        xp, xm = x0.copy(), x0.copy()
        xp[node, d] += eps
        xm[node, d] -= eps
        grad[d] = (energy(xp) - energy(xm)) / (2 * eps)
    k = np.flatnonzero(np.flatnonzero(g.active) == node)[0]
    np.testing.assert_allclose(moved[k] / (3 * dt * dt / mass), -grad, rtol=1e-2, atol=1e-3 * np.abs(grad).max())


def test_fast_kernel_matches_reference_with_cell_shear():
    # the cell term is in both step kernels: same positions within float32 round-off
    params = [ClothParams.from_bending_length(0.012, shear_model="cell"),
              dataclasses.replace(ClothParams.from_bending_length(0.02, shear_model="cell"), shear_ratio=0.5,
                                  grid_angle_deg=20.0)]
    model, init = build_drape_model(params, [0, 1], spacing=0.01)
    ref = solve(model, init, kernel="reference", max_steps=300, speed_tol=0.0, check_every=100)
    fast = solve(model, init, kernel="fast", max_steps=300, speed_tol=0.0, check_every=100)
    active = model.grid.active
    assert np.abs(ref.positions - init.reshape(ref.positions.shape))[:, active].max() > 1e-3
    assert np.abs(fast.positions - ref.positions)[:, active].max() < 1e-6


def test_shear_model_selects_the_term_and_bad_names_are_refused():
    from scanner_io.errors import InputError
    from sim.builder import param_row

    springs = param_row(ClothParams.from_bending_length(0.02, shear_model="springs"), 0.006)
    cell = param_row(ClothParams.from_bending_length(0.02, shear_model="cell", shear_ratio=0.5), 0.006)
    assert springs[K.P_KD] == 30.0 and springs[K.P_KC] == 0.0
    assert cell[K.P_KD] == 0.0 and cell[K.P_KC] == 15.0
    with pytest.raises(InputError, match="shear model"):
        ClothParams.from_bending_length(0.02, shear_model="diagonal").validate()


def test_grid_aligned_cantilever_with_cell_shear_does_not_depend_on_membrane_stiffness():
    # the membrane-stiffness independence (rel 0.5 %) and the c/h = 2 accuracy of tests/test_sim_physics_membrane.py
    # (within 3 % at every clamp position, the error O(h^2) at fixed c) with the cell-shear membrane (the default)
    assert_membrane_free_and_accurate(shear_model="cell")


def test_max_cell_shear_reads_the_angle_of_an_affine_shear():
    from sim.validate import max_cell_shear_deg

    g = disc_grid(0.30, 0.03)
    uv = g.material_coords()
    flat = np.c_[uv, np.zeros(len(uv))]
    assert max_cell_shear_deg(g, flat)[0] == pytest.approx(0.0, abs=1e-9)
    gamma = np.radians(5.0)  # x += tan(gamma) y: the midlines meet at 90 - 5 degrees
    sheared = flat + np.c_[np.tan(gamma) * uv[:, 1], np.zeros((len(uv), 2))]
    smax, s99 = max_cell_shear_deg(g, sheared)
    assert smax == pytest.approx(5.0, rel=1e-6) and s99 == pytest.approx(5.0, rel=1e-6)
