"""The balanced second-order clamp (ClothParams.clamp_order = 3: order 2's two-hinge closure with gamma = 1/16 and the
0.5 h held set; docs/simulator.md, "The balanced second-order clamp"): its weights, held set and time-step rows,
that it is a model field like the others, and that orders 1 and 2 are untouched by it."""

import numpy as np
import pytest

from sim import builder as SB
from sim import kernels as K
from sim.params import CLAMP_ORDERS, MODEL_FIELDS, ClothParams, model_settings
from tests.test_sim_physics_clamp6 import line_stiffness

GAMMA = 1.0 / 16.0


@pytest.mark.parametrize("e", [0.5, 0.62, 0.8, 1.0, 1.2, 1.45])
def test_balanced_weights_hold_a_shifted_constant_curvature_field(e):
    # the gamma family's exact discrete equilibrium is the sampled w = xi^2 lowered by 2 gamma (in h^2 a): the forces
    # on the free nodes vanish but at the truncated far end; the same field is not an equilibrium of order 2's weights
    c_h, c_f = (float(x) for x in SB.clamp2_weights(e, rule=SB.clamp2_rule(3)))
    assert c_h == pytest.approx(1.0 / (0.5 * e * e - GAMMA)) and c_f == pytest.approx(2.0 / (1 + 2 * e - e * e + 2 * GAMMA))
    xi = e + np.arange(10)
    kff, _ = line_stiffness(3, 10, c_h, c_f)
    assert np.allclose((kff @ (xi ** 2 - 2 * GAMMA))[:8], 0.0, atol=1e-9)
    c_h2, c_f2 = (float(x) for x in SB.clamp2_weights(e, rule=SB.clamp2_rule(2)))
    kff2, _ = line_stiffness(3, 10, c_h2, c_f2)
    assert np.abs(kff2 @ (xi ** 2 - 2 * GAMMA))[:2].max() > 0.1


def test_balanced_weight_ranges():
    rule = SB.clamp2_rule(3)
    assert (rule.gamma, rule.hold) == (GAMMA, 0.5)
    e = np.r_[np.linspace(0.5, 1.4999, 200), 1.0]
    c_h, c_f = SB.clamp2_weights(e, rule=rule)
    assert c_h.max() == pytest.approx(16.0) and c_h.min() > 0.5  # no clipping inside the held set's range of e
    assert c_f.min() == pytest.approx(2 / 2.125) and c_f.max() < 4 / 3  # 0.94 at the node clamp, below 1 allowed
    # order 2's rule is the CLAMP2_* constants (what session 6's patched studies changed)
    assert SB.clamp2_rule(2) == SB.Clamp2Rule(SB.CLAMP2_GAMMA, SB.CLAMP2_HOLD, SB.CLAMP2_HINGE_RANGE,
                                              SB.CLAMP2_FIRST_RANGE)


def test_balanced_strip_weights_and_held_set():
    h = 0.004
    for f in (-0.45, -0.05, 0.05, 0.3):
        p = ClothParams.from_bending_length(0.012, clamp_order=3)
        model, _ = SB.build_strip_model([p], 0.024, 0.012, h, clamp_line=f * h)
        cw = model.clamp.reshape(model.grid.ny, model.grid.nx, 4)[1]
        x = np.arange(model.grid.nx) - 1.5
        held = cw[:, 2] > 0.5
        assert np.array_equal(held, x < f + 0.5)  # the held set of order 1 (0.5 h), not order 2's 0.4 h
        first = int(np.argmax(~held))
        c_h, c_f = SB.clamp2_weights(x[first] - f, rule=SB.clamp2_rule(3))
        assert cw[first - 1, 0] == pytest.approx(c_h, rel=1e-4) and cw[first, 0] == pytest.approx(c_f, rel=1e-4)
        assert np.all(cw[first + 1:, 0] == 1.0) and np.all(cw[:first - 1, 0] == 1.0)


def _dense_rows(grid, cw):
    """Largest Gershgorin row and eigenvalue of the x-line, y-line and twist stencil matrices over the moving
    nodes, assembled densely stencil by stencil (an independent check of builder.bending_row_bounds)."""
    a = grid.active.reshape(grid.ny, grid.nx)
    mov = grid.active & (cw[:, 2] < 0.5)
    idx = -np.ones(grid.ncell, dtype=int)
    idx[mov] = np.arange(mov.sum())
    n = int(mov.sum())
    mats = [np.zeros((n, n)) for _ in range(3)]

    def add(m, nodes, coef, w):
        sel = [(idx[k], c) for k, c in zip(nodes, coef) if idx[k] >= 0]
        for r, cr in sel:
            for s, cs in sel:
                m[r, s] += w * cr * cs

    nx = grid.nx
    for j in range(grid.ny):
        for i in range(grid.nx):
            b = j * nx + i
            if 0 < i < nx - 1 and a[j, i - 1] and a[j, i] and a[j, i + 1]:
                add(mats[0], [b - 1, b, b + 1], [1.0, -2.0, 1.0], cw[b, 0])
            if 0 < j < grid.ny - 1 and a[j - 1, i] and a[j, i] and a[j + 1, i]:
                add(mats[1], [b - nx, b, b + nx], [1.0, -2.0, 1.0], cw[b, 1])
            if i < nx - 1 and j < grid.ny - 1 and a[j, i] and a[j, i + 1] and a[j + 1, i] and a[j + 1, i + 1]:
                add(mats[2], [b, b + 1, b + nx, b + nx + 1], [1.0, -1.0, -1.0, 1.0], cw[b, 3])
    return [np.abs(m).sum(axis=1).max() for m in mats], [np.linalg.eigvalsh(m).max() for m in mats]


def test_balanced_time_step_uses_the_assembled_rows():
    # a coarse drape grid: bending_row_bounds equals the densely assembled rows of all three families, bounds their
    # spectra, exceeds the interior's 16 on the lines (c_H up to 16), and the cloth's time step is bounded with them
    p = ClothParams.from_bending_length(0.04, clamp_order=3, clamp_radius=0.071)
    model, _ = SB.build_drape_model([p], [0], spacing=0.012)
    g, cw = model.grid, model.clamp.astype(float)
    rows = SB.bending_row_bounds(g, cw)
    dense, eig = _dense_rows(g, cw)
    assert rows == pytest.approx(tuple(dense))
    assert all(e <= r + 1e-9 for e, r in zip(eig, rows))
    assert rows[0] > 16.0
    mass = float(model.prm[0, K.P_MASS])
    assert model.prm[0, K.P_DT] == np.float32(SB.stable_dt(p, 0.012, mass, rows))
    # smaller than the order-1 bound (by 0.01 % here: the stretch springs dominate it; float32 rows round it away)
    assert SB.stable_dt(p, 0.012, mass, rows) < SB.stable_dt(p, 0.012, mass)


def test_balanced_is_a_model_field_and_orders_1_2_are_unchanged():
    assert "clamp_order" in MODEL_FIELDS and 3 in CLAMP_ORDERS
    p3 = ClothParams.from_bending_length(0.02, clamp_order=3)
    assert model_settings(p3)["clamp_order"] == 3 and p3.to_dict()["clamp_order"] == 3
    # order 3 changes the clamp data and nothing else of the model; orders 1 and 2 keep their own rules
    m = {o: SB.build_drape_model([ClothParams.from_bending_length(0.02, clamp_order=o)], [1], spacing=0.01)
         for o in (1, 2, 3)}
    rest = m[1][0].rest[0]
    assert np.array_equal(m[1][0].clamp, SB.clamp_arrays(m[1][0].grid, rest, 0.09).astype(np.float32))
    assert np.array_equal(m[2][0].clamp, SB.clamp_arrays(m[2][0].grid, rest, 0.09, order=2).astype(np.float32))
    assert not np.array_equal(m[3][0].clamp[:, [0, 1]], m[1][0].clamp[:, [0, 1]])
    assert np.array_equal(m[3][0].clamp[:, 2], m[1][0].clamp[:, 2])  # the same 0.5 h held set as order 1
    other = [i for i in range(K.NPARAM) if i != K.P_DT]
    assert np.array_equal(m[3][0].prm[:, other], m[1][0].prm[:, other])


@pytest.mark.parametrize("bad", [0, 4, True, "3", 2.5])
def test_bad_clamp_order_names_the_choices(bad):
    from scanner_io.errors import InputError

    with pytest.raises(InputError, match=r"clamp order must be one of 1, 2, 3 \(.*balanced"):
        ClothParams.from_bending_length(0.012, clamp_order=bad).validate()


def test_balanced_is_the_default_and_held_columns_ignore_the_order():
    assert ClothParams.from_bending_length(0.012).clamp_order == 3 and model_settings()["clamp_order"] == 3
    # a strip on whole held columns has no clamp line between nodes: the same model for every clamp order
    models = [SB.build_strip_model([ClothParams.from_bending_length(0.012, clamp_order=o)], 0.024, 0.012, 0.006)[0]
              for o in CLAMP_ORDERS]
    for m in models[1:]:
        assert np.array_equal(m.clamp, models[0].clamp) and np.array_equal(m.prm, models[0].prm)


def test_simulate_takes_the_clamp_order(cli):
    import json

    r = cli("simulate", "--bending-length", "0.02", "--spacing", "0.012", "--clamp-order", "3", "--max-steps", "400",
            "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["params"]["clamp_order"] == 3
    bad = cli("simulate", "--bending-length", "0.02", "--clamp-order", "4", "--json", "-")
    assert bad.returncode == 2 and "invalid choice" in bad.stderr and "Traceback" not in bad.stderr
