"""The solver's speed settings keep the physics: the time step's membrane bound holds for the assembled
lattice (and is tight), and the tail damping changes the path to the equilibrium, not the equilibrium (where
the equilibrium is unique: a drape is multistable, see test_tail_damping_changes_the_path_not_the_equilibrium)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from sim import kernels as K
from sim.builder import build_drape_model, disc_grid, stable_dt
from sim.params import ClothParams
from sim.solver import solve


def membrane_stiffness(active: np.ndarray, nx: int, ny: int, ks: float, kd: float) -> sp.csr_matrix:
    """The flat lattice's linearised in-plane spring stiffness (3N x 3N): k n n^T blocks for every axial
    (k_s) and diagonal (k_d) spring between two active nodes (no tension at rest, so no geometric term)."""
    idx = -np.ones(nx * ny, dtype=int)
    idx[active] = np.arange(active.sum())
    rows, cols, vals = [], [], []
    j, i = np.divmod(np.flatnonzero(active), nx)
    for (di, dj), k in (((1, 0), ks), ((0, 1), ks), ((1, 1), kd), ((-1, 1), kd)):
        ok = (i + di >= 0) & (i + di < nx) & (j + dj < ny)
        a = idx[(j * nx + i)[ok]]
        b = idx[((j + dj) * nx + i + di)[ok]]
        keep = b >= 0
        a, b = a[keep], b[keep]
        n = np.array([di, dj, 0.0]) / np.hypot(di, dj)
        block = k * np.outer(n, n)
        for p in range(3):
            for q in range(3):
                if block[p, q] == 0:
                    continue
                for r, c, s in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
                    rows.append(3 * r + p)
                    cols.append(3 * c + q)
                    vals.append(np.full(len(r), s * block[p, q]))
    m = 3 * int(active.sum())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m))


@pytest.mark.parametrize("ks,kd", [(60.0, 30.0), (60.0, 10.0), (20.0, 60.0)])
def test_membrane_eigenvalue_is_bounded_by_4ks_plus_4kd_and_the_bound_is_tight(ks, kd):
    # the time step uses lambda_max <= 4 k_s + 4 k_d for the springs (the infinite lattice's exact maximum,
    # at the wave vector (pi, 0)); a cut disc with free edges and held nodes has a smaller one (interlacing)
    g = disc_grid(0.30, 0.012)
    lam = eigsh(membrane_stiffness(g.active, g.nx, g.ny, ks, kd), k=1, which="LA", return_eigenvectors=False)[0]
    assert lam <= 4 * ks + 4 * kd + 1e-9
    assert lam > 0.95 * (4 * ks + 4 * kd)  # tight: the old 4 k_s + 8 k_d overestimated it by up to 8 k_d / 12 k_d
    held = g.active & (np.hypot(*(g.material_coords().T)) > 0.09)  # any principal submatrix: still bounded
    lam_held = eigsh(membrane_stiffness(held, g.nx, g.ny, ks, kd), k=1, which="LA", return_eigenvectors=False)[0]
    assert lam_held <= 4 * ks + 4 * kd + 1e-9


def test_default_time_step_uses_the_exact_membrane_bound():
    p = ClothParams.from_bending_length(0.02)
    h, m = 0.006, p.areal_density * 0.006**2
    cx, cy, ct = p.stencil_weights()
    lam = 4 * p.stretch_stiffness + 4 * p.shear_stiffness + 16 * (cx + cy + ct) / h**2
    assert stable_dt(p, h, m) == pytest.approx(0.9 * 2 * np.sqrt(m / lam), rel=1e-12)


def test_tail_damping_changes_the_path_not_the_equilibrium():
    # The equilibrium of a damped static problem does not depend on the damping where it is unique. A Cusick
    # drape is multistable in general (at c = 2 cm on this 10 mm grid seeds 12-35 rest in 7-9 nodes at DC 61.3-64.8 %),
    # so the premise is checked on seeds that rest in one mode: 8 nodes, DC 64.53-64.55 % (seeds 18, 19, 24, 27, 29,
    # 32-34). Whether the default "auto" moves multistable drapes: benchmarks/tail_damping_multistable.py
    # (docs/simulator.md, "Tail damping and multistable drapes").
    from sim.drape import DrapeResult, measure
    from sim.mesh import grid_mesh

    # The seeds are chosen so that both branches are exercised under each tail damping (measured with the seed field
    # scaled at the sample edge, session 14: seed 18 switches under 6.0 and "auto", 19 under 6.0 only, 24 under
    # neither). Before session 14 the test ran seeds 0-2 with clamp_order 1; with today's field every one of seeds
    # 0-19 switches under 6.0 there, so the default clamp is used (the property under test is the solver's).
    p = ClothParams.from_bending_length(0.02)
    seeds = [18, 19, 24]
    runs = {}
    for tail in (None, 6.0, "auto"):
        model, init = build_drape_model([p] * len(seeds), seeds, spacing=0.01)
        runs[tail] = solve(model, init, max_steps=60000, check_every=200, speed_tol=1e-4, tail_damping=tail)
        assert runs[tail].converged.all()
    base = runs[None]
    active = model.grid.active
    assert np.all(base.damping == p.damping)
    # one mode: the seeds (different perturbations) rest with one node count and DC within 0.05 points
    shapes = []
    for b, seed in enumerate(seeds):
        v, f = grid_mesh(model.grid, base.positions[b], 0.5 * p.sample_diameter)
        shapes.append(measure(DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=True, steps=0,
                                          sim_time_s=0.0, speed=0.0, residual=0.0, strain=0.0, failure=None)))
    assert len({m["nodes"] for m in shapes}) == 1 and np.ptp([m["dc_percent"] for m in shapes]) < 0.05, shapes
    # a fixed tail damping (half the shipped one) and "auto" (half of it, only for an overdamped creep: window
    # speed decaying at a rate below 0.4 c) switch a cloth only once its tail creeps; a cloth left alone follows
    # the shipped path bit for bit, one switched takes a different path to the same rest shape
    for tail in (6.0, "auto"):
        res = runs[tail]
        switched = res.damping != p.damping
        assert set(res.damping) <= {p.damping, 0.5 * p.damping}
        assert switched.any() and not switched.all(), res.damping  # both branches are exercised (seed 24 is kept)
        for b in range(len(seeds)):
            if switched[b]:
                assert not np.array_equal(res.positions[b], base.positions[b])  # a different path ...
                gap = np.linalg.norm(res.positions[b][active] - base.positions[b][active], axis=1).max()
                assert gap < 1e-3, (tail, b, gap)  # ... to the same rest shape (m; measured 0.05-0.06 mm)
            else:
                assert np.array_equal(res.positions[b], base.positions[b])


def test_tail_damping_switches_only_in_the_tail():
    # the switch needs a falling window speed below tail_speed: a solve that ends while the cloth still
    # falls fast (first 600 steps) must be bit-identical to one without the option
    p = ClothParams.from_bending_length(0.02)
    model, init = build_drape_model([p], [0], spacing=0.01)
    a = solve(model, init, max_steps=600, check_every=200, speed_tol=0.0)
    b = solve(model, init, max_steps=600, check_every=200, speed_tol=0.0, tail_damping=6.0, tail_speed=1e-3)
    assert np.array_equal(a.positions, b.positions)
    assert model.prm[0, K.P_DAMP] == pytest.approx(p.damping)  # the model's own table is left alone


@pytest.mark.parametrize("bad", ["fast", -1.0, float("nan")])
def test_bad_tail_damping_is_refused(bad):
    p = ClothParams.from_bending_length(0.02)
    model, init = build_drape_model([p], [0], spacing=0.01)
    with pytest.raises(ValueError, match="tail_damping"):
        solve(model, init, max_steps=10, tail_damping=bad)
