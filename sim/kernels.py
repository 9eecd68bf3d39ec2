"""Warp kernels of the drape simulator. All of them live in this one module so Warp compiles it once
(and caches the binary in its kernel cache across runs).

Layout: every cloth of a batch is the same rectangular nx × ny grid (index ``j*nx + i``); ``mask`` holds per
node the F_* flags: whether it belongs to the sample, is clamped, and which neighbours belong to the sample. Cloth ``b``'s nodes are
``[b*ncell, (b+1)*ncell)`` of the state arrays, and ``prm[b, :]`` holds its parameters (``P_*`` below). The
step kernel *gathers* each node's force from its grid neighbours (no atomics, so it is deterministic on CPU
and CUDA) and writes the next state into a second buffer.
"""

from __future__ import annotations

import os
from typing import Any

import warp as wp

# Nothing differentiates through these kernels: without the adjoint code the module compiles in about a third
# of the time (sm_90: the backward step kernels were 3.5x the forward ones' code).
wp.set_module_options({"enable_backward": False})

# Columns of the per-cloth parameter table (float32). Kept in sync with sim/model.py.
P_H = 0  # grid spacing (m)
P_MASS = 1  # particle mass (kg)
P_KS = 2  # stretch spring constant (N/m)
P_KD = 3  # shear (diagonal) spring constant (N/m)
P_BX = 4  # warp-line bending stencil weight c_x / h^2 (N/m)
P_BY = 5  # weft-line bending stencil weight c_y / h^2 (N/m)
P_BT = 6  # twist stencil weight c_t / h^2 (N/m)
P_DAMP = 7  # mass-proportional damping (1/s)
P_DT = 8  # time step (s)
P_MU = 9  # friction coefficient
P_RP = 10  # pedestal radius (m), 0 = no pedestal
P_RE = 11  # pedestal edge rounding radius (m)
P_CLAMP = 12  # clamp radius (m), 0 = no clamp; the kernel reads the held nodes from builder.clamp_arrays
P_SOFT = 13  # softening s*c/h^2 (1/m): stencil stiffness / (1 + P_SOFT*|d|)
P_G = 14  # gravity (m/s^2)
P_COS = 15  # grid rotation cos
P_SIN = 16  # grid rotation sin
P_OX = 17  # placement offset x (m)
P_OY = 18  # placement offset y (m)
P_FROZEN = 19  # 1 = converged or failed: hold the state
P_KC = 20  # cell-shear stiffness (N/m): the angle between each cell's midlines (shear_model "cell")
P_BANGLE = 21  # 1 = the bending stencils' large-angle "angle" form (ClothParams.bend_form), 0 = the shipped chord form
# The lowered support plate (ClothParams.support_speed; docs/simulator.md, "A lowered support plate"): a horizontal
# plane under the overhang (r > P_RP) at height P_SUPZ, going down at P_SUPV; 0 = no plate (the default drop)
P_SUPV = 22  # plate speed (m/s), 0 = no plate; the solver sets it to 0 once the plate is below anything it can touch
P_SUPZ = 23  # plate height (m) this step (support_advance_kernel lowers it each step; the solver re-syncs it)
NPARAM = 24

# Columns of the per-cloth statistics written on "record" steps.
S_RESID = 0  # max |net force| / (m g) over nodes (net force includes the contact reaction)
S_SPEED = 1  # max |v| (m/s)
S_BAD = 2  # 1 if a non-finite value appeared
S_STRAIN = 3  # max |L/L0 - 1| over springs
S_DISP = 4  # max displacement since the last check (m), from window_kernel
NSTAT = 5


# Neighbour bits of the per-node flags (builder.neighbour_flags): which grid neighbours belong to the
# sample, so a node reads one int instead of probing the mask 30 times.
F_ACTIVE = wp.constant(1)
F_FIXED = wp.constant(2)
F_XP = wp.constant(1 << 2)  # (i+1, j)
F_XM = wp.constant(1 << 3)  # (i-1, j)
F_YP = wp.constant(1 << 4)  # (i, j+1)
F_YM = wp.constant(1 << 5)  # (i, j-1)
F_PP = wp.constant(1 << 6)  # (i+1, j+1)
F_MP = wp.constant(1 << 7)  # (i-1, j+1)
F_PM = wp.constant(1 << 8)  # (i+1, j-1)
F_MM = wp.constant(1 << 9)  # (i-1, j-1)
F_X2P = wp.constant(1 << 10)  # (i+2, j)
F_X2M = wp.constant(1 << 11)  # (i-2, j)
F_Y2P = wp.constant(1 << 12)  # (i, j+2)
F_Y2M = wp.constant(1 << 13)  # (i, j-2)
F_CMM = wp.constant(1 << 14)  # cell with lower-left corner (i-1, j-1) has 4 sample corners
F_CPM = wp.constant(1 << 15)  # cell (i, j-1)
F_CMP = wp.constant(1 << 16)  # cell (i-1, j)
F_CPP = wp.constant(1 << 17)  # cell (i, j)


@wp.func
def spring_force(xi: wp.vec3, xj: wp.vec3, k: float, rest: float):
    d = xj - xi
    length = wp.length(d)
    if length < 1.0e-12:
        return wp.vec3(0.0)
    return d * (k * (length - rest) / length)


# Arc-length springs: measured, NOT adopted (docs/simulator.md, "Membrane locking"); compiled in only with
# SIM_ARC_SPRINGS=1 in the environment before import (a Warp constant: 0 compiles the shipped springs).
# A spring's rest *chord* becomes the chord of the curved surface's arc of rest length L0,
# L0 (1 - kappa_n^2 L0^2 / 24), kappa_n the normal curvature along the spring from the bending stencils, so
# that a smoothly folded isometric state has no spurious membrane strain at any fold direction. The force
# takes it as a fixed rest length (not the exact gradient). It halves the lattice's locking, costs 2.2x CPU
# per step, and moved the refinement error from c = 1.2 cm to c = 2 cm.
ARC_SPRINGS = wp.constant(int(os.environ.get("SIM_ARC_SPRINGS", "0")))


@wp.func
def delta_at(x: wp.array(dtype=wp.vec3), mask: wp.array(dtype=wp.int32), tid: int, c: int, stride: int,
             fm: int, fp: int):
    """Second difference of the line triplet centred on node tid (grid cell c) along ``stride``, and 1 if it
    exists (both neighbours in the sample), as vec4."""
    m = mask[c]
    if (m & fm) != 0 and (m & fp) != 0:
        d = x[tid - stride] - 2.0 * x[tid] + x[tid + stride]
        return wp.vec4(d[0], d[1], d[2], 1.0)
    return wp.vec4(0.0)


@wp.func
def mean3(a: wp.vec4, b: wp.vec4):
    n = a[3] + b[3]
    if n == 0.0:
        return wp.vec3(0.0)
    return wp.vec3(a[0] + b[0], a[1] + b[1], a[2] + b[2]) / n


@wp.func
def arc_rest_axial(x: wp.array(dtype=wp.vec3), mask: wp.array(dtype=wp.int32), tid: int, c: int, s: int,
                   stride: int, fm: int, fp: int, h: float):
    """Rest chord of the axial spring tid -> tid + s (s = +-stride): h (1 - kappa^2 h^2 / 24), kappa from the
    triplets centred on its two ends."""
    d = mean3(delta_at(x, mask, tid, c, stride, fm, fp), delta_at(x, mask, tid + s, c + s, stride, fm, fp))
    return h * wp.max(1.0 - wp.dot(d, d) / (24.0 * h * h), 0.5)


@wp.func
def arc_rest_diag(x: wp.array(dtype=wp.vec3), mask: wp.array(dtype=wp.int32), tid: int, c: int, sx: int,
                  sy: int, nx: int, cellbit: int, h: float):
    """Rest chord of the diagonal spring to node (i + sx, j + sy): sqrt(2) h (1 - kappa_d^2 2 h^2 / 24) with
    kappa_d h^2 = (D_xx + D_yy) / 2 + sx sy t (normal curvature along the diagonal from the x- and y-line
    triplets at its ends and the twist t of the cell it crosses)."""
    q = sx + sy * nx
    dxx = mean3(delta_at(x, mask, tid, c, 1, F_XM, F_XP), delta_at(x, mask, tid + q, c + q, 1, F_XM, F_XP))
    dyy = mean3(delta_at(x, mask, tid, c, nx, F_YM, F_YP), delta_at(x, mask, tid + q, c + q, nx, F_YM, F_YP))
    k = 0.5 * (dxx + dyy)
    if (mask[c] & cellbit) != 0:
        i00 = tid + wp.min(sx, 0) + wp.min(sy, 0) * nx
        t = x[i00] - x[i00 + 1] - x[i00 + nx] + x[i00 + nx + 1]
        k = k + float(sx * sy) * t
    return h * 1.41421356237 * wp.max(1.0 - wp.dot(k, k) / (12.0 * h * h), 0.5)


@wp.func
def shear_cell(x00: wp.vec3, x10: wp.vec3, x01: wp.vec3, x11: wp.vec3, a: float, b: float, k: float):
    """Force on one corner of a cell from its in-plane shear energy (shear_model "cell", docs/simulator.md,
    "Cell shear"): E = k/2 * h^2 gamma^2 with gamma = e1.e2 / h^2, e1 = (x10 + x11 - x00 - x01)/2 and
    e2 = (x01 + x11 - x00 - x10)/2 the cell's midline vectors. Since e1.e2 = (|d1|^2 - |d2|^2)/4 with the
    diagonals d1 = x11 - x00, d2 = x01 - x10, the force is k gamma/2 (a d1 + b d2) with (a, b) = (1, 0) on
    corner 00, (-1, 0) on 11, (0, -1) on 10, (0, 1) on 01; ``k`` here is k_c / h^2. One constraint per cell
    (the two diagonal springs are two): with the two axial springs per node that makes three per node, as
    many as the in-plane strain has components, so a fold in any direction can relax its O((kappa h)^2)
    chord changes by an in-plane strain of that order instead of locking."""
    d1 = x11 - x00
    d2 = x01 - x10
    s = 0.125 * k * (wp.dot(d1, d1) - wp.dot(d2, d2))
    return s * (a * d1 + b * d2)


@wp.func
def soft_weight(k: float, soft: float, d: wp.vec3):
    # secant stiffness of the nonlinear moment M = B*kappa/(1 + s*c*kappa); soft = 0 is the linear base model
    if soft == 0.0:
        return k
    return k / (1.0 + soft * wp.length(d))


@wp.func
def pedestal_sdf(p: wp.vec3, rp: float, re: float):
    """Signed distance to the pedestal (flat top at z=0, radius rp, top edge rounded with radius re, infinitely
    deep side wall) and its outward normal, returned as vec4(nx, ny, nz, distance)."""
    r = wp.sqrt(p[0] * p[0] + p[1] * p[1])
    qx = r - (rp - re)
    qz = p[2] + re
    ox = wp.max(qx, 0.0)
    oz = wp.max(qz, 0.0)
    outside = wp.sqrt(ox * ox + oz * oz)
    dist = outside + wp.min(wp.max(qx, qz), 0.0) - re
    nr = float(0.0)
    nz = float(1.0)
    if outside > 1.0e-12:
        nr = ox / outside
        nz = oz / outside
    elif qx > qz:
        nr = 1.0
        nz = 0.0
    ux = float(1.0)
    uy = float(0.0)
    if r > 1.0e-9:
        ux = p[0] / r
        uy = p[1] / r
    return wp.vec4(nr * ux, nr * uy, nz, dist)


@wp.func
def support_contact_v(xn: wp.vec3, vn: wp.vec3, zs: float, vs: float, rp: float, mu: float, dt: float):
    """The lowered support plate's contact (the pedestal's, against a plane at height ``zs`` moving down at ``vs``),
    for a node outside the pedestal radius ``rp`` that the step put below it: returns the velocity after the
    contact (the normal velocity relative to the plate made >= 0, Coulomb friction ``mu`` on the removed part);
    support_contact_x gives the position. Two functions (not one returning both) keep the kernels' code plain."""
    vz_rel = vn[2] + vs
    removed = wp.max(-vz_rel, 0.0)
    vt = wp.vec3(vn[0], vn[1], 0.0)
    vt_len = wp.length(vt)
    vt_new = wp.vec3(0.0)
    if vt_len > mu * removed:
        vt_new = vt * (1.0 - mu * removed / vt_len)
    return wp.vec3(vt_new[0], vt_new[1], wp.max(vz_rel, 0.0) - vs)


@wp.func
def support_contact_x(xn: wp.vec3, vn: wp.vec3, vn_new: wp.vec3, zs: float, dt: float):
    """Position after the plate's contact: projected onto the plane, and moved by the friction's change of the
    tangential velocity over the step (as the pedestal contact does)."""
    return wp.vec3(xn[0] + (vn_new[0] - vn[0]) * dt, xn[1] + (vn_new[1] - vn[1]) * dt, zs)


@wp.func
def below_support(xn: wp.vec3, zs: float, rp: float):
    """Whether the plate holds this node: outside the pedestal radius and below the plane."""
    return xn[2] < zs and xn[0] * xn[0] + xn[1] * xn[1] > rp * rp


@wp.kernel
def support_advance_kernel(prm: wp.array2d(dtype=wp.float32)):
    """Lower each running cloth's support plate by one step (one thread per cloth; launched only where a cloth
    has a plate, so the default drop runs no extra launch)."""
    b = wp.tid()
    if prm[b, P_SUPV] > 0.0 and prm[b, P_FROZEN] < 0.5:
        prm[b, P_SUPZ] = prm[b, P_SUPZ] - prm[b, P_SUPV] * prm[b, P_DT]


@wp.func
def line_bend(x: wp.array(dtype=wp.vec3), cw: wp.array(dtype=wp.vec4), axis: int, fl: int, tid: int, stride: int,
              fm: int, fp: int, f2m: int, f2p: int, xi: wp.vec3, k: float, soft: float):
    """Force on a node from the three second-difference triplets along one grid direction (neighbour
    ``tid -/+ stride``) that contain it. Energy per triplet k/2 |x_a - 2 x_b + x_c|^2 with k = c/h^2, times the
    weight ``cw[centre][axis]`` of the triplet's centre (1 except at clamped nodes on the clamp line,
    builder.clamp_arrays, and next to the free edge, builder.hem_weights; a clamped node has no force)."""
    f = wp.vec3(0.0)
    xm = xi
    xp = xi
    if (fl & fm) != 0:
        xm = x[tid - stride]
    if (fl & fp) != 0:
        xp = x[tid + stride]
    if (fl & fm) != 0 and (fl & fp) != 0:  # centre of a triplet: coefficient -2 (weight: the hem's, builder.hem_weights)
        d = xm - 2.0 * xi + xp
        f = f + 2.0 * cw[tid][axis] * soft_weight(k, soft, d) * d
    if (fl & f2m) != 0:  # end of the triplet (i-2, i-1, i): coefficient 1 (f2m implies fm)
        d = x[tid - 2 * stride] - 2.0 * xm + xi
        f = f - cw[tid - stride][axis] * soft_weight(k, soft, d) * d
    if (fl & f2p) != 0:
        d = xi - 2.0 * xp + x[tid + 2 * stride]
        f = f - cw[tid + stride][axis] * soft_weight(k, soft, d) * d
    return f


@wp.func
def twist_cell(x: wp.array(dtype=wp.vec3), cw: wp.array(dtype=wp.vec4), i00: int, nx: int, sign: float, k: float,
               soft: float):
    """Force on one corner of cell with lower-left node i00 from its mixed difference t = x00 - x10 - x01 + x11
    (energy k/2 |t|^2 times the cell's clamp weight ``cw[i00][3]``, 1 except across the clamp circle,
    builder.twist_weights); ``sign`` is +1 on the 00/11 diagonal, -1 on 10/01."""
    t = x[i00] - x[i00 + 1] - x[i00 + nx] + x[i00 + nx + 1]
    return -sign * cw[i00][3] * soft_weight(k, soft, t) * t


@wp.func
def angle_gather(f: wp.vec3, terms: wp.array2d(dtype=wp.vec3), m: int, tid: int, nx: int):
    """``f`` plus the angle-form cloth's element forces on node ``tid`` from angle_terms_kernel (layout there): its
    four axial springs (unless SIM_ARC_SPRINGS), the line triplets along x and y that contain it, and the twist and
    cell shear of the four cells it is a corner of. Fourteen vec3 loads, no atomics. Both step kernels call it."""
    if ARC_SPRINGS == 0:
        if (m & F_XP) != 0:
            f = f + terms[8, tid]
        if (m & F_XM) != 0:
            f = f - terms[8, tid - 1]
        if (m & F_YP) != 0:
            f = f + terms[9, tid]
        if (m & F_YM) != 0:
            f = f - terms[9, tid - nx]
    if (m & F_XM) != 0 and (m & F_XP) != 0:  # centre b of the x triplet (i-1, i, i+1): F_b = -(F_a + F_c)
        f = f - (terms[0, tid] + terms[1, tid])
    if (m & F_X2M) != 0:  # end c of the triplet (i-2, i-1, i)
        f = f + terms[1, tid - 1]
    if (m & F_X2P) != 0:  # end a of the triplet (i, i+1, i+2)
        f = f + terms[0, tid + 1]
    if (m & F_YM) != 0 and (m & F_YP) != 0:
        f = f - (terms[2, tid] + terms[3, tid])
    if (m & F_Y2M) != 0:
        f = f + terms[3, tid - nx]
    if (m & F_Y2P) != 0:
        f = f + terms[2, tid + nx]
    if (m & F_CMM) != 0:  # corner 11 of cell (i-1, j-1)
        f = f + terms[7, tid - nx - 1]
    if (m & F_CPM) != 0:  # corner 01 of cell (i, j-1)
        f = f + terms[6, tid - nx]
    if (m & F_CMP) != 0:  # corner 10 of cell (i-1, j)
        f = f + terms[5, tid - 1]
    if (m & F_CPP) != 0:  # corner 00 of cell (i, j)
        f = f + terms[4, tid]
    return f


@wp.kernel
def step_kernel(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                mask: wp.array(dtype=wp.int32), prm: wp.array2d(dtype=wp.float32), cw: wp.array(dtype=wp.vec4),
                nx: int, ny: int, ncell: int, icx: float, icy: float, record: int,
                stats: wp.array2d(dtype=wp.float32), terms: wp.array2d(dtype=wp.vec3)):
    """One time step of every node of every cloth (symplectic Euler, implicit mass damping, contact).
    ``cw[tid]`` = (x-line and y-line bending weight of the triplet centred on the node, 1 if clamped, twist
    weight of the cell whose lower-left corner is the node). ``terms``: angle_terms_kernel's output for ``x``
    where a cloth has bend_form "angle" (read only there: chord-only batches may pass a one-column array)."""
    tid = wp.tid()
    b = tid // ncell
    c = tid - b * ncell
    m = mask[c]
    if (m & 1) == 0:
        return
    xi = x[tid]
    vi = v[tid]
    if prm[b, P_FROZEN] > 0.5:
        x_out[tid] = xi
        v_out[tid] = wp.vec3(0.0)
        return
    h = prm[b, P_H]
    if (m & F_FIXED) != 0:  # clamped by the test rig (cantilever clamp)
        x_out[tid] = xi
        v_out[tid] = wp.vec3(0.0)
        return
    if cw[tid][2] > 0.5:  # held between the pedestal and the upper disc (builder.clamp_arrays)
        x_out[tid] = xi
        v_out[tid] = wp.vec3(0.0)
        return

    mass = prm[b, P_MASS]
    ks = prm[b, P_KS]
    kd = prm[b, P_KD]
    diag = h * 1.41421356237
    f = wp.vec3(0.0, 0.0, -mass * prm[b, P_G])
    # bend_form "angle" (opt-in): its bending, axial springs and cell shear come from angle_terms_kernel (angle_gather)
    angle = prm[b, P_BANGLE] > 0.5
    if ARC_SPRINGS != 0:
        if (m & F_XP) != 0:
            f = f + spring_force(xi, x[tid + 1], ks, arc_rest_axial(x, mask, tid, c, 1, 1, F_XM, F_XP, h))
        if (m & F_XM) != 0:
            f = f + spring_force(xi, x[tid - 1], ks, arc_rest_axial(x, mask, tid, c, -1, 1, F_XM, F_XP, h))
        if (m & F_YP) != 0:
            f = f + spring_force(xi, x[tid + nx], ks, arc_rest_axial(x, mask, tid, c, nx, nx, F_YM, F_YP, h))
        if (m & F_YM) != 0:
            f = f + spring_force(xi, x[tid - nx], ks, arc_rest_axial(x, mask, tid, c, -nx, nx, F_YM, F_YP, h))
        if (m & F_PP) != 0:
            f = f + spring_force(xi, x[tid + nx + 1], kd, arc_rest_diag(x, mask, tid, c, 1, 1, nx, F_CPP, h))
        if (m & F_MP) != 0:
            f = f + spring_force(xi, x[tid + nx - 1], kd, arc_rest_diag(x, mask, tid, c, -1, 1, nx, F_CMP, h))
        if (m & F_PM) != 0:
            f = f + spring_force(xi, x[tid - nx + 1], kd, arc_rest_diag(x, mask, tid, c, 1, -1, nx, F_CPM, h))
        if (m & F_MM) != 0:
            f = f + spring_force(xi, x[tid - nx - 1], kd, arc_rest_diag(x, mask, tid, c, -1, -1, nx, F_CMM, h))
    else:
        if not angle:
            if (m & F_XP) != 0:
                f = f + spring_force(xi, x[tid + 1], ks, h)
            if (m & F_XM) != 0:
                f = f + spring_force(xi, x[tid - 1], ks, h)
            if (m & F_YP) != 0:
                f = f + spring_force(xi, x[tid + nx], ks, h)
            if (m & F_YM) != 0:
                f = f + spring_force(xi, x[tid - nx], ks, h)
        if kd != 0.0:  # kd = 0: no diagonal springs (shear_model "cell"): skip their four roots
            if (m & F_PP) != 0:
                f = f + spring_force(xi, x[tid + nx + 1], kd, diag)
            if (m & F_MP) != 0:
                f = f + spring_force(xi, x[tid + nx - 1], kd, diag)
            if (m & F_PM) != 0:
                f = f + spring_force(xi, x[tid - nx + 1], kd, diag)
            if (m & F_MM) != 0:
                f = f + spring_force(xi, x[tid - nx - 1], kd, diag)
    soft = prm[b, P_SOFT]
    kt = prm[b, P_BT]
    if angle:
        f = angle_gather(f, terms, m, tid, nx)
    else:
        f = f + line_bend(x, cw, 0, m, tid, 1, F_XM, F_XP, F_X2M, F_X2P, xi, prm[b, P_BX], soft)
        f = f + line_bend(x, cw, 1, m, tid, nx, F_YM, F_YP, F_Y2M, F_Y2P, xi, prm[b, P_BY], soft)
        if (m & F_CMM) != 0:
            f = f + twist_cell(x, cw, tid - nx - 1, nx, 1.0, kt, soft)
        if (m & F_CPM) != 0:
            f = f + twist_cell(x, cw, tid - nx, nx, -1.0, kt, soft)
        if (m & F_CMP) != 0:
            f = f + twist_cell(x, cw, tid - 1, nx, -1.0, kt, soft)
        if (m & F_CPP) != 0:
            f = f + twist_cell(x, cw, tid, nx, 1.0, kt, soft)
    kc = prm[b, P_KC]
    if kc != 0.0 and not angle:  # cell shear (shear_model "cell"; the diagonal springs then have kd = 0)
        kc = kc / (h * h)
        if (m & F_CMM) != 0:  # the node is corner 11 of cell (i-1, j-1)
            f = f + shear_cell(x[tid - nx - 1], x[tid - nx], x[tid - 1], xi, -1.0, 0.0, kc)
        if (m & F_CPM) != 0:  # corner 01 of cell (i, j-1)
            f = f + shear_cell(x[tid - nx], x[tid - nx + 1], xi, x[tid + 1], 0.0, 1.0, kc)
        if (m & F_CMP) != 0:  # corner 10 of cell (i-1, j)
            f = f + shear_cell(x[tid - 1], xi, x[tid + nx - 1], x[tid + nx], 0.0, -1.0, kc)
        if (m & F_CPP) != 0:  # corner 00 of cell (i, j)
            f = f + shear_cell(xi, x[tid + 1], x[tid + nx], x[tid + nx + 1], 1.0, 0.0, kc)

    dt = prm[b, P_DT]
    damp = prm[b, P_DAMP]
    vn = (vi + f * (dt / mass)) / (1.0 + damp * dt)
    xn = xi + vn * dt

    # contact with the pedestal, inelastic with Coulomb friction (velocity level)
    rp = prm[b, P_RP]
    s = wp.vec4(0.0, 0.0, 1.0, 1.0)
    if rp > 0.0:  # rp = 0: no pedestal (cantilever test)
        s = pedestal_sdf(xn, rp, prm[b, P_RE])
    if s[3] < 0.0:
        n = wp.vec3(s[0], s[1], s[2])
        xn = xn - n * s[3]
        vnn = wp.dot(vn, n)
        vt = vn - n * vnn
        removed = wp.max(-vnn, 0.0)
        vt_len = wp.length(vt)
        vt_new = wp.vec3(0.0)
        if vt_len > prm[b, P_MU] * removed:
            vt_new = vt * (1.0 - prm[b, P_MU] * removed / vt_len)
        xn = xn + (vt_new - vt) * dt
        vn = vt_new + n * wp.max(vnn, 0.0)
    vs = prm[b, P_SUPV]
    if vs > 0.0:  # the lowered support plate (opt-in, ClothParams.support_speed)
        zs = prm[b, P_SUPZ]
        if below_support(xn, zs, rp):
            v_c = support_contact_v(xn, vn, zs, vs, rp, prm[b, P_MU], dt)
            xn = support_contact_x(xn, vn, v_c, zs, dt)
            vn = v_c

    x_out[tid] = xn
    v_out[tid] = vn
    if record != 0:
        strain = float(0.0)  # largest stretch-spring strain, only on record steps (it costs four roots)
        if (m & F_XP) != 0:
            strain = wp.max(strain, wp.abs(wp.length(x[tid + 1] - xi) / h - 1.0))
        if (m & F_XM) != 0:
            strain = wp.max(strain, wp.abs(wp.length(x[tid - 1] - xi) / h - 1.0))
        if (m & F_YP) != 0:
            strain = wp.max(strain, wp.abs(wp.length(x[tid + nx] - xi) / h - 1.0))
        if (m & F_YM) != 0:
            strain = wp.max(strain, wp.abs(wp.length(x[tid - nx] - xi) / h - 1.0))
        g = prm[b, P_G]
        resid = wp.length((vn - vi) / dt + vn * damp) / g
        speed = wp.length(vn)
        ok = wp.isfinite(xn) and wp.isfinite(vn)
        if not ok:
            stats[b, S_BAD] = 1.0
        else:
            wp.atomic_max(stats, b, S_RESID, resid)
            wp.atomic_max(stats, b, S_SPEED, speed)
            wp.atomic_max(stats, b, S_STRAIN, strain)


@wp.kernel
def window_kernel(x: wp.array(dtype=wp.vec3), x_snap: wp.array(dtype=wp.vec3), mask: wp.array(dtype=wp.int32),
                  ncell: int, stats: wp.array2d(dtype=wp.float32)):
    """Largest displacement of each cloth's nodes since the snapshot, then take a new snapshot. Averaging
    over a window of steps filters out the float32 round-off jitter that the instantaneous speed carries."""
    tid = wp.tid()
    c = tid % ncell
    if (mask[c] & 1) == 0:
        return
    xi = x[tid]
    wp.atomic_max(stats, tid // ncell, S_DISP, wp.length(xi - x_snap[tid]))
    x_snap[tid] = xi


# ---------------------------------------------------------------------------------------------------------
# Fast step (the default, sim.solver.solve(kernel="fast")): the same physics as step_kernel, operation for
# operation, with a memory layout and thread mapping chosen for the GPU:
# * on CUDA a structure-of-arrays state, x[k, node] (k = 0, 1, 2): a warp reading one component of 32
#   consecutive nodes touches one 128-byte line, where a vec3 array (Warp's vec3 has 4-byte alignment, so it
#   loads as three scalars) spreads each of the ~75 scalar neighbour loads over three to four lines; on the
#   CPU (one thread, where a node's three components in one line is what counts) the vec3 layout;
# * one thread per *moving* node from an index list (``nodes``: global node numbers b*ncell + c): no threads
#   for grid cells outside the circle or for nodes held by the clamp (the solver keeps both ping-pong buffers
#   equal there, so skipping them changes nothing), and the solver drops converged cloths from the list;
# * each per-cloth parameter is read once.
# Neighbour addressing stays on the grid (tid -/+ 1, tid -/+ nx), exactly as in step_kernel.
# If the physics of step_kernel changes, make the same change here (tests/test_sim_kernels_fast.py
# compares the two).
# ---------------------------------------------------------------------------------------------------------


@wp.func
def ld3(a: wp.array2d(dtype=wp.float32), i: int):
    return wp.vec3(a[0, i], a[1, i], a[2, i])


@wp.func
def ld3(a: wp.array(dtype=wp.vec3), i: int):  # noqa: F811 (a Warp overload: the vec3 layout)
    return a[i]


@wp.func
def ld3(a: wp.array(dtype=wp.vec4), i: int):  # noqa: F811 (the vec4 layout: one 16-byte load on CUDA)
    q = a[i]
    return wp.vec3(q[0], q[1], q[2])


@wp.func
def st3(a: wp.array2d(dtype=wp.float32), i: int, p: wp.vec3):
    a[0, i] = p[0]
    a[1, i] = p[1]
    a[2, i] = p[2]


@wp.func
def st3(a: wp.array(dtype=wp.vec3), i: int, p: wp.vec3):  # noqa: F811
    a[i] = p


@wp.func
def st3(a: wp.array(dtype=wp.vec4), i: int, p: wp.vec3):  # noqa: F811
    a[i] = wp.vec4(p[0], p[1], p[2], 0.0)


@wp.func
def clamp_at(cw: wp.array2d(dtype=wp.float32), k: int, i: int):
    return cw[k, i]


@wp.func
def clamp_at(cw: wp.array(dtype=wp.vec4), k: int, i: int):  # noqa: F811
    return cw[i][k]


# The large-angle form (bend_form "angle", docs/simulator.md, "Bending energy on an oblique cylinder") in two passes
# per step. angle_terms_kernel computes, once per element, each element's force on each of its nodes: per grid node
# the x- and y-line triplets centred on it, the cell whose lower-left corner it is (twist, and cell shear where
# shear_model is "cell") and its two axial springs to (i+1, j) and (i, j+1); the step kernels then gather, for each
# node, the forces of the elements it belongs to (angle_gather: fourteen vec3 loads, no atomics) and integrate.
# Recomputed by every node that reads them (the first form, inside step_kernel), each triplet's and cell's angle
# cost sixteen atan2 per node, 4.4-4.7x the chord form's CPU per step; stored as angle gradients and weights and
# combined in the gather (session 5), 2.5-3.2x. Per node ``tid`` (cloth b's grid), ``terms[k, tid]``:
#   k = 0, 1  force on end a (node i-1) and on end c (node i+1) of the x-line triplet centred on the node
#             (the centre's is -(F_a + F_c)); k = 2, 3: the same for the y-line triplet (nodes j-1, j+1);
#   k = 4..7  force on corner 00, 10, 01, 11 of the cell whose lower-left corner is the node (twist + cell shear);
#   k = 8, 9  force on the node from its axial spring to (i+1, j), (i, j+1) (the other end's is minus that); not
#             written with SIM_ARC_SPRINGS (the step kernels compute those springs themselves).
# Row-major in k (ANGLE_TERMS, B*ncell): consecutive threads write and read consecutive vec3 of a row (coalesced
# on CUDA; on the CPU each row is one stream). Entries of absent elements are left unwritten and never read.
ANGLE_TERMS = 10

# theta / sin(theta) = acos(1 - y) / sqrt(y (2 - y)) = sum_n 2^n n!^2 / (2n+1)! y^n, y = 1 - cos(theta) (singular
# only at y = 2, theta = pi), as two polynomials in y, each fitted by relative least squares at 400 Chebyshev nodes
# of its range with the constant fixed at 1 (the theta -> 0 limit): degree 4 for y <= 0.25 (theta <= 0.72 rad, where
# 99 % of a drape's hinge angles lie at c = 1.2 cm, 6 mm), degree 9 for y <= 1 (theta <= pi/2); atan2 beyond.
# Relative error in float32 (against float64 at the same cos theta): 1.0e-7 (Horner, degree 4) and 2.3e-7 (Estrin,
# degree 9; its four-deep tree instead of Horner's nine-deep chain: the pass is bound by latency on the CPU);
# atan2f's own error is about 1 ulp (6e-8). tests/test_sim_kernels_angle.py checks < 1e-6 in the kernel up to
# theta = pi/2 and the forces against float64 (benchmarks/bend_angle_identity.py: against the atan2 form).
AS1 = wp.constant(0.3333290219306946)
AS2 = wp.constant(0.13349710404872894)
AS3 = wp.constant(0.05522497743368149)
AS4 = wp.constant(0.033976711332798004)
AR1 = wp.constant(0.33333468437194824)
AR2 = wp.constant(0.13328048586845398)
AR3 = wp.constant(0.05785621702671051)
AR4 = wp.constant(0.020730262622237206)
AR5 = wp.constant(0.028525160625576973)
AR6 = wp.constant(-0.031066132709383965)
AR7 = wp.constant(0.04859692230820656)
AR8 = wp.constant(-0.031354427337646484)
AR9 = wp.constant(0.010893146507441998)
ANGLE_SMALL_Y = wp.constant(0.25)


@wp.func
def angle_ratios(cs: wp.vec4):
    """theta / sin(theta) of four angles (lanes) from their cosines, all >= 0 (theta <= pi/2): the degree-4
    polynomial when every lane has y = 1 - cs <= 0.25, else the degree-9 one for all four (one branch per node,
    predictable: most nodes of a drape have no hinge above 0.72 rad)."""
    y = wp.vec4(1.0) - cs
    if wp.max(y) <= ANGLE_SMALL_Y:
        return wp.vec4(1.0) + wp.cw_mul(y, wp.vec4(AS1) + wp.cw_mul(y, wp.vec4(AS2) + wp.cw_mul(
            y, wp.vec4(AS3) + AS4 * y)))
    y2 = wp.cw_mul(y, y)
    y4 = wp.cw_mul(y2, y2)
    return (((wp.vec4(1.0) + AR1 * y) + wp.cw_mul(y2, wp.vec4(AR2) + AR3 * y))
            + wp.cw_mul(y4, (wp.vec4(AR4) + AR5 * y) + wp.cw_mul(y2, wp.vec4(AR6) + AR7 * y))
            + wp.cw_mul(wp.cw_mul(y4, y4), wp.vec4(AR8) + AR9 * y))


@wp.func
def angle_ratio_wide(cs: float, e1: wp.vec3, e2: wp.vec3, inv: float):
    """theta / sin(theta) beyond pi/2 (cs < 0; a drape's hinges rarely go there) by atan2, with the theta -> pi guard
    of the atan2 form (1 where sin theta <= 1e-6); ``inv`` = 1 / (|e1| |e2|)."""
    sn = wp.length(wp.cross(e1, e2)) * inv
    if sn > 1.0e-6:
        return wp.atan2(sn, cs) / sn
    return 1.0


@wp.func
def inv_sq(a: float):
    """1 / a for a squared edge length a, 0 below (1e-12 m)^2 (the stencils of a collapsed or absent edge exert no
    force)."""
    return wp.where(a < 1.0e-24, 0.0, 1.0 / wp.max(a, 1.0e-24))


@wp.func
def lanes(a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3, k: int):
    """Component k of four vectors as the lanes of a vec4."""
    return wp.vec4(a[k], b[k], c[k], d[k])


@wp.func
def lane(vx: wp.vec4, vy: wp.vec4, vz: wp.vec4, i: int):
    """Lane i of three component vec4 as a vec3."""
    return wp.vec3(vx[i], vy[i], vz[i])


@wp.kernel
def angle_terms_kernel(nodes: wp.array(dtype=wp.int32), x: Any, mask: wp.array(dtype=wp.int32),
                       prm: wp.array2d(dtype=wp.float32), cw: Any, nx: int, ncell: int, terms: wp.array2d(dtype=wp.vec3)):
    """The angle-form cloth's element forces at positions ``x`` (layout above). Bending energy per line triplet
    (a, b, c) C/2 theta^2, C = c_line times the triplet's clamp/hem weight and the softening's secant, theta the
    turning angle between its chords; per cell C/4 (psi_x^2 + psi_y^2), C = c_t times the cell's clamp weight (and
    the secant), psi_y (psi_x) the angle between its opposite y (x) edges. Both equal the chord stencils to
    O(theta^4). The axial springs and the cell shear are step_kernel's (spring_force, shear_cell), evaluated once
    per spring and cell instead of once per end. Held nodes are included (their elements pull on moving
    neighbours); frozen cloths are skipped (the step kernels do not read them). One thread per listed node
    (``nodes``: global node numbers b*ncell + c; the solver lists the nodes whose elements contain a moving node,
    solver.angle_element_nodes, so the elements inside the held disc cost nothing); ``x`` and ``cw`` in any of the
    step kernels' layouts (ld3, clamp_at above).

    A node's four angles (x triplet, y triplet, the cell's psi_y and psi_x) are the four lanes of vec4 arithmetic,
    between the edges e1 (lanes: x_i - x_{i-1}, x_j - x_{j-1}, the cell's 00 -> 01, 00 -> 10) and e2 (x_{i+1} - x_i,
    x_{j+1} - x_j, 10 -> 11, 01 -> 11): for each, the forces c theta grad(theta) on the tail of e1 and the head of e2,
    F1 = c (theta / sin theta) / (|e1| |e2|) ((e1.e2 / |e1|^2) e1 - e2), F2 = c (...) (e1 - (e1.e2 / |e2|^2) e2)
    (finite as theta -> 0; in a triplet the middle node gets -(F1 + F2), in a cell the other ends of e1 and e2 get
    -F1 and -F2). Absent neighbours give zero edges (no force; those lanes are not stored)."""
    tid = nodes[wp.tid()]
    b = tid // ncell
    m = mask[tid - b * ncell]
    if (m & 1) == 0 or prm[b, P_FROZEN] > 0.5:
        return
    h = prm[b, P_H]
    hh = h * h
    soft = prm[b, P_SOFT]
    xi = ld3(x, tid)
    x10 = xi
    x01 = xi
    xm = xi
    ym = xi
    x11 = xi
    if (m & F_XP) != 0:
        x10 = ld3(x, tid + 1)
    if (m & F_YP) != 0:
        x01 = ld3(x, tid + nx)
    if (m & F_XM) != 0:
        xm = ld3(x, tid - 1)
    if (m & F_YM) != 0:
        ym = ld3(x, tid - nx)
    if (m & F_CPP) != 0:
        x11 = ld3(x, tid + nx + 1)
    ex = x10 - xi  # edge to (i+1, j): chord of the x triplet, bottom edge of the cell, an axial spring
    ey = x01 - xi  # edge to (i, j+1)
    emx = xi - xm
    emy = xi - ym
    e_r = x11 - x10  # the cell's right y edge 10 -> 11
    e_t = x11 - x01  # its top x edge 01 -> 11
    e1x = lanes(emx, emy, ey, ex, 0)
    e1y = lanes(emx, emy, ey, ex, 1)
    e1z = lanes(emx, emy, ey, ex, 2)
    e2x = lanes(ex, ey, e_r, e_t, 0)
    e2y = lanes(ex, ey, e_r, e_t, 1)
    e2z = lanes(ex, ey, e_r, e_t, 2)
    a1 = wp.cw_mul(e1x, e1x) + wp.cw_mul(e1y, e1y) + wp.cw_mul(e1z, e1z)
    a2 = wp.cw_mul(e2x, e2x) + wp.cw_mul(e2y, e2y) + wp.cw_mul(e2z, e2z)
    p = wp.cw_mul(e1x, e2x) + wp.cw_mul(e1y, e2y) + wp.cw_mul(e1z, e2z)
    r1 = wp.vec4(inv_sq(a1[0]), inv_sq(a1[1]), inv_sq(a1[2]), inv_sq(a1[3]))
    r2 = wp.vec4(inv_sq(a2[0]), inv_sq(a2[1]), inv_sq(a2[2]), inv_sq(a2[3]))
    il2 = wp.vec4(wp.sqrt(r2[0]), wp.sqrt(r2[1]), wp.sqrt(r2[2]), wp.sqrt(r2[3]))  # 1 / |e2|
    inv = wp.cw_mul(wp.vec4(wp.sqrt(r1[0]), wp.sqrt(r1[1]), wp.sqrt(r1[2]), wp.sqrt(r1[3])), il2)
    cs = wp.cw_mul(p, inv)
    ratio = angle_ratios(wp.max(cs, wp.vec4(0.0)))
    if wp.min(cs) < 0.0:
        for i in range(4):
            if cs[i] < 0.0:
                ratio[i] = angle_ratio_wide(cs[i], lane(e1x, e1y, e1z, i), lane(e2x, e2y, e2z, i), inv[i])
    wx = clamp_at(cw, 0, tid) * soft_weight(prm[b, P_BX], soft, ex - emx) * hh
    wy = clamp_at(cw, 1, tid) * soft_weight(prm[b, P_BY], soft, ey - emy) * hh
    wt = 0.5 * clamp_at(cw, 3, tid) * soft_weight(prm[b, P_BT], soft, e_r - ey) * hh
    k = wp.cw_mul(wp.cw_mul(wp.vec4(wx, wy, wt, wt), ratio), inv)
    pr1 = wp.cw_mul(p, r1)
    pr2 = wp.cw_mul(p, r2)
    f1x = wp.cw_mul(k, wp.cw_mul(pr1, e1x) - e2x)
    f1y = wp.cw_mul(k, wp.cw_mul(pr1, e1y) - e2y)
    f1z = wp.cw_mul(k, wp.cw_mul(pr1, e1z) - e2z)
    f2x = wp.cw_mul(k, e1x - wp.cw_mul(pr2, e2x))
    f2y = wp.cw_mul(k, e1y - wp.cw_mul(pr2, e2y))
    f2z = wp.cw_mul(k, e1z - wp.cw_mul(pr2, e2z))
    if ARC_SPRINGS == 0:
        ks = prm[b, P_KS]
        if (m & F_XP) != 0:  # spring_force(xi, x10, ks, h) with 1/|ex| from above
            terms[8, tid] = ex * (ks * (1.0 - h * il2[0]))
        if (m & F_YP) != 0:
            terms[9, tid] = ey * (ks * (1.0 - h * il2[1]))
    if (m & F_XM) != 0 and (m & F_XP) != 0:
        terms[0, tid] = lane(f1x, f1y, f1z, 0)
        terms[1, tid] = lane(f2x, f2y, f2z, 0)
    if (m & F_YM) != 0 and (m & F_YP) != 0:
        terms[2, tid] = lane(f1x, f1y, f1z, 1)
        terms[3, tid] = lane(f2x, f2y, f2z, 1)
    if (m & F_CPP) != 0:
        ya = lane(f1x, f1y, f1z, 2)  # psi_y: on 00 (tail of ey); 01 gets -ya
        yb = lane(f2x, f2y, f2z, 2)  # on 11 (head of e_r); 10 gets -yb
        xa = lane(f1x, f1y, f1z, 3)  # psi_x: on 00 (tail of ex); 10 gets -xa
        xb = lane(f2x, f2y, f2z, 3)  # on 11 (head of e_t); 01 gets -xb
        f00 = ya + xa
        f10 = -(yb + xa)
        f01 = -(ya + xb)
        f11 = yb + xb
        kc = prm[b, P_KC]
        if kc != 0.0:  # cell shear (shear_cell): k_c gamma / 2 (+-d1 on 00/11, -+d2 on 10/01)
            d1 = x11 - xi
            d2 = x01 - x10
            s = 0.125 * (kc / hh) * (wp.dot(d1, d1) - wp.dot(d2, d2))
            f00 = f00 + s * d1
            f11 = f11 - s * d1
            f10 = f10 - s * d2
            f01 = f01 + s * d2
        terms[4, tid] = f00
        terms[5, tid] = f10
        terms[6, tid] = f01
        terms[7, tid] = f11


@wp.func
def delta_at_fast(x: Any, mask: wp.array(dtype=wp.int32), tid: int, c: int, stride: int, fm: int, fp: int):
    """delta_at for either layout."""
    m = mask[c]
    if (m & fm) != 0 and (m & fp) != 0:
        d = ld3(x, tid - stride) - 2.0 * ld3(x, tid) + ld3(x, tid + stride)
        return wp.vec4(d[0], d[1], d[2], 1.0)
    return wp.vec4(0.0)


@wp.func
def arc_rest_axial_fast(x: Any, mask: wp.array(dtype=wp.int32), tid: int, c: int, s: int, stride: int, fm: int,
                        fp: int, h: float):
    """arc_rest_axial for either layout."""
    d = mean3(delta_at_fast(x, mask, tid, c, stride, fm, fp), delta_at_fast(x, mask, tid + s, c + s, stride, fm, fp))
    return h * wp.max(1.0 - wp.dot(d, d) / (24.0 * h * h), 0.5)


@wp.func
def arc_rest_diag_fast(x: Any, mask: wp.array(dtype=wp.int32), tid: int, c: int, sx: int, sy: int, nx: int,
                       cellbit: int, h: float):
    """arc_rest_diag for either layout."""
    q = sx + sy * nx
    dxx = mean3(delta_at_fast(x, mask, tid, c, 1, F_XM, F_XP), delta_at_fast(x, mask, tid + q, c + q, 1, F_XM, F_XP))
    dyy = mean3(delta_at_fast(x, mask, tid, c, nx, F_YM, F_YP),
                delta_at_fast(x, mask, tid + q, c + q, nx, F_YM, F_YP))
    k = 0.5 * (dxx + dyy)
    if (mask[c] & cellbit) != 0:
        i00 = tid + wp.min(sx, 0) + wp.min(sy, 0) * nx
        t = ld3(x, i00) - ld3(x, i00 + 1) - ld3(x, i00 + nx) + ld3(x, i00 + nx + 1)
        k = k + float(sx * sy) * t
    return h * 1.41421356237 * wp.max(1.0 - wp.dot(k, k) / (12.0 * h * h), 0.5)


@wp.func
def line_bend_fast(x: Any, cw: Any, axis: int, fl: int, tid: int, stride: int, fm: int, fp: int, f2m: int,
                   f2p: int, xi: wp.vec3, k: float, soft: float):
    """line_bend for either layout (x and cw both structure-of-arrays or both vec3)."""
    f = wp.vec3(0.0)
    xm = xi
    xp = xi
    if (fl & fm) != 0:
        xm = ld3(x, tid - stride)
    if (fl & fp) != 0:
        xp = ld3(x, tid + stride)
    if (fl & fm) != 0 and (fl & fp) != 0:
        d = xm - 2.0 * xi + xp
        f = f + 2.0 * clamp_at(cw, axis, tid) * soft_weight(k, soft, d) * d
    if (fl & f2m) != 0:
        d = ld3(x, tid - 2 * stride) - 2.0 * xm + xi
        f = f - clamp_at(cw, axis, tid - stride) * soft_weight(k, soft, d) * d
    if (fl & f2p) != 0:
        d = xi - 2.0 * xp + ld3(x, tid + 2 * stride)
        f = f - clamp_at(cw, axis, tid + stride) * soft_weight(k, soft, d) * d
    return f


@wp.func
def twist_cell_fast(x: Any, cw: Any, i00: int, nx: int, sign: float, k: float, soft: float):
    t = ld3(x, i00) - ld3(x, i00 + 1) - ld3(x, i00 + nx) + ld3(x, i00 + nx + 1)
    return -sign * clamp_at(cw, 3, i00) * soft_weight(k, soft, t) * t


@wp.kernel
def step_kernel_fast(nodes: wp.array(dtype=wp.int32), x: Any, v: Any, x_out: Any, v_out: Any,
                     mask: wp.array(dtype=wp.int32), prm: wp.array2d(dtype=wp.float32), cw: Any, nx: int,
                     ncell: int, record: int, stats: wp.array2d(dtype=wp.float32), terms: wp.array2d(dtype=wp.vec3)):
    """step_kernel for the nodes listed in ``nodes``; state and clamp data either (3, N) structure-of-arrays
    float32 (the GPU layout) or (N,) vec3 (the CPU layout: one cache line per neighbour). ``terms`` as in
    step_kernel."""
    tid = nodes[wp.tid()]
    b = tid // ncell
    c = tid - b * ncell
    m = mask[c]
    if (m & 1) == 0:
        return
    xi = ld3(x, tid)
    vi = ld3(v, tid)
    if prm[b, P_FROZEN] > 0.5 or (m & F_FIXED) != 0 or clamp_at(cw, 2, tid) > 0.5:  # frozen, rig clamp, held
        st3(x_out, tid, xi)
        st3(v_out, tid, wp.vec3(0.0))
        return
    h = prm[b, P_H]
    mass = prm[b, P_MASS]
    ks = prm[b, P_KS]
    kd = prm[b, P_KD]
    g = prm[b, P_G]
    diag = h * 1.41421356237
    f = wp.vec3(0.0, 0.0, -mass * g)
    angle = prm[b, P_BANGLE] > 0.5  # as in step_kernel
    if ARC_SPRINGS != 0:
        if (m & F_XP) != 0:
            f = f + spring_force(xi, ld3(x, tid + 1), ks, arc_rest_axial_fast(x, mask, tid, c, 1, 1, F_XM, F_XP, h))
        if (m & F_XM) != 0:
            f = f + spring_force(xi, ld3(x, tid - 1), ks, arc_rest_axial_fast(x, mask, tid, c, -1, 1, F_XM, F_XP, h))
        if (m & F_YP) != 0:
            f = f + spring_force(xi, ld3(x, tid + nx), ks,
                                 arc_rest_axial_fast(x, mask, tid, c, nx, nx, F_YM, F_YP, h))
        if (m & F_YM) != 0:
            f = f + spring_force(xi, ld3(x, tid - nx), ks,
                                 arc_rest_axial_fast(x, mask, tid, c, -nx, nx, F_YM, F_YP, h))
        if (m & F_PP) != 0:
            f = f + spring_force(xi, ld3(x, tid + nx + 1), kd, arc_rest_diag_fast(x, mask, tid, c, 1, 1, nx, F_CPP, h))
        if (m & F_MP) != 0:
            f = f + spring_force(xi, ld3(x, tid + nx - 1), kd,
                                 arc_rest_diag_fast(x, mask, tid, c, -1, 1, nx, F_CMP, h))
        if (m & F_PM) != 0:
            f = f + spring_force(xi, ld3(x, tid - nx + 1), kd,
                                 arc_rest_diag_fast(x, mask, tid, c, 1, -1, nx, F_CPM, h))
        if (m & F_MM) != 0:
            f = f + spring_force(xi, ld3(x, tid - nx - 1), kd,
                                 arc_rest_diag_fast(x, mask, tid, c, -1, -1, nx, F_CMM, h))
    else:
        if not angle:
            if (m & F_XP) != 0:
                f = f + spring_force(xi, ld3(x, tid + 1), ks, h)
            if (m & F_XM) != 0:
                f = f + spring_force(xi, ld3(x, tid - 1), ks, h)
            if (m & F_YP) != 0:
                f = f + spring_force(xi, ld3(x, tid + nx), ks, h)
            if (m & F_YM) != 0:
                f = f + spring_force(xi, ld3(x, tid - nx), ks, h)
        if kd != 0.0:
            if (m & F_PP) != 0:
                f = f + spring_force(xi, ld3(x, tid + nx + 1), kd, diag)
            if (m & F_MP) != 0:
                f = f + spring_force(xi, ld3(x, tid + nx - 1), kd, diag)
            if (m & F_PM) != 0:
                f = f + spring_force(xi, ld3(x, tid - nx + 1), kd, diag)
            if (m & F_MM) != 0:
                f = f + spring_force(xi, ld3(x, tid - nx - 1), kd, diag)
    if angle:
        f = angle_gather(f, terms, m, tid, nx)
    else:
        soft = prm[b, P_SOFT]
        f = f + line_bend_fast(x, cw, 0, m, tid, 1, F_XM, F_XP, F_X2M, F_X2P, xi, prm[b, P_BX], soft)
        f = f + line_bend_fast(x, cw, 1, m, tid, nx, F_YM, F_YP, F_Y2M, F_Y2P, xi, prm[b, P_BY], soft)
        kt = prm[b, P_BT]
        if (m & F_CMM) != 0:
            f = f + twist_cell_fast(x, cw, tid - nx - 1, nx, 1.0, kt, soft)
        if (m & F_CPM) != 0:
            f = f + twist_cell_fast(x, cw, tid - nx, nx, -1.0, kt, soft)
        if (m & F_CMP) != 0:
            f = f + twist_cell_fast(x, cw, tid - 1, nx, -1.0, kt, soft)
        if (m & F_CPP) != 0:
            f = f + twist_cell_fast(x, cw, tid, nx, 1.0, kt, soft)
    kc = prm[b, P_KC]
    if kc != 0.0 and not angle:
        kc = kc / (h * h)
        if (m & F_CMM) != 0:
            f = f + shear_cell(ld3(x, tid - nx - 1), ld3(x, tid - nx), ld3(x, tid - 1), xi, -1.0, 0.0, kc)
        if (m & F_CPM) != 0:
            f = f + shear_cell(ld3(x, tid - nx), ld3(x, tid - nx + 1), xi, ld3(x, tid + 1), 0.0, 1.0, kc)
        if (m & F_CMP) != 0:
            f = f + shear_cell(ld3(x, tid - 1), xi, ld3(x, tid + nx - 1), ld3(x, tid + nx), 0.0, -1.0, kc)
        if (m & F_CPP) != 0:
            f = f + shear_cell(xi, ld3(x, tid + 1), ld3(x, tid + nx), ld3(x, tid + nx + 1), 1.0, 0.0, kc)

    dt = prm[b, P_DT]
    damp = prm[b, P_DAMP]
    vn = (vi + f * (dt / mass)) / (1.0 + damp * dt)
    xn = xi + vn * dt

    rp = prm[b, P_RP]
    s = wp.vec4(0.0, 0.0, 1.0, 1.0)
    if rp > 0.0:
        s = pedestal_sdf(xn, rp, prm[b, P_RE])
    if s[3] < 0.0:  # contact: rarely taken (the overhang's nodes are off the pedestal)
        mu = prm[b, P_MU]
        n = wp.vec3(s[0], s[1], s[2])
        xn = xn - n * s[3]
        vnn = wp.dot(vn, n)
        vt = vn - n * vnn
        removed = wp.max(-vnn, 0.0)
        vt_len = wp.length(vt)
        vt_new = wp.vec3(0.0)
        if vt_len > mu * removed:
            vt_new = vt * (1.0 - mu * removed / vt_len)
        xn = xn + (vt_new - vt) * dt
        vn = vt_new + n * wp.max(vnn, 0.0)
    vs = prm[b, P_SUPV]
    if vs > 0.0:  # the lowered support plate, as in step_kernel
        zs = prm[b, P_SUPZ]
        if below_support(xn, zs, rp):
            v_c = support_contact_v(xn, vn, zs, vs, rp, prm[b, P_MU], dt)
            xn = support_contact_x(xn, vn, v_c, zs, dt)
            vn = v_c

    st3(x_out, tid, xn)
    st3(v_out, tid, vn)
    if record != 0:
        strain = float(0.0)
        if (m & F_XP) != 0:
            strain = wp.max(strain, wp.abs(wp.length(ld3(x, tid + 1) - xi) / h - 1.0))
        if (m & F_XM) != 0:
            strain = wp.max(strain, wp.abs(wp.length(ld3(x, tid - 1) - xi) / h - 1.0))
        if (m & F_YP) != 0:
            strain = wp.max(strain, wp.abs(wp.length(ld3(x, tid + nx) - xi) / h - 1.0))
        if (m & F_YM) != 0:
            strain = wp.max(strain, wp.abs(wp.length(ld3(x, tid - nx) - xi) / h - 1.0))
        resid = wp.length((vn - vi) / dt + vn * damp) / g
        speed = wp.length(vn)
        ok = wp.isfinite(xn) and wp.isfinite(vn)
        if not ok:
            stats[b, S_BAD] = 1.0
        else:
            wp.atomic_max(stats, b, S_RESID, resid)
            wp.atomic_max(stats, b, S_SPEED, speed)
            wp.atomic_max(stats, b, S_STRAIN, strain)


@wp.kernel
def window_kernel_fast(nodes: wp.array(dtype=wp.int32), x: Any, x_snap: Any, ncell: int,
                       stats: wp.array2d(dtype=wp.float32)):
    """window_kernel for the listed (moving) nodes, either layout."""
    tid = nodes[wp.tid()]
    xi = ld3(x, tid)
    wp.atomic_max(stats, tid // ncell, S_DISP, wp.length(xi - ld3(x_snap, tid)))
    st3(x_snap, tid, xi)


# the two layouts of the fast kernels, compiled with the module
for _t, _c in ((wp.array2d(dtype=wp.float32), wp.array2d(dtype=wp.float32)),
               (wp.array(dtype=wp.vec3), wp.array(dtype=wp.vec4)),
               (wp.array(dtype=wp.vec4), wp.array(dtype=wp.vec4))):
    wp.overload(step_kernel_fast, {"x": _t, "v": _t, "x_out": _t, "v_out": _t, "cw": _c})
    wp.overload(window_kernel_fast, {"x": _t, "x_snap": _t})
    wp.overload(angle_terms_kernel, {"x": _t, "cw": _c})
