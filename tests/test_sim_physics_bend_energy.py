"""The bending stencils' energy on prescribed surfaces (sim.bend_energy) and its agreement with the step
kernel's forces, for the shipped chord form and the opt-in large-angle form (ClothParams.bend_form)."""

import numpy as np
import pytest

from sim import bend_energy as be
from sim import kernels as K
from sim.builder import neighbour_flags, param_row
from sim.params import ClothParams
from sim.solver import load_kernels


def kernel_step_forces(pos: np.ndarray, p: ClothParams, h: float, zero_columns) -> np.ndarray:
    """Net force on every node of a (ny, nx, 3) patch, all nodes in the sample, nothing held, from one step of
    kernels.step_kernel (after kernels.angle_terms_kernel, which the angle form reads) at rest velocity with the
    parameter-row columns ``zero_columns`` (kernels.P_*) and the pedestal off: f = m v_out / dt, shape (nx*ny, 3)."""
    import warp as wp

    ny, nx, _ = pos.shape
    active = np.ones(nx * ny, dtype=bool)
    flags = neighbour_flags(active, np.zeros_like(active), nx, ny)
    row = param_row(p, h, pedestal=False)
    for col in zero_columns:
        row[col] = 0.0
    row[K.P_DT] = 1.0e-3
    cw = np.ones((nx * ny, 4), dtype=np.float32)
    cw[:, 2] = 0.0  # nothing held
    load_kernels("cpu")
    x = wp.array(pos.reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device="cpu")
    v = wp.zeros(nx * ny, dtype=wp.vec3, device="cpu")
    x_out, v_out = wp.zeros_like(x), wp.zeros_like(v)
    stats = wp.zeros((1, K.NSTAT), dtype=wp.float32, device="cpu")
    mask = wp.array(flags, dtype=wp.int32, device="cpu")
    prm = wp.array(row[None].astype(np.float32), dtype=wp.float32, device="cpu")
    clamp = wp.array(cw, dtype=wp.vec4, device="cpu")
    terms = wp.zeros((K.ANGLE_TERMS, nx * ny), dtype=wp.vec3, device="cpu")
    nodes = wp.array(np.arange(nx * ny, dtype=np.int32), dtype=wp.int32, device="cpu")
    wp.launch(K.angle_terms_kernel, dim=nx * ny, device="cpu", inputs=[nodes, x, mask, prm, clamp, nx, nx * ny, terms])
    wp.launch(K.step_kernel, dim=nx * ny, device="cpu",
              inputs=[x, v, x_out, v_out, mask, prm, clamp, nx, ny, nx * ny, 0.0, 0.0, 0, stats, terms])
    return v_out.numpy().astype(np.float64) * row[K.P_MASS] / row[K.P_DT]


def kernel_bend_forces(pos: np.ndarray, p: ClothParams, h: float) -> np.ndarray:
    """Bending force alone (gravity, springs, damping and pedestal off)."""
    return kernel_step_forces(pos, p, h, (K.P_KS, K.P_KD, K.P_KC, K.P_G, K.P_DAMP))


def numeric_forces(pos: np.ndarray, h: float, cx: float, cy: float, ct: float, form: str) -> np.ndarray:
    """-grad of sim.bend_energy.total_energy by central differences."""
    f = np.zeros_like(pos)
    eps = 1e-7
    for idx in np.ndindex(pos.shape):
        a, b = pos.copy(), pos.copy()
        a[idx] += eps
        b[idx] -= eps
        f[idx] = -(be.total_energy(a, h, cx, cy, ct, form) - be.total_energy(b, h, cx, cy, ct, form)) / (2 * eps)
    return f


@pytest.mark.parametrize("form", be.FORMS)
def test_kernel_forces_are_the_gradient_of_the_numpy_energy(form):
    # a generic curved, twisted, slightly stretched 6 x 5 patch: every stencil role of every node occurs
    h = 0.006
    rng = np.random.default_rng(3)
    pos = be.cylinder_patch(6, h, 0.6 / h, 30.0)[:5] + rng.normal(scale=0.1 * h, size=(5, 6, 3))
    p = ClothParams.from_bending_length(0.012, bend_form=form, bias_factor=1.2, bending_ratio=1.5)
    cx, cy, ct = p.stencil_weights()
    got = kernel_bend_forces(pos, p, h).reshape(pos.shape)
    want = numeric_forces(pos, h, cx, cy, ct, form)
    scale = np.abs(want).max()
    assert scale > 0
    np.testing.assert_allclose(got, want, atol=2e-4 * scale)


@pytest.mark.parametrize("alpha", [0.0, 15.0, 30.0, 45.0])
def test_small_curvature_recovers_the_continuum_energy(alpha):
    # kappa h = 0.05: both forms within 1 % of B kappa^2 / 2 at every angle (isotropic stencils)
    for form in be.FORMS:
        ratio = be.cylinder_table(kappa_h=(0.05,), alphas=(alpha,), forms=(form,))[0][form]
        assert abs(ratio - 1.0) < 0.01, (form, alpha, ratio)


def test_chord_form_matches_its_closed_form_and_softens_at_large_angles():
    rows = be.cylinder_table(kappa_h=(0.2, 1.0), alphas=(0.0, 45.0), forms=("chord", "angle"))
    for r in rows:
        assert r["chord"] == pytest.approx(r["closed_form_chord"], rel=1e-9)
    at = {(r["kappa_h"], r["alpha_deg"]): r for r in rows}
    # the shipped stencil loses 15 % of the energy along the grid at kappa h = 1, the angle form none
    assert at[(1.0, 0.0)]["chord"] < 0.86
    assert at[(1.0, 0.0)]["angle"] == pytest.approx(1.0, abs=1e-6)
    assert at[(1.0, 45.0)]["angle"] > at[(1.0, 45.0)]["chord"]


def test_bad_bend_form_is_refused():
    from scanner_io.errors import InputError

    with pytest.raises(InputError, match="bend form"):
        ClothParams.from_bending_length(0.02, bend_form="tangent").validate()


@pytest.mark.parametrize("soa,wide", [(False, False), (True, False), (False, True)],
                         ids=["vec3", "structure-of-arrays", "vec4"])
def test_fast_kernel_runs_the_angle_form_as_the_reference_kernel(soa, wide):
    # the angle form's element pass (kernels.angle_terms_kernel) feeds both step kernels: same positions
    # after 300 steps in every state layout, for a chord cloth and two angle cloths in one batch (anisotropic,
    # cell shear, no clamp: every weight the pass reads)
    import dataclasses

    from sim.builder import build_drape_model
    from sim.solver import solve

    angle = ClothParams.from_bending_length(0.015, bend_form="angle", shear_model="cell")
    params = [ClothParams.from_bending_length(0.015, shear_model="cell"), angle,
              dataclasses.replace(angle, bending_ratio=2.0, bending_axis_deg=30.0, clamp=False)]
    model, init = build_drape_model(params, [0, 1, 2], spacing=0.01)
    ref = solve(model, init, max_steps=300, speed_tol=0.0, check_every=100, kernel="reference")
    fast = solve(model, init, max_steps=300, speed_tol=0.0, check_every=100, kernel="fast", soa=soa, wide=wide)
    active = model.grid.active
    assert np.abs(ref.positions - init.reshape(ref.positions.shape))[:, active].max() > 1e-3  # they moved
    assert np.abs(ref.positions[1] - ref.positions[0])[active].max() > 1e-5  # the angle form is not the chord's
    assert np.abs(fast.positions - ref.positions)[:, active].max() < 1e-6  # float32 round-off (m)


def test_angle_form_drape_converges_on_the_fast_kernel():
    # a cloth that converges early is frozen (and its nodes dropped) while the other runs on: the angle pass
    # must then skip it without disturbing the other; both kernels reach the same equilibrium in the same steps
    from sim.builder import build_drape_model
    from sim.solver import solve

    params = [ClothParams.from_bending_length(c, bend_form="angle") for c in (0.01, 0.035)]
    # seeds 3 and 1: 3800 and 2400 steps (with the seed field scaled at the sample edge, session 14; the seeds 0 and 1
    # used before now both converge at 2400, and nothing would be frozen while the other runs)
    model, init = build_drape_model(params, [3, 1], spacing=0.012)
    ref = solve(model, init, check_every=200, kernel="reference")
    fast = solve(model, init, check_every=200, kernel="fast")
    assert ref.converged.all() and ref.steps[0] != ref.steps[1]
    np.testing.assert_array_equal(fast.steps, ref.steps)
    assert np.abs(fast.positions - ref.positions)[:, model.grid.active].max() < 1e-6
