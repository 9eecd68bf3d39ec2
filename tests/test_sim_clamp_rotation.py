"""The clamp's discretisation must not depend on how the grid is turned in the pedestal frame.

An orthotropic drape turns its grid with the warp (ClothParams.bending_axis_deg; grid_angle_deg turns it further),
and the pedestal and the clamp are circles: in the grid's own frame a turned drape is the same problem, so every
per-node clamp weight (sim.builder.clamp_arrays: the line hinges, the held flag, the twist cells across the clamp)
must be the unturned one. The twist weights once took the cell's extent along the clamp normal from the normal's
pedestal-frame components: at a warp of 30 deg that made the clamp mirror-asymmetric about the warp, and every seed
of a cell/angle drape on the 12 mm grid settled into one chiral node pattern with its second harmonic 7.6 deg off
the warp (benchmarks/results/adopt8o_ratio_profile_prefix.json; docs/fitting.md, "The orthotropic round trip
under the cell/angle default")."""

import numpy as np
import pytest

from sim.builder import build_drape_model
from sim.params import ClothParams


def _clamp(spacing: float, **kw) -> np.ndarray:
    model, _ = build_drape_model([ClothParams.from_bending_length(0.02, **kw)], [0], spacing=spacing)
    return model.clamp.reshape(model.grid.ncell, 4).astype(float), model.grid.active


@pytest.mark.parametrize("spacing", [0.012, 0.006])
@pytest.mark.parametrize("turn", [dict(bending_axis_deg=30.0, bending_ratio=2.0), dict(bending_axis_deg=17.0),
                                  dict(grid_angle_deg=45.0), dict(bending_axis_deg=-60.0, bending_ratio=0.5)])
def test_clamp_weights_do_not_depend_on_the_grid_rotation(spacing, turn):
    ref, active = _clamp(spacing)
    turned, _ = _clamp(spacing, **turn)
    assert np.array_equal(turned[active, 2], ref[active, 2])  # the same nodes are held
    across = active & (np.abs(ref[:, 3] - 1.0) > 1e-6)
    assert across.sum() > 20  # the clamp-straddling twist cells are there to compare
    # line hinges and twist cells, to float32 round-off of the turned rest positions
    np.testing.assert_allclose(turned[active][:, [0, 1, 3]], ref[active][:, [0, 1, 3]], rtol=1e-5, atol=1e-6)
