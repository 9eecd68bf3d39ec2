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
def solve_edges_split(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float),
                      edges: wp.array2d(dtype=wp.int32), rest: wp.array(dtype=float), alpha: wp.array(dtype=float),
                      lam_tension: wp.array(dtype=float), lam_compression: wp.array(dtype=float),
                      compression_softening: float, offset: int):
    """One XPBD iteration of the compression-soft distance constraints of one colour, each edge as two
    one-sided springs with their own multipliers: tension (compliance α̃, λ ≤ 0) and compression
    (α̃ · ``compression_softening``, λ ≥ 0), each clamped to its sign (Δλ = (−C − α̃λ)/(w_i + w_j + α̃),
    C = l − l₀). ``solve_edges`` keeps one λ and switches the compliance with the sign of C: an edge that
    crosses its rest length within a step's iterations then carries a tension λ into the 30 × softer
    compression branch, and α̃_c·λ_t lengthens it by up to 30 × the tension correction, a push that is no
    spring's force. Tried against the yoke oscillation in the fifth round: no change there (docs/tryon.md,
    "Settling, fifth round"), so it is an option (``settle(membrane_multipliers="split")``)."""
    e = wp.tid() + offset
    i = edges[e, 0]
    j = edges[e, 1]
    wi = inv_mass[i]
    wj = inv_mass[j]
    w = wi + wj
    if w == 0.0:
        return
    d = x[i] - x[j]
    length = wp.length(d)
    if length < 1.0e-12:
        return
    n = d / length
    c = length - rest[e]
    a = alpha[e]
    lt = lam_tension[e]
    new_t = wp.min(lt + (-c - a * lt) / (w + a), 0.0)
    dt_ = new_t - lt
    lam_tension[e] = new_t
    c = c + w * dt_  # the edge's length after the tension part
    ac = a * compression_softening
    lc = lam_compression[e]
    new_c = wp.max(lc + (-c - ac * lc) / (w + ac), 0.0)
    dc = new_c - lc
    lam_compression[e] = new_c
    x[i] = x[i] + wi * (dt_ + dc) * n
    x[j] = x[j] - wj * (dt_ + dc) * n


@wp.kernel
def self_contact(grid: wp.uint64, x: wp.array(dtype=wp.vec3), x_rest: wp.array(dtype=wp.vec3),
                 inv_mass: wp.array(dtype=float), thickness: float, relaxation: float,
                 dx: wp.array(dtype=wp.vec3)):
    """Particle–particle repulsion where folds touch: each pair closer than ``thickness`` is pushed apart
    to it, half each, times ``relaxation`` (Jacobi: every vertex gathers its own share, no atomics). Pairs
    that are that close in the rest state are neighbours, not a contact, and are skipped."""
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
    dx[i] = relaxation * acc


@wp.kernel
def apply_delta(x: wp.array(dtype=wp.vec3), dx: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x[i] = x[i] + dx[i]


@wp.func
def body_contact(mesh: wp.uint64, p: wp.vec3, p_prev: wp.vec3, offset: float, friction: float, max_dist: float):
    """A vertex at ``p`` (at ``p_prev`` a step ago) kept ``offset`` outside the body: signed distance from
    Warp's mesh query, projection along the surface normal, then Coulomb friction on this step's tangential
    motion (the body is at rest): sticks while it is below μ times the normal correction, else slides by the
    excess. Returns (the new position, the outward normal, the depth offset − signed distance, 1.0 if the
    query found the body within ``max_dist`` else 0.0); the position is ``p`` where the depth is not > 0."""
    q = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
    if not q.result:
        return p, wp.vec3(0.0, 0.0, 0.0), float(0.0), float(0.0)
    closest = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
    delta = p - closest
    dist = wp.length(delta)
    n = wp.mesh_eval_face_normal(mesh, q.face)
    if dist > 1.0e-9:
        n = delta / dist * q.sign  # outward normal at the closest point
    signed = dist * q.sign
    depth = offset - signed
    if depth <= 0.0:
        return p, n, depth, float(1.0)
    p = p + depth * n
    move = p - p_prev
    tangential = move - wp.dot(move, n) * n
    lt = wp.length(tangential)
    if lt <= friction * depth:
        p = p - tangential
    else:
        p = p - tangential * (friction * depth / lt)
    return p, n, depth, float(1.0)


@wp.kernel
def collide_body(mesh: wp.uint64, x: wp.array(dtype=wp.vec3), x_prev: wp.array(dtype=wp.vec3),
                 inv_mass: wp.array(dtype=float), offset: float, friction: float, max_dist: float):
    """Keep every free vertex ``offset`` outside the body (``body_contact``)."""
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    p, n, depth, found = body_contact(mesh, x[i], x_prev[i], offset, friction, max_dist)
    if found > 0.0 and depth > 0.0:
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


@wp.kernel
def tether_follow(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), band_vertex: wp.array(dtype=wp.int32),
                  offset: wp.array(dtype=wp.vec3), max_length: wp.array(dtype=float)):
    """``tether`` for a waistband that moves (the elastic one): each vertex's anchor is carried by the held
    vertex nearest it, anchor = x[band_vertex] + offset, so that a band that gives pulls no attachment
    against its old place."""
    i = wp.tid()
    if inv_mass[i] == 0.0:
        return
    a = x[band_vertex[i]] + offset[i]
    d = x[i] - a
    length = wp.length(d)
    if length > max_length[i]:
        x[i] = a + d * (max_length[i] / length)


@wp.kernel
def hold(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), vertex: wp.array(dtype=wp.int32),
         anchor: wp.array(dtype=wp.vec3), alpha: wp.array(dtype=float), lam: wp.array(dtype=wp.vec3)):
    """An elastic waistband (or shoulder seam): a zero-length XPBD spring from each held vertex to its place
    on the body, compliance α̃ = 1/(k dt²) (``alpha``): Δλ = (−C − α̃λ)/(w + α̃), C = x − anchor, per axis."""
    t = wp.tid()
    i = vertex[t]
    w = inv_mass[i]
    c = x[i] - anchor[t]
    dl = (-c - alpha[t] * lam[t]) / (w + alpha[t])
    lam[t] = lam[t] + dl
    x[i] = x[i] + w * dl


@wp.func
def clamped_shape(x0: wp.vec3, x1: wp.vec3, x2: wp.vec3, rest: wp.mat22, rest_inv: wp.mat22, limit: float,
                  compression_limit: float, tension_relaxation: float, compression_relaxation: float):
    """The edges (q₁, q₂) from corner 0 of the nearest shape of a triangle whose principal stretches σ₁ ≥ σ₂
    are clamped to [1 − ``compression_limit``, 1 + ``limit``], its rotation kept (``limit_triangles``); a
    violating stretch moves only ω of the way to its bound, σ* = σ + ω (clamp(σ) − σ), with ω the tension or
    the compression relaxation (1: onto the bound). Also returns 1.0 if the triangle violated its bounds (0.0
    if not, or if it is collapsed and has no usable frame: its neighbours' limits will reopen it)."""
    e1 = x1 - x0
    e2 = x2 - x0
    f0 = e1 * rest_inv[0, 0] + e2 * rest_inv[1, 0]
    f1 = e1 * rest_inv[0, 1] + e2 * rest_inv[1, 1]
    a = wp.dot(f0, f0)
    b = wp.dot(f0, f1)
    c = wp.dot(f1, f1)
    half = 0.5 * (a + c)
    disc = wp.sqrt(0.25 * (a - c) * (a - c) + b * b)
    l1 = half + disc
    l2 = wp.max(half - disc, 0.0)
    s1 = wp.sqrt(l1)
    s2 = wp.sqrt(l2)
    lo = 1.0 - compression_limit
    hi = 1.0 + limit
    zero = wp.vec3(0.0, 0.0, 0.0)
    if (s1 <= hi and s2 >= lo) or s2 < 1.0e-3:
        return zero, zero, 0.0
    # eigenvector of FᵀF for λ₁: (b, λ₁ − a) or (λ₁ − c, b), whichever is better conditioned
    va = wp.vec2(b, l1 - a)
    vb = wp.vec2(l1 - c, b)
    v1 = va
    if wp.dot(vb, vb) > wp.dot(va, va):
        v1 = vb
    n1 = wp.length(v1)
    if n1 < 1.0e-12:
        v1 = wp.vec2(1.0, 0.0)  # isotropic stretch: any frame
    else:
        v1 = v1 / n1
    v2 = wp.vec2(-v1[1], v1[0])
    t1 = wp.clamp(s1, lo, hi)
    t2 = wp.clamp(s2, lo, hi)
    w1 = tension_relaxation
    if t1 > s1:
        w1 = compression_relaxation
    w2 = compression_relaxation
    if t2 < s2:
        w2 = tension_relaxation
    r1 = t1 / s1  # ω = 1 exactly as before the relaxation existed (bit for bit: the fall is chaotic)
    if w1 != 1.0:
        r1 = (s1 + w1 * (t1 - s1)) / s1
    r2 = t2 / s2
    if w2 != 1.0:
        r2 = (s2 + w2 * (t2 - s2)) / s2
    s00 = r1 * v1[0] * v1[0] + r2 * v2[0] * v2[0]
    s01 = r1 * v1[0] * v1[1] + r2 * v2[0] * v2[1]
    s11 = r1 * v1[1] * v1[1] + r2 * v2[1] * v2[1]
    g0 = f0 * s00 + f1 * s01
    g1 = f0 * s01 + f1 * s11
    # Dm: columns are the rest edges u₁ − u₀, u₂ − u₀
    return g0 * rest[0, 0] + g1 * rest[1, 0], g0 * rest[0, 1] + g1 * rest[1, 1], 1.0


@wp.func
def corner_weights(wi: float, wj: float, wk: float):
    """The weights of a projected triangle's translation: the corners' masses, or only the pinned corners
    if there are any (they must not move)."""
    if wi == 0.0 or wj == 0.0 or wk == 0.0:
        oi = float(0.0)
        oj = float(0.0)
        ok = float(0.0)
        if wi == 0.0:
            oi = 1.0
        if wj == 0.0:
            oj = 1.0
        if wk == 0.0:
            ok = 1.0
        return wp.vec3(oi, oj, ok)
    return wp.vec3(1.0 / wi, 1.0 / wj, 1.0 / wk)


@wp.kernel
def limit_triangles(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float),
                    triangles: wp.array2d(dtype=wp.int32), rest: wp.array(dtype=wp.mat22),
                    rest_inv: wp.array(dtype=wp.mat22), limit: float, compression_limit: float, offset: int,
                    tension_relaxation: float, compression_relaxation: float):
    """Continuum strain limiting (Thomaszewski, Pabst and Straßer 2009; Wang, O'Brien and Ramamoorthi 2010)
    for one colour of triangles (no two share a vertex): the principal stretches σ₁ ≥ σ₂ of the triangle's
    deformation gradient F = [x₁−x₀, x₂−x₀]·Dm⁻¹ are clamped to [1 − ``compression_limit``, 1 + ``limit``]
    and the triangle is moved to the nearest placement of the clamped F* = F·V diag(σ*/σ) Vᵀ (its rotation
    kept; translated so that the mass-weighted centre stays, or a pinned corner stays put). Bounding
    compression, not only tension, is what makes an unresolved gather buckle out of the surface instead of
    shrinking in it. Edge limits do not bound a triangle's shear, this does (every edge's strain lies in
    [σ₂ − 1, σ₁ − 1]). A relaxation ω (tension, compression) moves a violating stretch only that fraction
    of the way to its bound, σ* = σ + ω (clamp(σ) − σ) (1: onto the bound)."""
    t = wp.tid() + offset
    i = triangles[t, 0]
    j = triangles[t, 1]
    k = triangles[t, 2]
    wi = inv_mass[i]
    wj = inv_mass[j]
    wk = inv_mass[k]
    if wi + wj + wk == 0.0:
        return
    xi = x[i]
    qj, qk, violated = clamped_shape(xi, x[j], x[k], rest[t], rest_inv[t], limit, compression_limit,
                                     tension_relaxation, compression_relaxation)
    if violated == 0.0:
        return
    o = corner_weights(wi, wj, wk)
    shift = (o[0] * xi + o[1] * (x[j] - qj) + o[2] * (x[k] - qk)) / (o[0] + o[1] + o[2])
    if wi > 0.0:
        x[i] = shift
    if wj > 0.0:
        x[j] = shift + qj
    if wk > 0.0:
        x[k] = shift + qk


@wp.kernel
def collide_body_normals(mesh: wp.uint64, x: wp.array(dtype=wp.vec3), x_prev: wp.array(dtype=wp.vec3),
                         inv_mass: wp.array(dtype=float), offset: float, friction: float, max_dist: float,
                         touch: float, normal: wp.array(dtype=wp.vec3)):
    """``collide_body``, and it records the body's outward normal at every free vertex within ``touch``
    of the contact offset (zero elsewhere): the vertices the contact-aware strain limiter must not push
    into the body (``limit_triangles_contact``)."""
    i = wp.tid()
    normal[i] = wp.vec3(0.0, 0.0, 0.0)
    if inv_mass[i] == 0.0:
        return
    p, n, depth, found = body_contact(mesh, x[i], x_prev[i], offset, friction, max_dist)
    if found == 0.0:
        return
    if depth > -touch:
        normal[i] = n
    if depth > 0.0:
        x[i] = p


@wp.func
def _normal_weight(o: float, n: wp.vec3, stiff: float):
    """A corner's 3 × 3 weight in the limiter's translation: its mass o, and ``stiff`` × o more along the
    body normal n at a contact (n = 0 elsewhere)."""
    return o * (wp.identity(n=3, dtype=float) + stiff * wp.outer(n, n))


@wp.kernel
def limit_triangles_contact(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float),
                            triangles: wp.array2d(dtype=wp.int32), rest: wp.array(dtype=wp.mat22),
                            rest_inv: wp.array(dtype=wp.mat22), limit: float, compression_limit: float,
                            offset: int, normal: wp.array(dtype=wp.vec3), normal_stiffness: float,
                            drop_inward: int):
    """``limit_triangles`` aware of the body contact: the clamped triangle's translation is the weighted
    least-squares fit in which a corner touching the body (``normal`` ≠ 0) weighs ``normal_stiffness`` ×
    its mass more along the body's normal (infinite mass along the normal, tangentially free), so that the
    projection moves contact corners along the surface instead of into the body, where the next contact
    projection would push them back out and undo it. ``drop_inward`` = 1 also removes what is left of a
    contact corner's inward normal move."""
    t = wp.tid() + offset
    i = triangles[t, 0]
    j = triangles[t, 1]
    k = triangles[t, 2]
    wi = inv_mass[i]
    wj = inv_mass[j]
    wk = inv_mass[k]
    if wi + wj + wk == 0.0:
        return
    xi = x[i]
    xj = x[j]
    xk = x[k]
    qj, qk, violated = clamped_shape(xi, xj, xk, rest[t], rest_inv[t], limit, compression_limit, 1.0, 1.0)
    if violated == 0.0:
        return
    ni = normal[i]
    nj = normal[j]
    nk = normal[k]
    if wi == 0.0 or wj == 0.0 or wk == 0.0:
        # a pinned corner stays put: the translation is fixed by it (as in limit_triangles)
        o = corner_weights(wi, wj, wk)
        shift = (o[0] * xi + o[1] * (xj - qj) + o[2] * (xk - qk)) / (o[0] + o[1] + o[2])
    else:
        mi = _normal_weight(1.0 / wi, ni, normal_stiffness)
        mj = _normal_weight(1.0 / wj, nj, normal_stiffness)
        mk = _normal_weight(1.0 / wk, nk, normal_stiffness)
        # relative to corner i: float32 keeps the small moves exact, not the metre-sized positions
        shift = xi + wp.inverse(mi + mj + mk) * (mj * (xj - qj - xi) + mk * (xk - qk - xi))
    pi = shift
    pj = shift + qj
    pk = shift + qk
    if drop_inward == 1:
        pi = pi - wp.min(wp.dot(pi - xi, ni), 0.0) * ni
        pj = pj - wp.min(wp.dot(pj - xj, nj), 0.0) * nj
        pk = pk - wp.min(wp.dot(pk - xk, nk), 0.0) * nk
    if wi > 0.0:
        x[i] = pi
    if wj > 0.0:
        x[j] = pj
    if wk > 0.0:
        x[k] = pk


@wp.kernel
def limit_triangles_jacobi(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float),
                           triangles: wp.array2d(dtype=wp.int32), rest: wp.array(dtype=wp.mat22),
                           rest_inv: wp.array(dtype=wp.mat22), limit: float, compression_limit: float,
                           dx: wp.array(dtype=wp.vec3), count: wp.array(dtype=float)):
    """``limit_triangles``' projection of every triangle at once (Jacobi): each violating triangle adds the
    moves that would put it on its bounds to its corners' ``dx`` and counts itself in ``count``;
    ``apply_average`` then moves each vertex by the mean of its triangles' moves. Where the bounds of
    neighbouring triangles conflict, the mean shares the residual among them instead of leaving it on
    the triangles of the colour solved first (Gauss–Seidel's last projection wins)."""
    t = wp.tid()
    i = triangles[t, 0]
    j = triangles[t, 1]
    k = triangles[t, 2]
    wi = inv_mass[i]
    wj = inv_mass[j]
    wk = inv_mass[k]
    if wi + wj + wk == 0.0:
        return
    xi = x[i]
    xj = x[j]
    xk = x[k]
    qj, qk, violated = clamped_shape(xi, xj, xk, rest[t], rest_inv[t], limit, compression_limit, 1.0, 1.0)
    if violated == 0.0:
        return
    o = corner_weights(wi, wj, wk)
    # the shift relative to corner i (float32: small moves stay exact next to metre-sized positions)
    shift = xi + (o[1] * (xj - qj - xi) + o[2] * (xk - qk - xi)) / (o[0] + o[1] + o[2])
    if wi > 0.0:
        wp.atomic_add(dx, i, shift - xi)
        wp.atomic_add(count, i, 1.0)
    if wj > 0.0:
        wp.atomic_add(dx, j, shift + qj - xj)
        wp.atomic_add(count, j, 1.0)
    if wk > 0.0:
        wp.atomic_add(dx, k, shift + qk - xk)
        wp.atomic_add(count, k, 1.0)


@wp.kernel
def apply_average(x: wp.array(dtype=wp.vec3), dx: wp.array(dtype=wp.vec3), count: wp.array(dtype=float),
                  relaxation: float):
    """x += ω · dx / count (the Jacobi limiter's mean move; ω > 1 over-relaxes), then clears dx, count."""
    i = wp.tid()
    if count[i] > 0.0:
        x[i] = x[i] + relaxation * dx[i] / count[i]
    dx[i] = wp.vec3(0.0, 0.0, 0.0)
    count[i] = 0.0


@wp.kernel
def chebyshev_reset(x: wp.array(dtype=wp.vec3), older: wp.array(dtype=wp.vec3), old: wp.array(dtype=wp.vec3),
                    state: wp.array(dtype=float)):
    """The start of a step's constraint iterations for ``chebyshev_blend``: both previous iterates are the
    step's first one, the iteration count 0 and ω = 1."""
    i = wp.tid()
    older[i] = x[i]
    old[i] = x[i]
    if i == 0:
        state[0] = 0.0
        state[1] = 1.0


@wp.kernel
def chebyshev_omega(state: wp.array(dtype=float), rho: float, start: float):
    """The next iteration's weight of the Chebyshev semi-iterative method (Wang 2015), one thread: ω = 1 for
    the first ``start`` − 1 iterations, then 2/(2 − ρ²), then 4/(4 − ρ² ω) (it tends to 2/(1 + √(1 − ρ²)));
    ``state`` is (iterations done, ω). On the device, so that the schedule also runs inside a captured
    graph and a ``capture_while`` loop."""
    k = state[0] + 1.0
    state[0] = k
    omega = float(1.0)
    if k == start:
        omega = 2.0 / (2.0 - rho * rho)
    elif k > start:
        omega = 4.0 / (4.0 - rho * rho * state[1])
    state[1] = omega


@wp.kernel
def chebyshev_blend(x: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), older: wp.array(dtype=wp.vec3),
                    old: wp.array(dtype=wp.vec3), state: wp.array(dtype=float)):
    """Chebyshev acceleration of one constraint iteration (Wang 2015): with x̂ the iteration's result from
    qₖ, q_{k+1} = ω (x̂ − q_{k−1}) + q_{k−1}; then (q_{k−1}, qₖ) ← (qₖ, q_{k+1}). Held vertices stay."""
    i = wp.tid()
    new = x[i]
    if inv_mass[i] > 0.0:
        q = older[i]
        new = state[1] * (new - q) + q
    older[i] = old[i]
    old[i] = new
    x[i] = new


@wp.kernel
def bound_violation(x: wp.array(dtype=wp.vec3), triangles: wp.array2d(dtype=wp.int32),
                    rest_inv: wp.array(dtype=wp.mat22), inv_mass: wp.array(dtype=float), limit: float,
                    compression_limit: float, tolerance: float, compression_tolerance: float,
                    flag: wp.array(dtype=wp.int32)):
    """Sets ``flag[0]`` to 1 if any triangle with a free corner has a principal stretch more than
    ``tolerance`` above 1 + ``limit`` or more than ``compression_tolerance`` below 1 − ``compression_limit``
    (the residual ``settle`` reports as ``bound_residual``, tested on the device for the residual-controlled
    iterations)."""
    t = wp.tid()
    i = triangles[t, 0]
    j = triangles[t, 1]
    k = triangles[t, 2]
    if inv_mass[i] + inv_mass[j] + inv_mass[k] == 0.0:
        return
    e1 = x[j] - x[i]
    e2 = x[k] - x[i]
    m = rest_inv[t]
    f0 = e1 * m[0, 0] + e2 * m[1, 0]
    f1 = e1 * m[0, 1] + e2 * m[1, 1]
    a = wp.dot(f0, f0)
    b = wp.dot(f0, f1)
    c = wp.dot(f1, f1)
    half = 0.5 * (a + c)
    disc = wp.sqrt(0.25 * (a - c) * (a - c) + b * b)
    s1 = wp.sqrt(half + disc)
    s2 = wp.sqrt(wp.max(half - disc, 0.0))
    if s2 < 1.0e-3:
        return  # collapsed: the limiter skips it too (its neighbours reopen it)
    if s1 > 1.0 + limit + tolerance or s2 < 1.0 - compression_limit - compression_tolerance:
        flag[0] = 1


@wp.kernel
def residual_gate(flag: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), total: wp.array(dtype=wp.int32),
                  cap: int, run: wp.array(dtype=wp.int32)):
    """One thread: ``run[0]`` = 1 (do one more constraint iteration) while the bounds are violated
    (``flag[0]``) and fewer than ``cap`` extra iterations were done this step (``count[0]``, cleared by the
    caller at each step); clears the flag and counts (``total[0]``: all extra iterations)."""
    more = 0
    if flag[0] != 0 and count[0] < cap:
        more = 1
        count[0] = count[0] + 1
        total[0] = total[0] + 1
    run[0] = more
    flag[0] = 0


@wp.kernel
def kinetic_energy(v: wp.array(dtype=wp.vec3), inv_mass: wp.array(dtype=float), state: wp.array(dtype=float)):
    """Adds twice the kinetic energy of the free vertices, Σ m|v|², into ``state[0]`` (``kinetic_peak``)."""
    i = wp.tid()
    if inv_mass[i] > 0.0:
        wp.atomic_add(state, 0, wp.dot(v[i], v[i]) / inv_mass[i])


@wp.kernel
def kinetic_peak(state: wp.array(dtype=float)):
    """One thread of kinetic damping (dynamic relaxation): ``state`` is (this step's 2·KE, the last step's,
    zero now?, zeroings so far). The energy fell since the last step, so it peaked: ask ``zero_velocities`` to
    stop every vertex (the last step's energy is then 0, so the next peak is a new one). Clears ``state[0]``."""
    now = state[0]
    if now < state[1]:
        state[2] = 1.0
        state[1] = 0.0
        state[3] = state[3] + 1.0
    else:
        state[2] = 0.0
        state[1] = now
    state[0] = 0.0


@wp.kernel
def zero_velocities(v: wp.array(dtype=wp.vec3), state: wp.array(dtype=float)):
    """Kinetic damping: every velocity 0 where ``kinetic_peak`` saw the energy peak (``state[2]``)."""
    i = wp.tid()
    if state[2] > 0.0:
        v[i] = wp.vec3(0.0, 0.0, 0.0)
