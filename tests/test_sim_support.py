"""The lowered support plate (ClothParams.support_speed, opt-in; docs/simulator.md, "A lowered support plate"):
the default drop is unchanged, the plate holds the overhang while it is above it, the solver does not call a cloth
that moves down with a slow plate converged, and the final drape is an equilibrium without the plate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scanner_io.errors import InputError
from sim import kernels as K
from sim.builder import build_drape_model
from sim.params import ClothParams
from sim.solver import SUPPORT_TOUCH, solve

COARSE = 0.01  # m: small grids keep these tests fast
C = 0.02  # m


def _overhang_min_z(x: np.ndarray, moving: np.ndarray, rp: float) -> float:
    p = x[moving]
    return float(p[np.hypot(p[:, 0], p[:, 1]) > rp, 2].min())


@pytest.mark.parametrize("kernel", ["reference", "fast"])
def test_default_drop_unchanged_beside_a_plate(kernel):
    # a default cloth solved alone and in one launch with a plate-lowered cloth (the plate's code path, its extra
    # launch and the per-chunk parameter upload all active) ends bit-identical; the plate cloth took another path
    # (on this coarse grid it can end in the same mode, i.e. the same rest shape to the convergence tolerance).
    # Seed 0: both cloths converge within the budget (2850 and 3300 steps); seed 3, used before the seed field was
    # scaled at the sample edge (session 14), now creeps to 9200 steps
    p = ClothParams.from_bending_length(C)
    model, init = build_drape_model([p], [0], spacing=COARSE)
    assert model.prm[0, K.P_SUPV] == 0.0
    alone = solve(model, init, max_steps=4000, kernel=kernel)
    assert alone.support_release_s is None
    lowered = dataclasses.replace(p, support_speed=0.1)
    model2, init2 = build_drape_model([lowered, p], [0, 0], spacing=COARSE)
    both = solve(model2, init2, max_steps=4000, kernel=kernel)
    assert alone.converged[0] and both.converged.all()
    assert np.array_equal(alone.positions[0], both.positions[1])
    assert alone.steps[0] == both.steps[1]
    assert both.support_release_s[0] > 0.3 and np.isnan(both.support_release_s[1])  # the plate held only cloth 0
    assert not np.array_equal(both.positions[0], both.positions[1])


def test_cloth_stays_on_the_plate_while_it_is_above_the_hem():
    vs = 0.1
    p = ClothParams.from_bending_length(C, support_speed=vs)
    model, init = build_drape_model([p], [0], spacing=COARSE)
    moving, rp, dt = model.moving_nodes()[0], 0.09, float(model.dt()[0])
    seen = []

    def watch(prog):
        zs = -vs * prog.steps * dt
        seen.append((zs, _overhang_min_z(prog.positions(0), moving, rp)))

    res = solve(model, init, max_steps=6000, check_every=50, callback=watch)
    assert res.converged[0]
    zs, low = np.array(seen).T
    above_hem = zs > low.min()  # the plate above the drape's lowest point of the whole run
    assert above_hem.sum() > 20
    assert np.all(low[above_hem] >= zs[above_hem] - 1e-5)  # never below the plane
    early = zs > -0.02
    assert np.all(low[early] < zs[early] + 1e-4)  # and it does rest on it: the check above is not vacuous
    # without the plate the same cloth is well below that height at the same times
    free = solve(*build_drape_model([dataclasses.replace(p, support_speed=0.0)], [0], spacing=COARSE),
                 max_steps=400, check_every=50)
    assert _overhang_min_z(free.positions[0], moving, rp) < -vs * 400 * dt - 0.01


def test_final_drape_converges_above_nothing():
    p = ClothParams.from_bending_length(C, support_speed=0.1)
    model, init = build_drape_model([p], [1], spacing=COARSE)
    moving = model.moving_nodes()[0]
    res = solve(model, init, max_steps=6000)
    assert res.converged[0]
    t_end = float(res.sim_time[0])
    assert 0.0 < res.support_release_s[0] < t_end
    # the plate, at its speed, is now far below the hem
    assert _overhang_min_z(res.positions[0], moving, 0.09) > -0.1 * t_end + SUPPORT_TOUCH
    # and the drape is an equilibrium by itself: released there without the plate it barely moves
    free_model, _ = build_drape_model([dataclasses.replace(p, support_speed=0.0)], [1], spacing=COARSE)
    again = solve(free_model, res.positions.reshape(-1, 3), max_steps=4000)
    assert again.converged[0]
    assert np.abs(again.positions - res.positions).max() < 2e-3


def test_slow_plate_is_not_taken_for_convergence():
    # a plate going down at 1 mm/s carries the cloth below the 2 mm/s speed test: the solver must not stop there
    slow = ClothParams.from_bending_length(C, support_speed=0.001)
    model, init = build_drape_model([slow], [0], spacing=COARSE)
    res = solve(model, init, max_steps=3000)
    assert not res.converged[0]
    assert res.support_release_s[0] == pytest.approx(float(res.sim_time[0]))  # held up to the last check
    assert float(res.speed[0]) < 2e-3  # the speed test alone would have passed


def test_support_speed_validated():
    with pytest.raises(InputError):
        ClothParams.from_bending_length(C, support_speed=-0.1).validate()
    with pytest.raises(InputError):
        ClothParams.from_bending_length(C, support_speed=float("nan")).validate()
