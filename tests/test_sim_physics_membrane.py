"""The in-plane springs and bending at short bending length (c/h = 2, hinge angles up to 0.6 rad per cell).

A strip bent into a cylinder has no membrane strain in the continuum, so its bending length must not depend on
the stretch and shear stiffness. Along a grid line the lattice bends as a hinged chain of flat cells (no spring
spans a hinge), so it is free of membrane locking there; at 45° to the grid it is not (docs/simulator.md,
"Membrane locking": measured by ``python -m sim.validate --only locking``, not a test, because it is a known
shortfall of the model rather than a property it has).

The same strips check the bending length's accuracy at c/h = 2, the coarsest ratio the product drapes on its
search grid: the fit's resolution rule (``sim.fitting.fit.fine_spacing_for``) hands only c < 2 h to a finer grid.
There the error is the clamp's O(h²) error, which depends on where the clamp falls between two nodes, and the
drape's clamp circle crosses the grid lines at every position. The default clamp (``clamp_order`` 3, the balanced
second-order clamp; docs/simulator.md, "The balanced second-order clamp") is within 3 % at every position
(−1.2 … +2.1 %); the order-1 clamp (the default until session 8) spans −5.9 … +2.8 % and fails the same check at
its capped sliver, which the test shows each run. The error falls as h² at fixed c and clamp position (c/h = 2 →
4), which fails if the clamp or the bend form regresses to first order."""

from __future__ import annotations

import dataclasses

import pytest

from sim.params import ClothParams
from tests.test_sim_physics import _cantilever_c

# the clamp line's place between two nodes, in spacings (build_strip_model(clamp_line=f h)): six positions across
# the cell, both sides of the node clamp (f = -1/2) and of the sliver f in (-1/6, 0) where order 1 caps its weight
CLAMP_POSITIONS = (-0.45, -0.25, -0.05, 0.05, 0.25, 0.45)


def assert_membrane_free_and_accurate(**model):
    """The shared body of this test and its cell-shear twin (tests/test_sim_physics_shear.py)."""
    from sim.fitting.fit import FitOptions, fine_spacing_for

    c, h = 0.012, 0.006  # c = 1.2 cm at the default 6 mm spacing
    assert fine_spacing_for(c, h, FitOptions()) is None  # the product does drape this c/h = 2 on the 6 mm grid
    soft, stiff = (_cantilever_c(ClothParams.from_bending_length(c, stretch_stiffness=k, shear_stiffness=k / 2,
                                                                 **model), 2 * c, h) for k in (15.0, 480.0))
    # 32x the membrane stiffness: any spurious membrane strain of the bent strip would stiffen it
    assert stiff == pytest.approx(soft, rel=0.005)
    # the 3 % goal at c/h = 2 at every place the clamp can fall between nodes, with the default clamp
    p = ClothParams.from_bending_length(c, stretch_stiffness=15.0, shear_stiffness=7.5, **model)
    errors = {f: _cantilever_c(p, 2 * c, h, clamp_frac=f) / c - 1 for f in CLAMP_POSITIONS}
    assert max(abs(e) for e in errors.values()) < 0.03, errors
    # the check can fail: the order-1 clamp at its capped sliver (f = -0.05) is 5.8 % soft
    order1 = dataclasses.replace(p, clamp_order=1)
    assert abs(_cantilever_c(order1, 2 * c, h, clamp_frac=-0.05) / c - 1) > 0.03
    # and at fixed c and clamp position the error falls as h^2: halving h leaves below 0.35 of it (a quarter for
    # O(h^2), a half for O(h); 0.35 lies between), unless it is already at the strips' noise (0.25 %); at the
    # position where the c/h = 2 error is largest
    worst = max(errors, key=lambda f: abs(errors[f]))
    fine = _cantilever_c(p, 2 * c, h / 2, clamp_frac=worst) / c - 1
    assert abs(fine) < max(0.35 * abs(errors[worst]), 0.0025), (errors[worst], fine)


def test_grid_aligned_cantilever_does_not_depend_on_membrane_stiffness():
    # the springs membrane (axial + diagonal springs; the model shipped before the cell shear became the default)
    assert_membrane_free_and_accurate(shear_model="springs")
