"""The angle bend form's element pass (kernels.angle_terms_kernel + the step kernels' gather, docs/simulator.md,
"The angle form's element pass"): its theta / sin(theta) polynomials against float64, its element forces (bending,
axial springs, cell shear) against a float64 transcription of the same energy, and its node list (the elements that
touch a moving node) against the pass over every node."""

import dataclasses

import numpy as np
import pytest
import warp as wp

from sim import kernels as K
from sim.builder import build_drape_model
from sim.params import ClothParams
from sim.solver import angle_element_nodes, load_kernels, solve
from sim.state import State
from tests.test_sim_physics_bend_energy import kernel_step_forces

wp.set_module_options({"enable_backward": False})


@wp.kernel
def ratio_kernel(cs: wp.array(dtype=wp.vec4), out: wp.array(dtype=wp.vec4)):
    # the kernel's own path: polynomial lanes for cos >= 0, atan2 for the others (as angle_terms_kernel does)
    i = wp.tid()
    c = cs[i]
    r = K.angle_ratios(wp.max(c, wp.vec4(0.0)))
    for k in range(4):
        if c[k] < 0.0:
            sn = wp.sqrt(wp.max(1.0 - c[k] * c[k], 0.0))
            r[k] = K.angle_ratio_wide(c[k], wp.vec3(1.0, 0.0, 0.0), wp.vec3(c[k], sn, 0.0), 1.0)
    out[i] = r


def kernel_ratios(cs: np.ndarray) -> np.ndarray:
    load_kernels("cpu")
    a = wp.array(cs.astype(np.float32), dtype=wp.vec4, device="cpu")
    out = wp.zeros_like(a)
    wp.launch(ratio_kernel, dim=len(cs), device="cpu", inputs=[a, out])
    return out.numpy().astype(np.float64)


def exact_ratio(cs32: np.ndarray) -> np.ndarray:
    th = np.arccos(cs32.astype(np.float64))
    return np.where(th > 1e-12, th / np.sin(np.maximum(th, 1e-300)), 1.0)


def test_theta_over_sin_theta_is_within_1e6_of_float64_up_to_pi_over_2():
    # both polynomials over their whole range: lanes all with y = 1 - cos <= 0.25 take the degree-4 one; a vec4 with
    # one lane beyond takes the degree-9 one for all four, so its other lanes test that one at small angles too
    rng = np.random.default_rng(0)
    small = rng.uniform(0.75, 1.0, size=(20000, 4))
    wide = rng.uniform(0.0, 1.0, size=(20000, 4))
    wide[:, 0] = rng.uniform(0.0, 0.75, size=20000)
    edges = np.array([[1.0, 0.75, 0.75 + 1e-7, 1.0 - 1e-7], [0.0, 1e-7, 0.5, 0.9999]])
    for cs in (small, wide, edges):
        cs32 = cs.astype(np.float32)
        err = np.abs(kernel_ratios(cs32) / exact_ratio(cs32) - 1.0).max()
        assert err < 1e-6, err  # measured 2.4e-7 (degree 9, Estrin), 1.1e-7 (degree 4)
    # beyond pi/2 (atan2) up to theta = 3 rad, where sin theta from cos loses only float32 round-off
    cs32 = np.cos(np.linspace(np.pi / 2 + 1e-3, 3.0, 4000)).reshape(-1, 4).astype(np.float32)
    assert np.abs(kernel_ratios(cs32) / exact_ratio(cs32) - 1.0).max() < 1e-5


def element_forces_kernel(pos: np.ndarray, p: ClothParams, h: float) -> np.ndarray:
    """Net force of the angle form's elements (bending, axial springs, cell shear; gravity, damping, pedestal off) on
    every node of a (ny, nx, 3) patch, all nodes in the sample, nothing held: one reference step at rest,
    f = m v_out / dt."""
    return kernel_step_forces(pos, p, h, (K.P_G, K.P_DAMP)).reshape(pos.shape)


def angle_pull64(e1: np.ndarray, e2: np.ndarray):
    """theta grad_e1 theta, theta grad_e2 theta of the angle between e1 and e2 (float64, atan2; rows of vectors)."""
    l1 = np.linalg.norm(e1, axis=-1, keepdims=True)
    l2 = np.linalg.norm(e2, axis=-1, keepdims=True)
    u1, u2 = e1 / l1, e2 / l2
    cs = np.sum(u1 * u2, -1, keepdims=True)
    sn = np.linalg.norm(np.cross(u1, u2), axis=-1, keepdims=True)
    ratio = np.arctan2(sn, cs) / sn
    return -ratio * (u2 - cs * u1) / l1, -ratio * (u1 - cs * u2) / l2


def element_forces64(pos: np.ndarray, p: ClothParams, h: float) -> np.ndarray:
    """The same forces from the energy's definition in float64: per line triplet c/2 theta^2, per cell
    c_t/4 (psi_x^2 + psi_y^2), axial springs k_s/2 (L - h)^2, cell shear k_c/2 h^2 gamma^2 with
    gamma = (|d1|^2 - |d2|^2) / (4 h^2)."""
    cx, cy, ct = p.stencil_weights()
    ks = p.stretch_stiffness
    kc = p.shear_stiffness * p.shear_ratio
    f = np.zeros_like(pos)
    for axis, c in ((1, cx), (0, cy)):  # triplets along x (axis 1 of [j, i]) and y
        a = np.moveaxis(pos, axis, 0)
        fa = np.moveaxis(f, axis, 0)
        q1, q2 = angle_pull64(a[1:-1] - a[:-2], a[2:] - a[1:-1])
        fa[:-2] += c * q1
        fa[1:-1] += c * (q2 - q1)
        fa[2:] -= c * q2
        e = a[1:] - a[:-1]
        length = np.linalg.norm(e, axis=-1, keepdims=True)
        s = ks * (length - h) / length * e  # pulls the tail towards the head when stretched
        fa[:-1] += s
        fa[1:] -= s
    c00, c10, c01, c11 = (slice(None, -1), slice(None, -1)), (slice(None, -1), slice(1, None)), \
        (slice(1, None), slice(None, -1)), (slice(1, None), slice(1, None))  # the corners of every cell
    x00, x10, x01, x11 = pos[c00], pos[c10], pos[c01], pos[c11]
    # psi_y between the y edges 00 -> 01 and 10 -> 11, psi_x between the x edges 00 -> 10 and 01 -> 11; per angle
    # energy (c_t/2) psi^2 / 2: force +w q on an edge's tail, -w q on its head
    w = 0.5 * ct
    for (t1, h1), (t2, h2) in (((c00, c01), (c10, c11)), ((c00, c10), (c01, c11))):
        q1, q2 = angle_pull64(pos[h1] - pos[t1], pos[h2] - pos[t2])
        f[t1] += w * q1
        f[h1] -= w * q1
        f[t2] += w * q2
        f[h2] -= w * q2
    d1, d2 = x11 - x00, x01 - x10
    s = 0.125 * kc / h**2 * (np.sum(d1 * d1, -1) - np.sum(d2 * d2, -1))[..., None]
    f[:-1, :-1] += s * d1
    f[1:, 1:] -= s * d1
    f[:-1, 1:] -= s * d2
    f[1:, :-1] += s * d2
    return f


def turning_angles(pos: np.ndarray) -> np.ndarray:
    ex, ey = np.diff(pos, axis=1), np.diff(pos, axis=0)

    def ang(a, b):
        return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)).ravel()

    return np.concatenate([ang(ex[:, :-1], ex[:, 1:]), ang(ey[:-1], ey[1:]), ang(ex[:-1], ex[1:]),
                           ang(ey[:, :-1], ey[:, 1:])])


@pytest.mark.parametrize("amplitude", [0.05, 0.3, 0.8])
def test_element_forces_match_the_float64_energy(amplitude):
    # a flat 7 x 6 patch with random displacements of amplitude x h: hinge angles up to 0.28 rad (every lane on the
    # degree-4 polynomial), 1.9 rad and 2.9 rad (the degree-9 one and atan2 beyond pi/2); anisotropic bending, cell
    # shear. Bending alone (the springs' forces are 100x larger here) and everything together.
    h = 0.006
    rng = np.random.default_rng(int(amplitude * 100))
    u = np.arange(7) * h
    pos = np.stack([*np.meshgrid(u, u[:6]), np.zeros((6, 7))], axis=-1)
    pos = pos + rng.normal(scale=amplitude * h, size=pos.shape)
    theta = turning_angles(pos)
    assert (theta.max() < 0.72) if amplitude < 0.1 else (theta.max() > np.pi / 2)
    full = ClothParams.from_bending_length(0.012, bend_form="angle", shear_model="cell", bias_factor=1.2,
                                           bending_ratio=1.5)
    bending = dataclasses.replace(full, stretch_stiffness=0.0, shear_stiffness=0.0)
    for p in (bending, full):
        got = element_forces_kernel(pos, p, h)
        want = element_forces64(pos, p, h)
        scale = np.abs(want).max()
        assert scale > 0
        # float32 positions and forces: the difference is round-off (measured 1e-7 to 2e-6 of the largest force),
        # not a missing or misplaced term, nor the chord form's sin theta (1.3 % at 0.28 rad)
        assert np.abs(got - want).max() < 1e-5 * scale, np.abs(got - want).max() / scale


def test_element_pass_over_its_node_list_gives_the_full_pass_step():
    # the solver runs the element pass only over angle_element_nodes (elements that touch a moving node): on a
    # draped 6 mm cloth (clamp on, held disc), the step from those terms equals the step from the pass over every
    # sample node, bit for bit, and the list leaves out the held disc's inside
    params = [ClothParams.from_bending_length(0.012, bend_form="angle", shear_model="cell")]
    model, init = build_drape_model(params, [0], spacing=0.006)
    r = solve(model, init, max_steps=400, check_every=200, speed_tol=0.0, kernel="fast")
    g = model.grid
    need = angle_element_nodes(model)
    moving = model.moving_nodes()
    assert (need & moving).sum() == moving.sum()
    assert need.sum() < 0.8 * g.active.sum()
    state = State.from_numpy(r.positions.reshape(-1, 3), "cpu")
    out = []
    for listed in (np.flatnonzero(g.active), np.flatnonzero(need[0])):
        terms = wp.zeros((K.ANGLE_TERMS, g.ncell), dtype=wp.vec3, device="cpu")
        nodes = wp.array(listed.astype(np.int32), dtype=wp.int32, device="cpu")
        wp.launch(K.angle_terms_kernel, dim=len(listed), device="cpu",
                  inputs=[nodes, state.x, model.mask_wp, model.prm_wp, model.clamp_wp, g.nx, g.ncell, terms])
        nxt = State.like(state)
        stats = wp.zeros((1, K.NSTAT), dtype=wp.float32, device="cpu")
        wp.launch(K.step_kernel, dim=g.ncell, device="cpu",
                  inputs=[state.x, state.v, nxt.x, nxt.v, model.mask_wp, model.prm_wp, model.clamp_wp, g.nx, g.ny,
                          g.ncell, float(g.icx), float(g.icy), 0, stats, terms])
        out.append(nxt.x.numpy()[moving[0]])
    assert np.abs(out[0] - r.positions[0][moving[0]]).max() > 0  # the step moved the nodes
    np.testing.assert_array_equal(out[0], out[1])
