"""The tenth round's settling (docs/tryon.md, "Settling, tenth round"): the Chebyshev-accelerated solve over
the one-multiplier membrane flips the cloth from step to step (an edge that crosses its rest length inside a
step carries its tension multiplier into the 30 × softer compression branch), the split multipliers do not;
and the kinetic-damping kernels and option do what they claim."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.model import build_model
from sim.tryon.settle import load_kernels, settle

CHEBYSHEV = {"chebyshev_rho": 0.95, "iterations": 8, "symmetric_sweeps": True}


@pytest.fixture(scope="module")
def a_line():
    """The 3 cm, 0.5 m soft A-line of tests/test_tryon_solve.py (828 vertices)."""
    body = make_body()
    garment = make_garment("a-line", body, length=0.5, spacing=0.03, seed=0)
    return body, garment, build_model(garment, ClothParams.from_bending_length(0.008))


def short_period_share(a_line, options, steps=1000, record=60) -> float:
    """Settle ``steps`` steps, then record ``record`` more, one frame a step: the share of the step
    displacements' power at periods below 4 steps (a step-to-step flip ~0.8, a smooth fall ~0)."""
    body, garment, model = a_line
    r = settle(model, garment, body, max_steps=steps, speed_tol=0.0, **options)
    frames = [r.positions]
    settle(model, garment, body, max_steps=record, speed_tol=0.0, check_every=1, relax_passes=0,
           initial_positions=r.positions, initial_velocities=r.velocities,
           on_check=lambda s, p, v: frames.append(p), **options)
    power = (np.abs(np.fft.rfft(np.diff(np.array(frames), axis=0), axis=0)) ** 2).sum(axis=(1, 2))
    return float(power[len(power) // 2:].sum() / power.sum())


def test_split_multipliers_remove_the_chebyshev_solves_step_to_step_flip(a_line):
    """Measured on this mesh after 1000 steps: 0.76 with one multiplier, 0.003 with split ones."""
    one = short_period_share(a_line, {**CHEBYSHEV, "membrane_multipliers": "one"})
    split = short_period_share(a_line, {**CHEBYSHEV, "membrane_multipliers": "split"})
    assert one > 0.5  # the premise: the one-multiplier membrane flips under the accelerated solve
    assert split < 0.2


def test_kinetic_peak_zeroes_only_when_the_energy_fell():
    import warp as wp

    from sim.tryon import kernels as K

    load_kernels("cpu")
    v = wp.array(np.ones((3, 3), dtype=np.float32), dtype=wp.vec3, device="cpu")
    inv_mass = wp.array([1.0, 0.5, 0.0], dtype=float, device="cpu")  # the last vertex is held: no energy
    state = wp.zeros(4, dtype=float, device="cpu")
    seen = []
    for scale in (1.0, 2.0, 1.5, 0.5):  # the energy rises, rises, falls (a peak) and, after the stop, falls
        v.assign(np.full((3, 3), scale, dtype=np.float32))
        for kernel, inputs in ((K.kinetic_energy, [v, inv_mass, state]), (K.kinetic_peak, [state]),
                               (K.zero_velocities, [v, state])):
            wp.launch(kernel, dim=1 if kernel is K.kinetic_peak else 3, inputs=inputs, device="cpu")
        seen.append((float(state.numpy()[2]), float(np.abs(v.numpy()).max())))
    # 2·KE = Σ m|v|² = (1 + 2)·3·scale²: 9, 36, 20.25 (< 36: stop), then 2.25 against 0 after the stop (rising)
    assert seen == [(0.0, 1.0), (0.0, 2.0), (1.0, 0.0), (0.0, 0.5)]
    assert state.numpy()[3] == 1.0


def test_kinetic_damping_starts_below_its_speed_and_can_be_switched_off(a_line):
    body, garment, model = a_line
    plain = settle(model, garment, body, max_steps=300, speed_tol=0.0, kinetic_damping=False)
    assert plain.kinetic_step == -1 and plain.kinetic_zeroings == 0
    never = settle(model, garment, body, max_steps=300, speed_tol=0.0, kinetic_damping=True,
                   kinetic_damping_speed=0.0)  # no window is slower than 0: it never starts
    np.testing.assert_array_equal(plain.positions, never.positions)
    assert never.kinetic_step == -1
    damped = settle(model, garment, body, max_steps=300, speed_tol=0.0, kinetic_damping=True,
                    kinetic_damping_speed=float("inf"))
    assert damped.kinetic_step == 100  # the first check
    assert 0 < damped.kinetic_zeroings <= 200
    # stopped at its energy peaks, the falling cloth has moved less than the undamped one
    start = garment.positions
    assert np.linalg.norm(damped.positions - start, axis=1).max() < np.linalg.norm(plain.positions - start,
                                                                                       axis=1).max()


def test_the_default_settle_is_the_tenth_rounds_settling():
    """Since session 11 the default settle is TENTH_ROUND_SETTLING (split multipliers, self-contact every step,
    kinetic damping below 10 mm/s): docs/tryon.md says what it was measured to change."""
    import inspect

    from sim.tryon.settle import TENTH_ROUND_SETTLING

    defaults = inspect.signature(settle).parameters
    assert {k: defaults[k].default for k in TENTH_ROUND_SETTLING} == TENTH_ROUND_SETTLING
