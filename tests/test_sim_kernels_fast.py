"""The fast step kernel (kernels.step_kernel_fast: threads for the moving nodes of unconverged cloths only,
structure-of-arrays state on CUDA, vec3 on the CPU, or vec4) against the reference kernel (kernels.step_kernel), on the CPU: same physics, so the
same positions and statistics within float32 round-off (on the CPU they come out bit-identical)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim.builder import build_drape_model, build_strip_model
from sim.params import ClothParams
from sim.solver import solve

ROUND_OFF = 1e-6  # m: float32 positions near 0.15 m have an ulp of ~1.5e-8 m


def _both(model, init, soa=None, wide=False, **kw):
    ref = solve(model, init, kernel="reference", **kw)
    fast = solve(model, init, kernel="fast", soa=soa, wide=wide, **kw)
    return ref, fast


@pytest.mark.parametrize("soa,wide", [(False, False), (True, False), (False, True)],
                         ids=["vec3", "structure-of-arrays", "vec4"])
def test_fast_kernel_matches_reference_over_fixed_steps(soa, wide):
    # every branch of the step: anisotropic and nonlinear bending, soft shear, off-centre placement, rotated
    # grid, no clamp (frictional contact only), the default clamp
    base = ClothParams.from_bending_length(0.02)
    params = [base,
              dataclasses.replace(ClothParams.from_bending_length(0.012), bending_ratio=2.5, bending_axis_deg=30.0,
                                  softening=0.5, shear_ratio=0.5),
              dataclasses.replace(ClothParams.from_bending_length(0.03), offset_x=0.01, offset_y=-0.005,
                                  grid_angle_deg=20.0),
              dataclasses.replace(base, clamp=False)]
    model, init = build_drape_model(params, [0, 1, 2, 3], spacing=0.01)
    ref, fast = _both(model, init, soa=soa, wide=wide, max_steps=300, speed_tol=0.0, check_every=100)
    active = model.grid.active
    moved = np.abs(ref.positions - init.reshape(ref.positions.shape))[:, active].max()
    assert moved > 1e-3  # the cloths really moved: the comparison is not between two initial states
    assert np.abs(fast.positions - ref.positions)[:, active].max() < ROUND_OFF
    np.testing.assert_allclose(fast.residual, ref.residual, rtol=1e-5)
    np.testing.assert_allclose(fast.strain, ref.strain, rtol=1e-5)
    np.testing.assert_allclose(fast.speed, ref.speed, rtol=1e-5)


def test_fast_kernel_same_equilibrium_with_converged_cloths_dropped():
    # two bending lengths converge at different checks: the fast solver drops the first from its node list
    params = [ClothParams.from_bending_length(c) for c in (0.01, 0.035)]
    model, init = build_drape_model(params, [0, 1], spacing=0.01)
    ref, fast = _both(model, init, soa=True, check_every=200)
    assert ref.converged.all() and fast.converged.all()
    assert ref.steps[0] != ref.steps[1]
    np.testing.assert_array_equal(fast.steps, ref.steps)
    assert np.abs(fast.positions - ref.positions)[:, model.grid.active].max() < ROUND_OFF


def test_fast_kernel_keeps_rig_clamped_nodes_of_a_cantilever():
    p = ClothParams.from_bending_length(0.03)
    model, init = build_strip_model([p], 0.08, 0.012, 0.004)
    ref, fast = _both(model, init, max_steps=400, speed_tol=0.0, check_every=200)
    active = model.grid.active
    fixed = (model.grid.mask & 2) != 0
    assert fixed.any()
    np.testing.assert_array_equal(fast.positions[0][fixed], init.reshape(-1, 3)[fixed].astype(np.float32))
    assert np.abs(fast.positions - ref.positions)[:, active].max() < ROUND_OFF


def test_unknown_kernel_is_a_clear_error():
    model, init = build_drape_model([ClothParams.from_bending_length(0.02)], [0], spacing=0.02)
    with pytest.raises(ValueError, match="kernel must be"):
        solve(model, init, max_steps=2, kernel="vec4")
