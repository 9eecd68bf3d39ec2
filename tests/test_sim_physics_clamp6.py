"""The second-order clamp (ClothParams.clamp_order = 2; docs/simulator.md, "A second-order clamp"): its weights make
a constant-curvature field an exact discrete equilibrium, its time-step bound holds, the spread of the cantilever
error over clamp positions collapses, and order 1 (the default until session 8) is unchanged."""

import numpy as np
import pytest

from sim import builder as SB
from sim.params import ClothParams


def line_stiffness(n_held: int, n_free: int, c_h: float, c_f: float) -> np.ndarray:
    """Linear bending matrix (units B/h^3) of a straight line of n_held held then n_free free nodes, triplet weights
    1 except c_h on the last held node and c_f on the first free node; rows and columns of the free nodes only."""
    n = n_held + n_free
    w = np.ones(n)
    w[n_held - 1], w[n_held] = c_h, c_f
    k = np.zeros((n, n))
    for b in range(1, n - 1):
        d = np.zeros(n)
        d[b - 1], d[b], d[b + 1] = 1.0, -2.0, 1.0
        k += w[b] * np.outer(d, d)
    return k[n_held:, n_held:], k[n_held:, :n_held]


@pytest.mark.parametrize("e", [0.4, 0.55, 0.8, 1.0, 1.2, 1.39])
def test_constant_curvature_is_an_exact_discrete_equilibrium(e):
    # w = xi^2 beyond the clamp (held nodes at 0): the forces on the free nodes vanish except at the far end, where the
    # truncated line has no more triplets; with order-1-like weights (c_f = 1, c_h = 1/(e - 1/2)) they do not
    c_h, c_f = (float(x) for x in SB.clamp2_weights(e))
    kff, _ = line_stiffness(3, 10, c_h, c_f)
    xi = e + np.arange(10)
    residual = kff @ (xi ** 2)
    assert np.allclose(residual[:8], 0.0, atol=1e-9)
    if e > 0.5:
        kff1, _ = line_stiffness(3, 10, 1.0 / (e - 0.5), 1.0)
        assert np.abs(kff1 @ (xi ** 2))[:2].max() > 1e-3 or abs(e - 1.0) < 1e-9


def test_weights_at_the_node_clamp_are_the_textbook_closure():
    c_h, c_f = SB.clamp2_weights(1.0)
    assert c_h == pytest.approx(2.0) and c_f == pytest.approx(1.0)


def test_order2_strip_weights_and_held_set():
    h = 0.004
    for f in (-0.45, -0.05, 0.3):
        p = ClothParams.from_bending_length(0.012, clamp_order=2)
        model, _ = SB.build_strip_model([p], 0.024, 0.012, h, clamp_line=f * h)
        cw = model.clamp.reshape(model.grid.ny, model.grid.nx, 4)[1]
        x = (np.arange(model.grid.nx) - 1.5)
        held = cw[:, 2] > 0.5
        assert np.array_equal(held, x < f + SB.CLAMP2_HOLD)
        first = int(np.argmax(~held))
        c_h, c_f = SB.clamp2_weights(x[first] - f)
        # rel 1e-4: the 1 km clamp circle sags by y^2/(2R) ~ 1e-8 m across the strip
        assert cw[first - 1, 0] == pytest.approx(c_h, rel=1e-4) and cw[first, 0] == pytest.approx(c_f, rel=1e-4)
        assert np.all(cw[first + 1:, 0] == 1.0)


def test_row_bounds_match_an_assembled_matrix_and_bound_its_spectrum():
    # a coarse drape grid (12 mm) with the order-2 clamp: assemble the x-line and twist stencil matrices densely over
    # the moving nodes and compare their largest Gershgorin rows and eigenvalues with bending_row_bounds
    p = ClothParams.from_bending_length(0.02, clamp_order=2, clamp_radius=0.07)
    model, _ = SB.build_drape_model([p], [0], spacing=0.012)
    g = model.grid
    cw = model.clamp.astype(float)
    rx, ry, rt = SB.bending_row_bounds(g, cw)
    assert rx > 16.0  # the clamp hinges are heavier than the interior's
    a = g.active.reshape(g.ny, g.nx)
    mov = g.active & (cw[:, 2] < 0.5)
    idx = -np.ones(g.ncell, dtype=int)
    idx[mov] = np.arange(mov.sum())
    kx = np.zeros((mov.sum(), mov.sum()))
    kt = np.zeros_like(kx)
    for j in range(g.ny):
        for i in range(1, g.nx - 1):
            if a[j, i - 1] and a[j, i] and a[j, i + 1]:
                nodes, coef = [j * g.nx + i - 1, j * g.nx + i, j * g.nx + i + 1], [1.0, -2.0, 1.0]
                sel = [(idx[n], c) for n, c in zip(nodes, coef) if idx[n] >= 0]
                for r, cr in sel:
                    for s, cs in sel:
                        kx[r, s] += cw[j * g.nx + i, 0] * cr * cs
    for j in range(g.ny - 1):
        for i in range(g.nx - 1):
            if a[j, i] and a[j, i + 1] and a[j + 1, i] and a[j + 1, i + 1]:
                nodes = [j * g.nx + i, j * g.nx + i + 1, (j + 1) * g.nx + i, (j + 1) * g.nx + i + 1]
                sel = [(idx[n], c) for n, c in zip(nodes, [1.0, -1.0, -1.0, 1.0]) if idx[n] >= 0]
                for r, cr in sel:
                    for s, cs in sel:
                        kt[r, s] += cw[j * g.nx + i, 3] * cr * cs
    assert np.abs(kx).sum(axis=1).max() == pytest.approx(rx)
    assert np.abs(kt).sum(axis=1).max() == pytest.approx(rt)
    assert np.linalg.eigvalsh(kx).max() <= rx + 1e-9
    # and the cloth's time step uses them (smaller than the order-1 bound, never larger)
    p1 = ClothParams.from_bending_length(0.02, clamp_radius=0.07, clamp_order=1)
    m1, _ = SB.build_drape_model([p1], [0], spacing=0.012)
    assert model.prm[0, 8] < m1.prm[0, 8]
    assert ry == pytest.approx(rx)  # the clamp circle is symmetric under x <-> y


def test_order1_is_unchanged():
    # (the default was order 1 until session 8; it is now order 3, tests/test_sim_physics_clamp9.py)
    p = ClothParams.from_bending_length(0.012, clamp_order=1)
    model, init = SB.build_drape_model([p], [3], spacing=0.008)
    rest = model.rest[0]
    cw = SB.clamp_arrays(model.grid, rest, 0.09)
    assert np.array_equal(model.clamp, cw.astype(np.float32))
    mass = p.areal_density * np.pi * (0.5 * p.sample_diameter) ** 2 / model.grid.n_active
    assert model.prm[0, 8] == np.float32(SB.stable_dt(p, 0.008, mass))


def test_bad_clamp_order_is_a_clear_error():
    from scanner_io.errors import InputError

    with pytest.raises(InputError, match="clamp order"):
        ClothParams.from_bending_length(0.012, clamp_order=4).validate()


def test_chain_spread_over_clamp_positions_collapses():
    # hinged chain (the Warp strip's geometry, sim.validate.clamp_chain) in the mildly nonlinear regime: order 1's
    # error swings with the clamp position (O(h^2)), order 2's spread is several times smaller and falls faster
    from sim.validate import clamp_chain

    fs = (-0.45, -0.05, 0.25)
    spread = {}
    for order, h in ((1, 0.006), (2, 0.006), (2, 0.003)):
        errs = [clamp_chain(0.03, 0.024, h, f, "angle", order)["error_percent"] for f in fs]
        spread[order, h] = max(errs) - min(errs)
    assert spread[2, 0.006] < 0.5 * spread[1, 0.006]
    assert spread[2, 0.003] < 0.25 * spread[2, 0.006]  # O(h^3) would be 1/8


def test_warp_strip_spread_collapses_at_c_over_h_2():
    # the Warp strip (cell shear, angle form) at c/h = 2, L = 2c, at three clamp positions including the sliver
    # that caps order 1's weight (f = -0.05): order 2's errors lie within a band several times narrower
    from sim import elastica
    from sim.solver import solve

    def err(f, order):
        p = ClothParams.from_bending_length(0.012, shear_model="cell", bend_form="angle", clamp_order=order)
        model, init = SB.build_strip_model([p], 0.024, 0.012, 0.006, clamp_line=f * 0.006)
        res = solve(model, init, max_steps=200000, speed_tol=2e-5, check_every=200)
        g = model.grid
        pos = res.positions[0].reshape(g.ny, g.nx, 3)
        tip = pos[:, -1].mean(0) + 0.5 * (pos[:, -1].mean(0) - pos[:, -2].mean(0))
        return 100 * (elastica.bending_length_from_tip(SB.strip_free_length(g, 3) - f * 0.006, -tip[2]) / 0.012 - 1)

    fs = (-0.45, -0.05, 0.05)
    e1 = [err(f, 1) for f in fs]
    e2 = [err(f, 2) for f in fs]
    assert max(e1) - min(e1) > 6.0  # order 1: -3.5, -5.8 (capped), +2.8 %
    assert max(e2) - min(e2) < 0.25 * (max(e1) - min(e1))
    assert max(abs(x) for x in e2) < 4.0
