"""The ninth round's constraint solves (docs/tryon.md, "Strain, ninth round"): residual-controlled iterations
(``settle(residual_tolerance=...)``) and Chebyshev acceleration (``chebyshev_rho``). The kernels do what they
claim, and on a small A-line, at equal steps, the residual-controlled solve leaves the tension within its
tolerance of the bound where the fixed 4 sweeps leave several times that."""

from __future__ import annotations

import numpy as np
import pytest

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.model import build_model, principal_stretches
from sim.tryon.settle import STRAIN_LIMIT, _corners, load_kernels, settle

TOLERANCE = 1e-3  # strain: the tension may end a step at most 0.1 % above its 1 % bound


@pytest.fixture(scope="module")
def a_line():
    """A 3 cm, 0.5 m soft A-line (828 vertices): long enough for the fixed sweeps to leave a tension residual
    (measured 1.43 % at 600 steps against the 1 % bound), small enough for ~1 s of CPU a settle."""
    body = make_body()
    garment = make_garment("a-line", body, length=0.5, spacing=0.03, seed=0)
    return body, garment, build_model(garment, ClothParams.from_bending_length(0.008))


@pytest.fixture(scope="module")
def fixed(a_line):
    """The fixed 4 sweeps, 600 steps."""
    body, garment, model = a_line
    return settle(model, garment, body, max_steps=600, speed_tol=0.0)


def tension_excess(model, positions) -> float:
    """How far (strain) the largest principal stretch of a triangle with a free corner is above 1 + limit."""
    free = (model.inv_mass[model.triangles] > 0).any(axis=1)
    sigma = principal_stretches(positions, model.triangles[free], _corners(model.tri_rest[free]))
    return float(sigma[:, 0].max() - 1.0 - STRAIN_LIMIT)


def test_residual_control_holds_the_tension_where_fixed_sweeps_do_not(a_line, fixed):
    body, garment, model = a_line
    steps = 600
    controlled = settle(model, garment, body, max_steps=steps, speed_tol=0.0, residual_tolerance=TOLERANCE,
                        residual_compression_tolerance=1.0, max_extra_iterations=16)
    assert fixed.steps == controlled.steps == steps
    assert tension_excess(model, fixed.positions) > 3 * TOLERANCE  # the premise: 4 sweeps leave a residual
    # every step ends with its tension within the tolerance (the loop stops only there, or at the cap)
    assert tension_excess(model, controlled.positions) <= TOLERANCE + 1e-5
    assert 0 < controlled.extra_iterations <= 16 * steps
    assert np.isfinite(controlled.positions).all()


def test_a_loose_tolerance_is_the_fixed_solve_bit_for_bit(a_line):
    """The check runs after every step's fixed iterations; with nothing beyond it no iteration is added."""
    body, garment, model = a_line
    fixed = settle(model, garment, body, max_steps=200, speed_tol=0.0)
    loose = settle(model, garment, body, max_steps=200, speed_tol=0.0, residual_tolerance=1.0)
    assert loose.extra_iterations == 0
    np.testing.assert_array_equal(fixed.positions, loose.positions)


def test_the_cap_bounds_the_extra_iterations(a_line, fixed):
    """From the fixed sweeps' state (tension 0.4 % above its bound) a zero tolerance is not met within one
    extra iteration: every step runs exactly the cap."""
    body, garment, model = a_line
    r = settle(model, garment, body, max_steps=50, speed_tol=0.0, initial_positions=fixed.positions,
               initial_velocities=fixed.velocities, residual_tolerance=0.0, max_extra_iterations=1)
    assert r.extra_iterations == 50


def test_chebyshev_weights_follow_the_semi_iterative_schedule():
    """ω = 1 before the start, 2/(2 − ρ²) at it, then 4/(4 − ρ²ω), which tends to 2/(1 + √(1 − ρ²))."""
    import warp as wp

    from sim.tryon import kernels as K

    load_kernels("cpu")
    rho, start = 0.9, 3
    state = wp.array([0.0, 1.0], dtype=float, device="cpu")
    omegas = []
    for _ in range(40):
        wp.launch(K.chebyshev_omega, dim=1, inputs=[state, rho, float(start)], device="cpu")
        omegas.append(float(state.numpy()[1]))
    assert omegas[:start - 1] == [1.0] * (start - 1)
    assert omegas[start - 1] == pytest.approx(2.0 / (2.0 - rho * rho), rel=1e-6)
    for before, after in zip(omegas[start - 1:], omegas[start:]):
        assert after == pytest.approx(4.0 / (4.0 - rho * rho * before), rel=1e-6)
    assert omegas[-1] == pytest.approx(2.0 / (1.0 + np.sqrt(1.0 - rho * rho)), rel=1e-5)


def test_chebyshev_blend_extrapolates_free_vertices_and_shifts_the_iterates():
    import warp as wp

    from sim.tryon import kernels as K

    load_kernels("cpu")
    vec = lambda a: wp.array(np.asarray(a, dtype=np.float32), dtype=wp.vec3, device="cpu")  # noqa: E731
    x = vec([[1.0, 2.0, 3.0], [5.0, 5.0, 5.0]])  # this iteration's result
    older = vec([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])  # q_{k-1}
    old = vec([[0.5, 1.0, 2.0], [5.0, 5.0, 5.0]])  # q_k
    inv_mass = wp.array([1.0, 0.0], dtype=float, device="cpu")  # the second vertex is held
    state = wp.array([4.0, 1.5], dtype=float, device="cpu")
    wp.launch(K.chebyshev_blend, dim=2, inputs=[x, inv_mass, older, old, state], device="cpu")
    expect = np.array([[1.5, 3.0, 4.0], [5.0, 5.0, 5.0]])  # 1.5 (x - q_{k-1}) + q_{k-1}; held: unchanged
    np.testing.assert_allclose(x.numpy(), expect)
    np.testing.assert_allclose(old.numpy(), expect)
    np.testing.assert_allclose(older.numpy(), [[0.5, 1.0, 2.0], [5.0, 5.0, 5.0]])


@pytest.mark.parametrize("options", [{"chebyshev_rho": 1.0}, {"chebyshev_rho": 0.9, "chebyshev_start": 0},
                                     {"residual_tolerance": -1.0}, {"residual_tolerance": 0.001,
                                                                    "max_extra_iterations": 0}])
def test_bad_solve_options_are_refused(a_line, options):
    body, garment, model = a_line
    with pytest.raises(ValueError):
        settle(model, garment, body, max_steps=1, **options)
