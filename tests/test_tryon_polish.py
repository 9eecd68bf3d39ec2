"""The eleventh round's two-stage settle (docs/tryon.md, "Circular skirts, eleventh round"): ``settle(...,
polish=OPTIONS)`` is the settle with the call's options followed by a restart from its state with OPTIONS
(the call's device, budget, test and bounds carried over), reported as one result."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.model import build_model
from sim.tryon.settle import settle

POLISH = {"iterations": 8, "symmetric_sweeps": True, "chebyshev_rho": 0.95, "max_steps": 100}


@pytest.fixture(scope="module")
def skirt():
    """A small circular skirt (5 cm mesh, 0.3 m), soft fabric."""
    body = make_body()
    garment = make_garment("skirt", body, length=0.3, spacing=0.05, seed=0)
    return body, garment, build_model(garment, ClothParams.from_bending_length(0.008))


def test_polish_is_the_settle_then_a_restart_with_its_options(skirt):
    body, garment, model = skirt
    both = settle(model, garment, body, max_steps=200, speed_tol=0.0, polish=POLISH)
    first = settle(model, garment, body, max_steps=200, speed_tol=0.0)
    restart = dict(relax_passes=0, speed_tol=0.0, initial_positions=first.positions,
                   initial_velocities=first.velocities)
    second = settle(model, garment, body, **restart, **POLISH)
    assert both.polish_step == first.steps == 200 and both.steps == 300
    np.testing.assert_array_equal(both.positions, second.positions)
    assert [h[0] for h in both.history] == [h[0] for h in first.history] + [200 + h[0] for h in second.history]
    assert both.sim_time == pytest.approx(300 * model.dt)
    # the premise that makes the comparison able to fail: the polish's options change where the restart ends
    plain = settle(model, garment, body, **restart, max_steps=100)
    assert np.abs(plain.positions - both.positions).max() > 1e-5


def test_polish_off_is_one_stage_and_a_nested_polish_is_refused(skirt):
    body, garment, model = skirt
    assert settle(model, garment, body, max_steps=100, speed_tol=0.0).polish_step == -1
    with pytest.raises(ValueError):
        settle(model, garment, body, max_steps=100, polish={"polish": {}})


def test_the_second_stage_goes_on_counting_in_its_progress_lines(skirt, capsys):
    body, garment, model = skirt
    settle(model, garment, body, max_steps=200, speed_tol=0.0, progress=True, polish=POLISH)
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("tryon: ")]
    steps = [int(line.split()[1]) for line in lines]
    assert steps == sorted(steps) and steps[-1] > 200  # never backwards, past the first stage's 200
    assert "(second stage)" in lines[-1] and "(second stage)" not in lines[0]
