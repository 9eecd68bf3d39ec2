"""The cantilever's coarse-grid error at c/h = 2 is the discrete chain's, not the membrane's or the tip mass's:
the Warp strip (stretchable, cell shear, angle bend form) and an inextensible hinged chain with the same clamp
and tip discretisation (sim.validate.clamp_offset_chain) agree, with the clamp line at two places between nodes."""

import pytest

from sim import elastica
from sim.builder import build_strip_model, strip_free_length
from sim.params import ClothParams
from sim.solver import solve
from sim.validate import clamp_offset_chain, hinged_chain_cantilever

C, LENGTH, H = 0.012, 0.024, 0.006  # c/h = 2, free length 2c: the case issue #3 left at +3.7 %


def _warp_error(clamp_line_fraction):
    # the order-1 clamp (the default until session 8): its sub-cell hinge weight is what the chain reproduces
    p = ClothParams.from_bending_length(C, shear_model="cell", bend_form="angle", clamp_order=1)
    frac = clamp_line_fraction
    model, init = build_strip_model([p], LENGTH, 0.012, H, clamp_line=None if frac is None else frac * H)
    res = solve(model, init, max_steps=200000, speed_tol=2e-5, check_every=200)
    assert res.converged[0]
    g = model.grid
    pos = res.positions[0].reshape(g.ny, g.nx, 3)
    tip = pos[:, -1].mean(0) + 0.5 * (pos[:, -1].mean(0) - pos[:, -2].mean(0))
    free = strip_free_length(g) if frac is None else strip_free_length(g, 3) - frac * H
    return free, 100 * (elastica.bending_length_from_tip(free, -tip[2]) / C - 1)


@pytest.mark.parametrize("warp_fraction, chain_offset", [(None, -0.5), (-0.25, 0.25)])
def test_warp_strip_is_the_hinged_chain(warp_fraction, chain_offset):
    # builder's clamp_line fraction f < 0 holds nodes up to -h/2: the clamp lies (f + 1/2) h beyond the last held one
    free, warp = _warp_error(warp_fraction)
    chain = clamp_offset_chain(C, LENGTH, H, "angle", chain_offset)
    assert chain["free_length_m"] == pytest.approx(free, abs=1e-9)
    assert abs(warp - chain["error_percent"]) < 0.15, (warp, chain["error_percent"])


def test_clamp_offset_chain_at_minus_half_is_the_strip_chain():
    a = clamp_offset_chain(C, LENGTH, H, "angle", -0.5)["error_percent"]
    b = 100 * (hinged_chain_cantilever(C, LENGTH, H, "angle") / C - 1)
    assert a == pytest.approx(b, abs=0.02)
    # and the clamp position between nodes moves the coarse error by several points (the finding)
    assert clamp_offset_chain(C, LENGTH, H, "angle", 0.0)["error_percent"] < a - 5.0
