"""Every Warp kernel of the try-on solver, in one module so that Warp compiles (and caches) one module per
device. The step they make up is described in ``sim.tryon.settle``."""

import warp as wp


@wp.kernel
def bending_forces(x: wp.array(dtype=wp.vec3), row_start: wp.array(dtype=wp.int32),
                   column: wp.array(dtype=wp.int32), weight: wp.array(dtype=float), rigidity: float,
                   f: wp.array(dtype=wp.vec3)):
    """f -= B Wᵀ(W x) for one row of the bending operator (the gradient of B/2 |W x|²)."""
    r = wp.tid()
    s = wp.vec3(0.0, 0.0, 0.0)
    for k in range(row_start[r], row_start[r + 1]):
        s += weight[k] * x[column[k]]
    for k in range(row_start[r], row_start[r + 1]):
        wp.atomic_sub(f, column[k], rigidity * weight[k] * s)


@wp.kernel
def predict(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.vec3),
            inv_mass: wp.array(dtype=float), gravity: wp.vec3, dt: float, damping: float,
            x_prev: wp.array(dtype=wp.vec3)):
    """Symplectic Euler with implicit mass-proportional damping (as sim.solver), then the constraints."""
    i = wp.tid()
    x_prev[i] = x[i]
    if inv_mass[i] == 0.0:
        v[i] = wp.vec3(0.0, 0.0, 0.0)
        return
    vi = (v[i] + dt * (f[i] * inv_mass[i] + gravity)) / (1.0 + damping * dt)
    v[i] = vi
    x[i] = x[i] + dt * vi


@wp.kernel
def solve_edges(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), edges: wp.array2d(dtype=wp.int32),
                rest: wp.array(dtype=float), alpha: wp.array(dtype=float), lam: wp.array(dtype=float),
                compression_softening: float, offset: int):
    """One XPBD iteration of the distance constraints of one colour (no two share a vertex):
    Δλ = (−C − α̃λ)/(w_i + w_j + α̃), α̃ = compliance/dt², stored in ``alpha``."""
    e = wp.tid() + offset
    i = edges[e, 0]
    j = edges[e, 1]
    wi = inv_mass[i]
    wj = inv_mass[j]
    d = x[i] - x[j]
    length = wp.length(d)
    # a fabric buckles rather than shortens: in compression the edge is softer by ``compression_softening``
    a = alpha[e]
    if length < rest[e]:
        a = a * compression_softening
    denom = wi + wj + a
    if length < 1.0e-12 or denom == 0.0:
        return
    dl = (rest[e] - length - a * lam[e]) / denom
    lam[e] = lam[e] + dl
    n = d / length
    x[i] = x[i] + wi * dl * n
    x[j] = x[j] - wj * dl * n


@wp.kernel
def self_contact(grid: wp.uint64, x: wp.array(dtype=wp.vec3), x_rest: wp.array(dtype=wp.vec3),
                 inv_mass: wp.array(dtype=float), thickness: float, dx: wp.array(dtype=wp.vec3)):
    """Particle–particle repulsion where folds touch: each pair closer than ``thickness`` is pushed apart
    to it, half each (Jacobi: every vertex gathers its own share, no atomics). Pairs that are that close in
    the rest state are neighbours, not a contact, and are skipped."""
    i = wp.tid()
    if inv_mass[i] == 0.0:
        dx[i] = wp.vec3(0.0, 0.0, 0.0)
        return
    p = x[i]
    acc = wp.vec3(0.0, 0.0, 0.0)
    query = wp.hash_grid_query(grid, p, thickness)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if j != i:
            d = p - x[j]
            dist = wp.length(d)
            if dist < thickness and dist > 1.0e-9 and wp.length(x_rest[i] - x_rest[j]) > 1.5 * thickness:
                acc += 0.5 * (thickness - dist) / dist * d
    dx[i] = acc


@wp.kernel
def apply_delta(x: wp.array(dtype=wp.vec3), dx: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x[i] = x[i] + dx[i]


@wp.kernel
def collide_body(mesh: wp.uint64, x: wp.array(dtype=wp.vec3), x_prev: wp.array(dtype=wp.vec3),
                 inv_mass: wp.array(dtype=float), offset: float, friction: float, max_dist: float):
    """Keep every vertex ``offset`` outside the body: signed distance from Warp's mesh query, projection
    along the surface normal, then Coulomb friction on this step's tangential motion (the body is at rest):
    sticks while it is below μ times the normal correction, else slides by the excess."""
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    p = x[i]
    q = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
    if not q.result:
        return
    closest = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
    delta = p - closest
    dist = wp.length(delta)
    n = wp.mesh_eval_face_normal(mesh, q.face)
    if dist > 1.0e-9:
        n = delta / dist * q.sign  # outward normal at the closest point
    signed = dist * q.sign
    depth = offset - signed
    if depth <= 0.0:
        return
    p = p + depth * n
    move = p - x_prev[i]
    tangential = move - wp.dot(move, n) * n
    lt = wp.length(tangential)
    if lt <= friction * depth:
        p = p - tangential
    else:
        p = p - tangential * (friction * depth / lt)
    x[i] = p


@wp.kernel
def update_velocity(x: wp.array(dtype=wp.vec3), x_prev: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                    inv_mass: wp.array(dtype=float), dt: float):
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    v[i] = (x[i] - x_prev[i]) / dt


@wp.kernel
def signed_distance(mesh: wp.uint64, x: wp.array(dtype=wp.vec3), max_dist: float, out: wp.array(dtype=float)):
    """Signed distance of each point to the body (negative inside), for the penetration metric."""
    i = wp.tid()
    q = wp.mesh_query_point_sign_normal(mesh, x[i], max_dist)
    if q.result:
        out[i] = wp.length(x[i] - wp.mesh_eval_position(mesh, q.face, q.u, q.v)) * q.sign
    else:
        out[i] = max_dist


@wp.kernel
def limit_edges(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), edges: wp.array2d(dtype=wp.int32),
                rest: wp.array(dtype=float), limit: float, compression_limit: float, offset: int):
    """Strain limiting (Provot 1995) for one colour: an edge longer than (1 + limit)·l₀ or shorter than
    (1 − limit)·l₀ is projected back to that bound — the steep end of a woven fabric's tensile curve."""
    e = wp.tid() + offset
    i = edges[e, 0]
    j = edges[e, 1]
    wi = inv_mass[i]
    wj = inv_mass[j]
    d = x[i] - x[j]
    length = wp.length(d)
    if length < 1.0e-12 or wi + wj == 0.0:
        return
    target = wp.clamp(length, (1.0 - compression_limit) * rest[e], (1.0 + limit) * rest[e])
    if target == length:
        return
    n = d / length
    c = (target - length) / (wi + wj)
    x[i] = x[i] + wi * c * n
    x[j] = x[j] - wj * c * n


@wp.kernel
def tether(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), anchor: wp.array(dtype=wp.vec3),
           max_length: wp.array(dtype=float)):
    """Long-range attachment (Kim, Chentanez and Müller 2012): a vertex may not be farther from its waist
    anchor than its distance along the flat pattern (times 1 + the strain limit). No unstretched shape
    violates it, and it removes the stretch that a hanging cloth accumulates over a chain of edges which
    a few Gauss–Seidel sweeps cannot take out."""
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    d = x[i] - anchor[i]
    length = wp.length(d)
    if length > max_length[i]:
        x[i] = anchor[i] + d * (max_length[i] / length)
