"""Physics of the cloth model against analytic results: the heavy cantilever (elastica) recovers the bending
length that the parameters say, B and w act only through B/w, and the in-plane springs stay stiff."""

from __future__ import annotations

import numpy as np
import pytest

from sim import elastica
from sim.builder import build_strip_model, strip_free_length
from sim.params import ClothParams
from sim.solver import solve


def _cantilever_c(params: ClothParams, length: float, spacing: float, width: float = 0.012,
                  clamp_frac: float | None = None) -> float:
    """Bending length of a cantilever strip from its tip drop. ``clamp_frac``: the clamp line at that many
    spacings between two nodes (the drape's sub-cell clamp, build_strip_model's clamp_line); None: two whole
    columns held."""
    clamp = {} if clamp_frac is None else {"clamp_line": clamp_frac * spacing}
    model, init = build_strip_model([params], length, width, spacing, **clamp)
    res = solve(model, init, max_steps=200000, speed_tol=2e-5, check_every=200)
    assert res.converged[0]
    g = model.grid
    pos = res.positions[0].reshape(g.ny, g.nx, 3)
    last, before = pos[:, -1].mean(axis=0), pos[:, -2].mean(axis=0)
    tip = last + 0.5 * (last - before)  # the tip cell's edge, half a spacing beyond the last node
    free = strip_free_length(g) if clamp_frac is None else strip_free_length(g, 3) - clamp_frac * spacing
    return elastica.bending_length_from_tip(free, -tip[2])


def test_elastica_reference_matches_peirce_classic_angle():
    # Peirce's cantilever: at L = 2c the chord angle is 41.5 degrees (the standard cantilever tester's incline)
    shape = elastica.cantilever_shape(0.04, 0.02)
    angle = np.degrees(np.arctan2(-shape[-1, 1], shape[-1, 0]))
    assert abs(angle - 41.5) < 0.3
    assert elastica.bending_length_from_tip(0.05, elastica.tip_deflection(0.05, 0.017)) == pytest.approx(0.017, rel=1e-3)


@pytest.mark.parametrize("c,length,spacing", [(0.02, 0.04, 0.004), (0.02, 0.06, 0.003), (0.01, 0.03, 0.0015)])
def test_cantilever_recovers_bending_length(c, length, spacing):
    p = ClothParams.from_bending_length(c, areal_density=0.15)
    c_sim = _cantilever_c(p, length, spacing)
    assert abs(c_sim / c - 1) < 0.03, f"cantilever bending length {c_sim * 1e3:.2f} mm vs {c * 1e3:.2f} mm"


def test_cantilever_converges_under_refinement():
    p = ClothParams.from_bending_length(0.02)
    errs = [abs(_cantilever_c(p, 0.048, h) / 0.02 - 1) for h in (0.008, 0.004)]
    assert errs[1] < 0.01
    assert errs[1] <= errs[0] + 1e-3


@pytest.mark.parametrize("ratio", [4.0, 0.25])
def test_cantilever_orthotropic_warp(ratio):
    # the strip runs along the grid's x lines (the warp): it must see B_warp = B*sqrt(ratio), whatever the
    # twist stencil weight that the ratio implies
    b = 0.2 * 9.81 * 0.02 ** 3
    c_warp = _cantilever_c(ClothParams(bending_rigidity=b, areal_density=0.2, bending_ratio=ratio), 0.04, 0.004)
    assert c_warp == pytest.approx(0.02 * ratio ** (1 / 6), rel=0.03)


@pytest.mark.parametrize("frac", [-0.45, 0.4])
def test_cantilever_clamped_between_grid_nodes(frac):
    # the drape's clamp (sim.builder.clamp_arrays) holds nodes whose cell reaches into the clamp and weights
    # the triplet on the clamp line by h / (free part of the cell): the strip must bend from the clamp
    # line itself, wherever it falls between two nodes (with unit weights these two cases are off by -10 %
    # and -7 % in the bending length)
    h, c = 0.004, 0.02
    c_sim = _cantilever_c(ClothParams.from_bending_length(c), 0.04, h, clamp_frac=frac)
    assert abs(c_sim / c - 1) < 0.015, f"clamp at {frac:+} h: bending length {c_sim * 1e3:.2f} mm vs {c * 1e3:.0f} mm"


@pytest.mark.parametrize("frac", [-0.45, 0.0, 0.4])
def test_twist_weights_across_a_straight_clamp(frac):
    # a clamp along a grid line at x = X_c between nodes: the twist cells between the last held column K and
    # the first free one change their slope over x_{K+1} - X_c instead of h, so they get h / (x_{K+1} - X_c);
    # every other cell keeps weight 1 (sim.builder.twist_weights) apart from the free edge's hem weights
    # (sim.builder.hem_weights; cells at the strip's long edges), which are divided out here
    from sim.builder import hem_weights

    h = 0.004
    model, _ = build_strip_model([ClothParams.from_bending_length(0.02)], 0.04, 0.012, h, clamp_line=frac * h)
    g = model.grid
    cw = model.clamp.reshape(g.ny, g.nx, 4)
    x = model.rest[0].reshape(g.ny, g.nx, 3)[0, :, 0]
    held = cw[0, :, 2] > 0.5
    k = int(np.flatnonzero(held).max())
    assert held[:k + 1].all() and not held[k + 1:].any()
    expected = h / (x[k + 1] - frac * h)
    assert cw[:-1, k, 3] == pytest.approx(np.full(g.ny - 1, expected), rel=1e-4)
    from sim import builder

    hem = hem_weights(g, (cw[..., 2] > 0.5).reshape(-1)).reshape(g.ny, g.nx, 3)[..., 2]
    assert np.all(hem[:-1, k] == 1.0)  # the cells across the clamp get no hem weight
    if not builder.HEM_WEIGHTS:  # hem weights off (the shipped default): the model carries none
        hem = np.ones_like(hem)
    others = np.delete(cw[:-1, :-1, 3] / hem[:-1, :-1], k, axis=1)
    assert others == pytest.approx(np.ones_like(others), rel=1e-6)


def test_hem_weights_count_every_free_node_cell_once():
    # sim.builder.hem_weights gives the bending energy of the cells that no stencil is centred on (at the
    # circular hem's staircase) to the nearest stencil: then, per grid line, the triplet weights add up to the
    # number of nodes of each chain (run of sample nodes) of >= 3 nodes, and the twist-cell weights to the
    # number of nodes that have a complete cell: each node's cell is counted exactly once (an O(h^2)
    # quadrature of the bending energy up to the edge). Counted here independently, row by row.
    from sim.builder import disc_grid, hem_weights

    g = disc_grid(0.3, 0.01)
    act = g.active.reshape(g.ny, g.nx)
    w = hem_weights(g, np.zeros(g.ncell, dtype=bool)).reshape(g.ny, g.nx, 3)
    for axis, lines in ((0, act), (1, act.T)):
        wl = w[..., axis] if axis == 0 else w[..., axis].T
        for row, wrow in zip(lines, wl):
            padded = np.concatenate([[False], row, [False]])
            starts = np.flatnonzero(~padded[:-1] & padded[1:])
            ends = np.flatnonzero(padded[:-1] & ~padded[1:])
            for s, e in zip(starts, ends):  # chain = nodes s .. e-1
                if e - s >= 3:
                    assert wrow[s + 1:e - 1].sum() == pytest.approx(e - s)
    cell = act[:-1, :-1] & act[1:, :-1] & act[:-1, 1:] & act[1:, 1:]
    has_cell = np.zeros_like(act)
    for dj in (0, 1):
        for di in (0, 1):
            has_cell[dj:dj + g.ny - 1, di:di + g.nx - 1] |= cell
    assert w[:-1, :-1, 2][cell].sum() == pytest.approx(has_cell.sum())
    interior = cell.copy()
    interior[1:-1, 1:-1] &= cell[:-2, 1:-1] & cell[2:, 1:-1] & cell[1:-1, :-2] & cell[1:-1, 2:] & cell[:-2, :-2] & cell[2:, 2:] & cell[:-2, 2:] & cell[2:, :-2]
    assert np.all(w[:-1, :-1, 2][interior] == 1.0)
    assert w[:-1, :-1, 2][cell].max() > 1.0  # the staircase cells do get weight


def test_hem_weights_stiffen_the_oblique_free_edge():
    # a 16 mm wide strip along the grid's diagonal (h = 4 mm) is 16 % soft in the bending length with
    # truncated edge stencils; the hem weights (sim.builder.hem_weights, opt-in) halve that, and the
    # weighted triplets' centre term (kernels.line_bend) keeps the forces conservative: the strip converges
    from sim.validate import diagonal_cantilever

    r = diagonal_cantilever(0.02, 0.04, 0.016, 0.004, weight_hem=True)
    assert r["converged"]
    assert -8.0 < r["error_percent"] < 0.0, r["error_percent"]
