"""Each garment's own settle (``sim.tryon.tryon.GARMENT_SETTLE``, docs/tryon.md "A settle per garment"): the
A-line and the dress take the SSOR-Chebyshev solve with its tension gate, the circular skirt settle's plain
defaults and then that solve from the settled state (two stages); a caller's options go on top, and
``garment_settle=False`` gives the plain defaults for any garment."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.settle import ELEVENTH_ROUND_TWO_STAGE, TENTH_ROUND_SOLVE
from sim.tryon.tryon import GARMENT_SETTLE, run_tryon

COARSE = dict(spacing=0.08, length=0.3, max_steps=30)


def short_run(garment: str, **options):
    return run_tryon(ClothParams.from_bending_length(0.02), garment=garment, **COARSE, **options)


def test_every_garment_has_its_settle():
    from sim.tryon.garment import GARMENTS

    assert set(GARMENT_SETTLE) == set(GARMENTS)
    assert GARMENT_SETTLE["skirt"] == ELEVENTH_ROUND_TWO_STAGE
    assert GARMENT_SETTLE["a-line"] == GARMENT_SETTLE["dress"] == TENTH_ROUND_SOLVE


@pytest.mark.parametrize("garment", ["a-line", "dress"])
def test_the_garments_settle_is_the_one_that_runs(garment):
    own = short_run(garment)
    plain = short_run(garment, garment_settle=False)
    assert own.settle_options == TENTH_ROUND_SOLVE and plain.settle_options == {}
    assert own.summary()["settle_options"] == TENTH_ROUND_SOLVE
    # the same garment after the same steps: the 8-sweep Chebyshev solve moves it elsewhere than 4 plain sweeps
    assert np.abs(own.positions - plain.positions).max() > 1e-5
    # and is the solve one gets by passing the options by hand
    by_hand = short_run(garment, garment_settle=False, **TENTH_ROUND_SOLVE)
    np.testing.assert_array_equal(own.positions, by_hand.positions)


def test_a_callers_options_go_on_top():
    r = short_run("a-line", iterations=4, chebyshev_rho=0.0)
    assert r.settle_options == {**TENTH_ROUND_SOLVE, "iterations": 4, "chebyshev_rho": 0.0}
    skirt = short_run("skirt")
    assert skirt.settle_options == ELEVENTH_ROUND_TWO_STAGE
    assert skirt.result.polish_step > 0  # the second stage ran
