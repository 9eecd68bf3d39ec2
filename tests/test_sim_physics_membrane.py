"""The in-plane springs and bending at short bending length (c/h = 2, hinge angles up to 0.6 rad per cell).

A strip bent into a cylinder has no membrane strain in the continuum, so its bending length must not depend on
the stretch and shear stiffness. Along a grid line the lattice bends as a hinged chain of flat cells (no spring
spans a hinge), so it is free of membrane locking there; at 45° to the grid it is not (docs/simulator.md,
"Membrane locking": measured by ``python -m sim.validate --only locking``, not a test, because it is a known
shortfall of the model rather than a property it has)."""

from __future__ import annotations

import pytest

from sim.params import ClothParams
from tests.test_sim_physics import _cantilever_c


def test_grid_aligned_cantilever_does_not_depend_on_membrane_stiffness():
    # c = 12 mm at h = 6 mm: the coarsest ratio the drape uses (c = 1.2 cm at the default spacing)
    c = 0.012
    soft, stiff = (_cantilever_c(ClothParams.from_bending_length(c, stretch_stiffness=k, shear_stiffness=k / 2),
                                 2 * c, 0.006) for k in (15.0, 480.0))
    # 32x the membrane stiffness: any spurious membrane strain of the bent strip would stiffen it
    assert stiff == pytest.approx(soft, rel=0.005)
    # and the strip still recovers c within the 3 % asked (it is +2.3 % at c/h = 2: O(h^2) from the clamp)
    assert abs(soft / c - 1) < 0.03
