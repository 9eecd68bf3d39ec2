"""Settle a garment on the body: advance the model of ``sim.tryon.model`` to static equilibrium.

One step (dt from the model):
1. bending forces B·Wᵀ W x (linear, explicit) and gravity; symplectic Euler with implicit mass-proportional
   damping predicts positions (the same update as ``sim.solver``);
2. self-contact (every ``self_contact_every`` steps): vertices of different parts of the cloth closer than
   ``thickness`` are pushed apart (Warp hash grid); done before the constraints so that they repair the
   edges it moves;
3. body contact with friction on the predicted (inertial) motion: signed distance from Warp's BVH mesh
   query, projection to ``contact_offset`` outside the body, Coulomb friction (before the constraints, so
   that friction cannot revert their corrections);
4. ``iterations`` times: an XPBD sweep over the membrane's distance constraints, Gauss–Seidel across the
   edge colours (parallel inside a colour), long-range attachments to the waistband or shoulder seams
   (``kernels.tether``), a frictionless body-contact projection, then a strain-limiting sweep: every
   triangle's principal stretches are clamped to [1 − ``compression_limit``, 1 + ``strain_limit``]
   (``kernels.limit_triangles``, Gauss–Seidel over triangle colours; the steep end of a woven fabric's
   tensile curve, which XPBD alone reaches only with many more iterations, and, in compression, what makes
   an unresolved gather buckle). ``limits_last=False`` puts the limit before the attachments and the
   contact (the second round's order); ``strain_limiting="edges"`` limits edge lengths instead (the second
   round's limiter); ``extra_limit_passes`` adds limit-only sweeps at the end of the step. The contact
   offset (1 mm) keeps the limit's last moves from taking vertices into the body (measured: none inside);
5. velocities from the position change (position-based dynamics).

Before the first step a placement that is not isometric (the dress) is relaxed by ``relax_passes``
constraint passes without gravity, bending or velocity.

``bound_residual`` (the largest violation of the strain bounds at the end) measures how well the
iterations satisfied the constraints.

Convergence and instability use the drape solver's definitions (``sim.solver``): the window-averaged speed
(the largest vertex displacement over ``check_every`` steps divided by their duration) below ``speed_tol``
at two consecutive checks; non-finite positions, a speed above ``BLOWUP_SPEED`` or an edge strain above
``BLOWUP_STRAIN`` raise ``InstabilityError`` naming the cause.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from sim.solver import BLOWUP_SPEED, BLOWUP_STRAIN, InstabilityError, quiet_warp
from sim.tryon import kernels as K
from sim.tryon.body import Body
from sim.tryon.garment import Garment
from sim.tryon.model import TryonModel, principal_stretches

DEFAULT_MAX_STEPS = 12000
CONTACT_OFFSET = 1.0e-3  # m: cloth vertices are kept this far outside the body (half a fabric thickness)
STRAIN_LIMIT = 0.01  # edges are kept within ±1 % of their rest length (strain limiting)
COMPRESSION_LIMIT = 0.019  # and never shorter than 1.9 % below it (within the 2 % goal)
# (with triangle limiting, the default, both bound the principal stretches of every triangle)
COMPRESSION_SOFTENING = 30.0  # an edge in compression is 30 × more compliant than in tension (see docs)
THICKNESS = 4.0e-3  # m: self-contact distance between cloth vertices
# Optional settling phases (docs/tryon.md, "Settling, fourth round" and "fifth round"; off by default).
# Once the window speed is below REST_PHASE_SPEED the fall is over and the fold pattern creeps, which the
# fabric's mass-proportional damping (12/s) overdamps (a mode of frequency ω decays at
# c/2 − √(c²/4 − ω²) ≈ ω²/c): ``rest_damping`` lowers it (4/s was measured). Alone it exposes an
# oscillation of a few yoke vertices against the body (fed by the strain limiter, measured by energy
# bookkeeping), which ``bending_damping`` (Rayleigh, ∝ ω) removes: with both (4/s, 5 ms) the stiff 2 cm
# skirt settles in 7100 steps (fifth round). Below
# FINAL_PHASE_SPEED the final phase restores the fabric's damping and iterates the constraints
# ``final_iterations`` times per step; with a final phase, convergence is tested in it only.
REST_PHASE_SPEED = 0.1  # m/s
FINAL_PHASE_SPEED = 0.03  # m/s
KINETIC_DAMPING_SPEED = 0.01  # m/s: kinetic damping (tenth round) starts after the fall (40-600 mm/s), on the creep
# The tenth round's settle (docs/tryon.md, "Settling, tenth round"): the ninth round's
# SSOR-Chebyshev solve with its tension gate, over split membrane multipliers (the one-multiplier membrane flips
# from step to step under 8 symmetric sweeps), self-contact at every step (every second step drives a
# step-to-step flip in the circular skirt's folds) and kinetic damping below 10 mm/s (a clean 18 Hz oscillation
# of the stiff dress near the neckline). ``settle(model, garment, body, **TENTH_ROUND_SOLVE)``.
# The settling fixes alone (on the default 4 sweeps: every benchmark case settles, the drape is kept, the soft
# A-line under 2 %; the default of ``settle`` since session 11) and with the ninth round's solve (four of the six cases under 2 %,
# but the circular skirts' fabrics merge):
TENTH_ROUND_SETTLING = {"membrane_multipliers": "split", "self_contact_every": 1, "kinetic_damping": True,
                        "kinetic_damping_speed": KINETIC_DAMPING_SPEED}
TENTH_ROUND_SOLVE = {"chebyshev_rho": 0.95, "iterations": 8, "symmetric_sweeps": True, "residual_tolerance": 0.005,
                     "residual_compression_tolerance": 1.0, "max_extra_iterations": 4, **TENTH_ROUND_SETTLING}
# The eleventh round's two-stage settle (docs/tryon.md, "Circular skirts, eleventh round"): the default settle, then
# TENTH_ROUND_SOLVE from its state. On the 2 cm circular skirts it keeps the default's folds and the fabrics' hem
# difference (+25 %) where TENTH_ROUND_SOLVE from the flat placement flares the soft skirt (+2 %), and lowers the
# max strain (2.55 / 2.26 % against 4.10 / 3.94 %; the tests' 3 cm case: stiff/soft 1.042); neither is under 2 %.
# ``settle(..., **ELEVENTH_ROUND_TWO_STAGE)``.
ELEVENTH_ROUND_TWO_STAGE = {**TENTH_ROUND_SETTLING, "polish": TENTH_ROUND_SOLVE}

_LOADED: set = set()


@dataclasses.dataclass
class SettleResult:
    positions: np.ndarray  # (n, 3) float64
    steps: int
    converged: bool
    speed: float  # window-averaged speed at the last check, m/s
    seconds: float  # wall time of the stepping (compile excluded)
    cpu_seconds: float  # process CPU time of the stepping
    compile_seconds: float
    sim_time: float  # simulated seconds
    dt: float
    history: list  # (steps, window speed m/s, max |edge strain|) per check
    device: str
    # how far the final state is from satisfying the hard strain bounds: the largest amount (strain, not %)
    # by which an edge is longer than (1 + strain_limit)·l₀ or shorter than (1 − compression_limit)·l₀
    bound_residual: float = 0.0
    # the steps at which the rest phase (lowered damping) and the final phase (more iterations) began;
    # -1 if never
    rest_phase_step: int = -1
    final_phase_step: int = -1
    velocities: np.ndarray | None = None  # (n, 3) float64 at the end (a restart's ``initial_velocities``)
    bending_damping: float = 0.0  # the Rayleigh β (s) used, after the stability cap (0: none)
    extra_iterations: int = 0  # the residual-controlled iterations done in all (``residual_tolerance``)
    # kinetic damping (``kinetic_damping``): the step at which it began (-1: never) and how often it stopped
    # every vertex
    kinetic_step: int = -1
    kinetic_zeroings: int = 0
    # ``polish`` (eleventh round): the step at which the second stage began (-1: no second stage)
    polish_step: int = -1


def load_kernels(device: str) -> float:
    """Compile (or load from Warp's kernel cache) the try-on kernel module; seconds spent."""
    import warp as wp

    if device in _LOADED:
        return 0.0
    quiet_warp()
    t0 = time.perf_counter()
    wp.load_module(K, device=device)
    _LOADED.add(device)
    return time.perf_counter() - t0


def edge_strain(positions: np.ndarray, edges: np.ndarray, rest: np.ndarray) -> np.ndarray:
    return np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1) / rest - 1.0


def _corners(dm: np.ndarray) -> np.ndarray:
    """Rest corners (0, u₁ − u₀, u₂ − u₀) of triangles from their Dm (for ``principal_stretches``)."""
    return np.stack([np.zeros((len(dm), 2)), dm[:, :, 0], dm[:, :, 1]], axis=1)


def settle(model: TryonModel, garment: Garment, body: Body, device: str = "cpu", max_steps: int = DEFAULT_MAX_STEPS,
           iterations: int = 4, check_every: int = 100, speed_tol: float = 1e-3, self_contact: bool = True,
           self_contact_every: int = 1, strain_limit: float = STRAIN_LIMIT,
           compression_limit: float = COMPRESSION_LIMIT, compression_softening: float = COMPRESSION_SOFTENING, thickness: float = THICKNESS, contact_offset: float = CONTACT_OFFSET,
           progress: bool = False, use_graph: bool | None = None,
           strain_limiting: str = "triangles", limits_last: bool = True,
           relax_passes: int | None = None, extra_limit_passes: int = 0, on_check=None,
           rest_damping: float | None = None, rest_phase_speed: float = REST_PHASE_SPEED,
           final_iterations: int | None = None,
           final_phase_speed: float = FINAL_PHASE_SPEED, contact_relaxation: float = 1.0,
           limit_relaxation: float = 1.0, compression_relaxation: float | None = None,
           stabilization_passes: int = 0, symmetric_sweeps: bool = False, bending_damping: float = 0.0,
           waistband_stiffness: float | None = None, membrane_multipliers: str = "split",
           initial_positions: np.ndarray | None = None, initial_velocities: np.ndarray | None = None,
           on_stage=None, jacobi_relaxation: float = 1.0, jacobi_passes: int = 1,
           chebyshev_rho: float = 0.0, chebyshev_start: int = 2, chebyshev_plain_tail: int = 0,
           residual_tolerance: float | None = None,
           residual_compression_tolerance: float | None = None, max_extra_iterations: int = 16,
           kinetic_damping: bool = True, kinetic_damping_speed: float = KINETIC_DAMPING_SPEED,
           polish: dict | None = None, report_step_offset: int = 0) -> SettleResult:
    """``strain_limiting``: "triangles" (the default) bounds each triangle's principal stretches
    (``kernels.limit_triangles``), "edges" only each edge's length (``kernels.limit_edges``, the second
    round's limiter, which leaves shear unbounded: triangles reached 3.7 % tension and 4.8 % compression
    at 3 cm with every edge within 1.7 % / 3.2 %), or "jacobi" (sixth round, an option): the triangle bounds
    projected for all triangles at once and each vertex moved by ``jacobi_relaxation`` × the mean of its
    triangles' moves (``kernels.limit_triangles_jacobi``, ``apply_average``), ``jacobi_passes`` times per
    iteration; it spreads a conflict between neighbouring bounds instead of leaving it on the colours solved
    first (lower max strain on all four benchmark garments, but the circular skirts no longer settle within
    12000 steps and their p99 grows: docs/tryon.md, "Strain, sixth round").

    ``on_check(steps, positions, window_speed)`` is called at every convergence check (diagnostics).
    ``rest_damping`` (1/s) replaces the fabric's damping once the window speed is below
    ``rest_phase_speed``; ``final_iterations`` starts a final phase below ``final_phase_speed`` (the fabric's
    damping, that many constraint iterations per step; convergence is tested only in it). Both are off by
    default (docs/tryon.md, "Settling, fourth round").

    ``contact_relaxation`` scales the self-contact push (1: each pair is pushed to ``thickness`` at once);
    ``limit_relaxation`` the strain limiter's moves (1: each triangle is put on its bounds at once;
    ``compression_relaxation``, if given, for the compression bound alone). ``symmetric_sweeps``: every
    second iteration runs the edge and triangle colours in reverse order (symmetric Gauss–Seidel: no colour
    is always last).
    ``waistband_stiffness`` (N/m per metre of waistband): instead of pinning the waistband (the shoulder
    seams of the dress) on the body, hold each of its vertices by a zero-length spring of k = this × its share
    of the band's length (a sewn elastic band gripping the body); None pins it (the default).
    ``bending_damping`` β (s): stiffness-proportional (Rayleigh) damping of bending, the force −β·B·WᵀW·v
    (the bending force of the velocities): a mode of frequency ω is damped at the ratio βω/2, so local
    (high-frequency) bending oscillations are damped and rigid motion and slow creep are not; explicit, so β
    is capped at half its stability bound 2/(ω_max² dt).
    ``membrane_multipliers``: "one" (one XPBD multiplier per edge, the compliance switched with the sign
    of the strain) or "split" (a tension and a compression multiplier per edge, each one-sided;
    ``kernels.solve_edges_split``).
    ``stabilization_passes``: after the velocity update, that many strain-limit sweeps (then the body
    projection) move the positions without becoming velocity (post-stabilization: the strain-bound residual
    a step leaves is not turned into kinetic energy by the next step's projection).
    ``initial_positions`` and ``initial_velocities`` restart a settle from a saved state (the result's
    ``positions`` and ``velocities``; the self-contact's rest neighbourhoods stay the garment's
    placement). ``on_stage(name, positions)`` is called after every stage of every step (diagnostics:
    which stage moves which vertex, ``benchmarks/tryon_yoke.py``; slow, and no CUDA graph).

    Ninth round (docs/tryon.md, "Strain, ninth round"), both off by default: ``chebyshev_rho`` = ρ in (0, 1)
    accelerates each step's constraint iterations by the Chebyshev semi-iterative method (Wang 2015): from
    iteration ``chebyshev_start`` on, each iterate is q_{k+1} = ω_{k+1} (x̂ − q_{k−1}) + q_{k−1} with x̂ the
    plain iteration's result and ω from ρ (``kernels.chebyshev_omega``; with ``symmetric_sweeps``, once per
    forward-backward pair), except in the last ``chebyshev_plain_tail`` iterations, and after the last one a
    frictionless body projection (the extrapolation may cross the body). ``residual_tolerance`` (strain, e.g.
    0.001): after the ``iterations``, more iterations follow while some triangle's principal stretch is more
    than that outside its bounds (``residual_compression_tolerance``, if given, below the compression bound:
    a large one tests tension only), at most ``max_extra_iterations`` per step (tested on the device,
    ``kernels.bound_violation``, and looped by ``wp.capture_while``, so that it also runs inside a CUDA
    graph); the result's ``extra_iterations`` counts them.

    Tenth round (docs/tryon.md, "Settling, tenth round"); the default since session 11, with split
    ``membrane_multipliers`` and ``self_contact_every=1`` (TENTH_ROUND_SETTLING): ``kinetic_damping`` (dynamic
    relaxation, Cundall / Day): once the window speed is below ``kinetic_damping_speed``, every step sums the
    kinetic energy and, when it fell since the last step (it peaked), sets every velocity to 0. The static
    equilibria are those of the undamped step (at one, v = 0 anyway); what it removes is motion, here the
    stiff dress's 18 Hz neckline oscillation under the Chebyshev solve (not the step-to-step flips of the
    one-multiplier membrane or of self-contact every second step: those are in the step's position map, and
    stopping the cloth leaves them). It weakens the speed test (a cloth stopped every k steps moves ≈ 50·k·dt²·a
    per window under an unbalanced acceleration a), so its states are checked without it in the docs. The
    result's ``kinetic_step`` and ``kinetic_zeroings`` say when it began and how often it stopped the cloth.

    Eleventh round (docs/tryon.md, "Circular skirts, eleventh round"), off by default: ``polish`` (a dict of
    settle options, e.g. ``TENTH_ROUND_SOLVE``) settles in two stages: this call's options first, then, from
    its final positions and velocities, a second settle with ``polish``'s options over settle's defaults (the
    call's ``POLISH_SHARED`` arguments carried over, no relaxation passes; ``max_steps`` in ``polish`` bounds
    the second stage alone). The circular skirt's fall under ``TENTH_ROUND_SOLVE`` from the flat placement
    ends in a flared state with fewer folds; from the default settle's state the same solve keeps the folds
    and comes to rest there. The result's steps, times and history are both stages' together (``polish_step``:
    where the second began), its state and ``converged`` the second stage's. ``report_step_offset`` is added to
    the step count of the ``progress`` lines (the second stage goes on counting from the first's steps)."""
    if polish is not None:
        options = {k: v for k, v in locals().items() if k not in ("model", "garment", "body", "polish")}
        return _settle_then_polish(model, garment, body, polish, options)
    import warp as wp

    compile_s = load_kernels(device)
    p = model.params
    dt = model.dt
    n = garment.n_vertices
    vec = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=wp.vec3, device=device)  # noqa: E731
    flt = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=float, device=device)  # noqa: E731
    x = vec(garment.positions if initial_positions is None else initial_positions)
    x_rest = vec(garment.positions)
    x_prev = vec(garment.positions if initial_positions is None else initial_positions)
    v = wp.zeros(n, dtype=wp.vec3, device=device) if initial_velocities is None else vec(initial_velocities)
    f = wp.zeros(n, dtype=wp.vec3, device=device)
    dx = wp.zeros(n, dtype=wp.vec3, device=device)
    held = np.flatnonzero(garment.pinned)
    inv_mass_np = model.inv_mass.copy()
    max_tether = garment.tether * (1.0 + max(strain_limit, 0.0))
    if waistband_stiffness is not None:
        if not waistband_stiffness > 0:
            raise ValueError(f"waistband stiffness must be positive (N/m per metre), got {waistband_stiffness}")
        inv_mass_np[held] = 1.0 / model.mass[held]
        max_tether[held] = 1.0e9  # a held vertex is tied to the body by its spring, not by an attachment
        share = 0.5 * np.bincount(model.edges[garment.pinned[model.edges].all(axis=1)].ravel(),
                                  weights=np.repeat(model.rest_length[garment.pinned[model.edges].all(axis=1)], 2),
                                  minlength=n)[held]
        hold_alpha = flt(1.0 / (waistband_stiffness * np.maximum(share, 1e-6) * dt * dt))
        hold_lam = wp.zeros(len(held), dtype=wp.vec3, device=device)
        hold_anchor = wp.zeros(len(held), dtype=wp.vec3, device=device)  # set after the first projection
    inv_mass = flt(inv_mass_np)
    edges = wp.array(model.edges, dtype=wp.int32, device=device)
    rest = flt(model.rest_length)
    alpha = flt(1.0 / (model.edge_stiffness * dt * dt))
    lam = wp.zeros(len(model.edges), dtype=float, device=device)
    bend_start = wp.array(model.bend_start, dtype=wp.int32, device=device)
    bend_column = wp.array(model.bend_column, dtype=wp.int32, device=device)
    bend_weight = flt(model.bend_weight)
    body_mesh = wp.Mesh(points=vec(body.vertices),
                        indices=wp.array(body.faces.astype(np.int32).ravel(), dtype=wp.int32, device=device))
    # BVH query radius: the cost grows steeply with it (5 ms vs 23 µs per sweep of 700 vertices at 1 m vs
    # 2 cm), and contact needs only points near the surface; a vertex moves far less than 2 cm per step
    max_dist = 0.02
    grid = wp.HashGrid(64, 64, 64, device=device) if self_contact else None
    gravity = wp.vec3(0.0, 0.0, -float(p.gravity))
    n_rows = len(model.bend_start) - 1

    # Pre-packed launches (Warp's record_cmd): the CPU path is bound by per-launch overhead otherwise.
    def rec(kernel, dim, inputs):
        return wp.launch(kernel, dim=dim, inputs=inputs, device=device, record_cmd=True)

    forces = rec(K.bending_forces, n_rows, [x, bend_start, bend_column, bend_weight, float(p.bending_rigidity), f])
    # Rayleigh damping of bending: the bending force of the velocities, × β (capped for stability: the
    # explicit damping of the fastest bending mode, ω_max = 2/dt_bending_limit, needs β ω_max² dt < 2)
    beta = min(float(bending_damping), 0.5 * 2.0 / ((2.0 / model.dt_bending_limit) ** 2 * dt)) \
        if bending_damping > 0 and np.isfinite(model.dt_bending_limit) else 0.0
    bend_damp = rec(K.bending_forces, n_rows, [v, bend_start, bend_column, bend_weight,
                                               float(beta * p.bending_rigidity), f]) if beta > 0 else None
    pred = rec(K.predict, n, [x, v, f, inv_mass, gravity, float(dt), float(p.damping), x_prev])
    lam_c = wp.zeros(len(model.edges), dtype=float, device=device)
    if membrane_multipliers == "one":
        sweeps = [rec(K.solve_edges, int(model.colour_start[c + 1] - model.colour_start[c]),
                      [x, inv_mass, edges, rest, alpha, lam, float(compression_softening), int(model.colour_start[c])])
                  for c in range(model.n_colours)]
    elif membrane_multipliers == "split":
        sweeps = [rec(K.solve_edges_split, int(model.colour_start[c + 1] - model.colour_start[c]),
                      [x, inv_mass, edges, rest, alpha, lam, lam_c, float(compression_softening),
                       int(model.colour_start[c])])
                  for c in range(model.n_colours)]
    else:
        raise ValueError(f"membrane_multipliers must be 'one' or 'split', got {membrane_multipliers!r}")
    if strain_limiting not in ("triangles", "edges", "jacobi"):
        raise ValueError(f"strain_limiting must be 'triangles', 'edges' or 'jacobi', got {strain_limiting!r}")
    if strain_limit <= 0:
        limits = []
    elif strain_limiting == "jacobi":
        if not (int(jacobi_passes) >= 1 and 0.0 < jacobi_relaxation < 2.0):
            raise ValueError(f"the Jacobi limiter needs jacobi_passes >= 1 and 0 < jacobi_relaxation < 2, got "
                             f"{jacobi_passes} and {jacobi_relaxation}")
        tris = wp.array(model.triangles, dtype=wp.int32, device=device)
        tri_rest = wp.array(model.tri_rest.astype(np.float32), dtype=wp.mat22, device=device)
        tri_rest_inv = wp.array(model.tri_rest_inv.astype(np.float32), dtype=wp.mat22, device=device)
        jdx = wp.zeros(n, dtype=wp.vec3, device=device)
        jcount = wp.zeros(n, dtype=float, device=device)
        limits = [rec(K.limit_triangles_jacobi, len(model.triangles),
                      [x, inv_mass, tris, tri_rest, tri_rest_inv, float(strain_limit), float(compression_limit),
                       jdx, jcount]),
                  rec(K.apply_average, n, [x, jdx, jcount, float(jacobi_relaxation)])] * int(jacobi_passes)
    elif strain_limiting == "edges":
        limits = [rec(K.limit_edges, int(model.colour_start[c + 1] - model.colour_start[c]),
                      [x, inv_mass, edges, rest, float(strain_limit), float(compression_limit),
                       int(model.colour_start[c])])
                  for c in range(model.n_colours)]
    else:
        tris = wp.array(model.triangles, dtype=wp.int32, device=device)
        tri_rest = wp.array(model.tri_rest.astype(np.float32), dtype=wp.mat22, device=device)
        tri_rest_inv = wp.array(model.tri_rest_inv.astype(np.float32), dtype=wp.mat22, device=device)
        starts = model.tri_colour_start
        limits = [rec(K.limit_triangles, int(starts[c + 1] - starts[c]),
                      [x, inv_mass, tris, tri_rest, tri_rest_inv, float(strain_limit), float(compression_limit),
                       int(starts[c]), float(limit_relaxation),
                       float(limit_relaxation if compression_relaxation is None else compression_relaxation)])
                  for c in range(model.n_triangle_colours)]
    holds = None
    if waistband_stiffness is None:
        tethers = rec(K.tether, n, [x, inv_mass, vec(garment.anchor), flt(max_tether)])
    else:
        band_vertex = wp.zeros(n, dtype=wp.int32, device=device)
        anchor_offset = wp.zeros(n, dtype=wp.vec3, device=device)
        tethers = rec(K.tether_follow, n, [x, inv_mass, band_vertex, anchor_offset, flt(max_tether)])
        holds = rec(K.hold, len(held), [x, inv_mass, wp.array(held.astype(np.int32), dtype=wp.int32, device=device),
                                        hold_anchor, hold_alpha, hold_lam])
    contact = rec(K.self_contact, n, [grid.id if grid else 0, x, x_rest, inv_mass, float(thickness),
                                      float(contact_relaxation), dx]) if grid else None
    apply = rec(K.apply_delta, n, [x, dx])
    collide = rec(K.collide_body, n, [body_mesh.id, x, x_prev, inv_mass, float(contact_offset), float(p.friction),
                                      max_dist])
    # inside the sweeps: contact as one more constraint (frictionless), so membrane and body agree
    push_out = rec(K.collide_body, n, [body_mesh.id, x, x_prev, inv_mass, float(contact_offset), 0.0, max_dist])
    velocity = rec(K.update_velocity, n, [x, x_prev, v, inv_mass, float(dt)])
    cheb = None
    if chebyshev_rho:
        if not (0.0 < chebyshev_rho < 1.0 and int(chebyshev_start) >= 1):
            raise ValueError(f"Chebyshev acceleration needs 0 < chebyshev_rho < 1 and chebyshev_start >= 1, got "
                             f"{chebyshev_rho} and {chebyshev_start}")
        older = wp.zeros(n, dtype=wp.vec3, device=device)
        old = wp.zeros(n, dtype=wp.vec3, device=device)
        cheb_state = wp.zeros(2, dtype=float, device=device)
        cheb = (rec(K.chebyshev_reset, n, [x, older, old, cheb_state]),
                rec(K.chebyshev_omega, 1, [cheb_state, float(chebyshev_rho), float(chebyshev_start)]),
                rec(K.chebyshev_blend, n, [x, inv_mass, older, old, cheb_state]))
    kinetic = None
    if kinetic_damping:
        kinetic_state = wp.zeros(4, dtype=float, device=device)
        kinetic = (rec(K.kinetic_energy, n, [v, inv_mass, kinetic_state]), rec(K.kinetic_peak, 1, [kinetic_state]),
                   rec(K.zero_velocities, n, [v, kinetic_state]))
    kinetic_step = -1  # the step at which kinetic damping began; -1 while it is off
    gate = None
    if residual_tolerance is not None:
        if not (residual_tolerance >= 0 and int(max_extra_iterations) >= 1 and strain_limit > 0):
            raise ValueError(f"residual-controlled iterations need residual_tolerance >= 0, max_extra_iterations "
                             f">= 1 and a strain limit, got {residual_tolerance}, {max_extra_iterations}, "
                             f"{strain_limit}")
        free = (model.inv_mass[model.triangles] > 0).any(axis=1)  # a triangle of pinned corners is held
        violated = wp.zeros(1, dtype=wp.int32, device=device)
        extra_count = wp.zeros(1, dtype=wp.int32, device=device)
        extra_total = wp.zeros(1, dtype=wp.int32, device=device)
        run_more = wp.zeros(1, dtype=wp.int32, device=device)
        gate = (rec(K.bound_violation, int(free.sum()),
                    [x, wp.array(model.triangles[free], dtype=wp.int32, device=device),
                     wp.array(model.tri_rest_inv[free].astype(np.float32), dtype=wp.mat22, device=device),
                     inv_mass, float(strain_limit), float(compression_limit), float(residual_tolerance),
                     float(residual_tolerance if residual_compression_tolerance is None
                           else residual_compression_tolerance), violated]),
                rec(K.residual_gate, 1, [violated, extra_count, extra_total, int(max_extra_iterations), run_more]))

    # the placement may overlap the body at the hips: project out before the first step (no velocity)
    wp.launch(K.collide_body, dim=n, inputs=[body_mesh.id, x, x_prev, inv_mass, float(contact_offset), 0.0, 0.5],
              device=device)
    if waistband_stiffness is not None:  # each held vertex's place: where it starts, just outside the body
        start = x.numpy()[held]
        hold_anchor.assign(start)
        # the attachments' anchors ride on the band: each on the held vertex nearest it
        nearest = np.linalg.norm(garment.anchor[:, None, :] - start[None, :, :], axis=2).argmin(axis=1)
        band_vertex.assign(held[nearest].astype(np.int32))
        anchor_offset.assign((garment.anchor - start[nearest]).astype(np.float32))
    # a placement that is not isometric (the dress) is first relaxed: constraint passes only, no gravity,
    # no bending, no velocity (the strain it starts with would otherwise become a velocity)
    if relax_passes is None:
        relax_passes = garment.relax_passes
    for _ in range(relax_passes):
        lam.zero_()
        lam_c.zero_()
        for sweep in sweeps:
            sweep.launch()
        if holds is not None:
            hold_lam.zero_()
            holds.launch()
        tethers.launch()
        push_out.launch()
        for sweep in limits:
            sweep.launch()
    x_prev.assign(x)
    if relax_passes:
        x_rest.assign(x)  # self-contact's rest neighbourhoods are those of the relaxed shape

    history = []
    snap = x.numpy().astype(np.float64)
    quiet = 0
    converged = False
    speed = float("nan")
    steps = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    next_report = t0  # the first check reports at once, then every 2 s
    def iteration(it: int, stage) -> None:
        """One constraint iteration: membrane, (waistband), attachments, body projection, strain limit."""
        backward = symmetric_sweeps and it % 2 == 1
        for sweep in (sweeps[::-1] if backward else sweeps):
            sweep.launch()
        stage("membrane", x)
        if holds is not None:
            holds.launch()
            stage("waistband", x)
        if limits_last:
            tethers.launch()
            stage("tethers", x)
            push_out.launch()
            stage("body_contact", x)
        for sweep in (limits[::-1] if backward else limits):
            sweep.launch()
        stage("strain_limit", x)
        if not limits_last:
            tethers.launch()
            stage("tethers", x)
            push_out.launch()
            stage("body_contact", x)
        if cheb is not None and not (symmetric_sweeps and it % 2 == 0) and it < iters - chebyshev_plain_tail:
            # with symmetric sweeps only after each backward one: a forward-backward pair is symmetric
            # Gauss–Seidel, whose iteration has real eigenvalues, the case Chebyshev's weights are made for
            cheb[1].launch()
            cheb[2].launch()

    def extra_iteration(stage) -> None:
        """One residual-controlled iteration (with ``symmetric_sweeps``, a forward and a backward one)."""
        iteration(0, stage)
        if symmetric_sweeps:
            iteration(1, stage)
        gate[0].launch()
        gate[1].launch()

    def advance(first: int, count: int) -> None:
        """``count`` steps starting at step number ``first`` (which fixes the self-contact phase)."""
        stage = on_stage if on_stage is not None else (lambda name, positions: None)
        for s in range(count):
            f.zero_()
            forces.launch()
            if bend_damp is not None:
                bend_damp.launch()
            pred.launch()
            stage("predict", x)
            if grid is not None and (first + s) % self_contact_every == 0:
                grid.build(x, float(thickness))
                contact.launch()
                apply.launch()
                stage("self_contact", x)
            # friction acts on the step's inertial motion (before the constraints), so that it cannot undo
            # the constraints' corrections: applied after them it reverted their tangential part at every
            # contact vertex, which left the strain bounds unmet there and made the equilibrium depend on
            # the iteration count
            collide.launch()
            stage("friction", x)
            lam.zero_()
            if membrane_multipliers == "split":
                lam_c.zero_()
            if holds is not None:
                hold_lam.zero_()
            if cheb is not None:
                cheb[0].launch()
            for it in range(iters):
                iteration(it, stage)
            if gate is not None:  # more iterations while a bound is violated beyond the tolerance (capped)
                extra_count.zero_()
                gate[0].launch()
                gate[1].launch()
                wp.capture_while(run_more, extra_iteration, stage=stage)
            if cheb is not None:  # the last extrapolation may have crossed the body
                push_out.launch()
                stage("body_contact", x)
            for _ in range(extra_limit_passes):
                for sweep in limits:
                    sweep.launch()
            velocity.launch()
            if kinetic_step >= 0:  # dynamic relaxation: stop the cloth when its kinetic energy has peaked
                for launch in kinetic:
                    launch.launch()
            for _ in range(stabilization_passes):
                for sweep in limits:
                    sweep.launch()
                push_out.launch()
            if stabilization_passes:
                stage("stabilization", x)

    # CUDA graph: a block of ``check_every`` steps is ~40·check_every launches, which on a GPU would cost more
    # in launch overhead than in work for a garment of a few thousand vertices; it is captured once and
    # replayed (as sim.solver does). The graph holds the same launches in the same order, so the result is
    # the one of the direct path. A block's self-contact phase is the same for every block when
    # check_every is a multiple of self_contact_every; otherwise no graph is used.
    if use_graph is None:
        use_graph = wp.get_device(device).is_cuda
    use_graph = bool(use_graph) and check_every % self_contact_every == 0 and on_stage is None
    graph = None
    rest_step = -1
    iters = iterations  # constraint iterations per step (``final_iterations`` in the final phase)
    final_step = -1
    in_final = final_iterations is None  # without a final phase, convergence is tested from the start
    if use_graph and grid is not None:
        grid.reserve(n)  # the grid's buffers must exist before the capture (no allocation inside it)

    def run_block(block: int) -> None:
        nonlocal graph, use_graph
        if use_graph and block == check_every:
            if graph is None:
                try:
                    with wp.ScopedCapture(device=device) as capture:
                        advance(steps, block)
                    graph = capture.graph
                except Exception as exc:  # noqa: BLE001 - a driver without capture support: step directly
                    sys.stderr.write(f"tryon: graph capture failed ({exc}); stepping without a graph\n")
                    use_graph = False
                    advance(steps, block)
            if graph is not None:
                wp.capture_launch(graph)
        else:
            advance(steps, block)

    while steps < max_steps:
        block = min(check_every, max_steps - steps)
        run_block(block)
        steps += block
        now = x.numpy().astype(np.float64)
        why = None
        if not np.all(np.isfinite(now)):
            why = "non-finite positions"
        else:
            speed = float(np.linalg.norm(now - snap, axis=1).max() / (block * dt))
            strain = float(np.abs(edge_strain(now, model.edges, model.rest_length)).max())
            history.append((steps, speed, strain))
            if speed > BLOWUP_SPEED:
                why = f"energy blow-up: window speed {speed:.3g} m/s"
            elif strain > BLOWUP_STRAIN:
                why = f"energy blow-up: edge strain {strain:.2f}"
        if why is not None:
            raise InstabilityError(
                f"garment diverged after {steps} steps ({why}) with time step {dt:.3g} s (bending limit "
                f"{model.dt_bending_limit:.3g} s), membrane {model.membrane_stiffness:g} N/m, bending "
                f"{p.bending_rigidity:.3g} N·m, density {p.areal_density:g} kg/m²")
        snap = now
        if on_check is not None:  # diagnostics (benchmarks/tryon_settle.py): the state at each check
            on_check(steps, now, speed)
        quiet = quiet + 1 if (speed < speed_tol and in_final) else 0
        if progress and time.perf_counter() > next_report:
            next_report = time.perf_counter() + 2.0
            stage = " (second stage)" if report_step_offset else ""
            sys.stderr.write(f"tryon: {steps + report_step_offset} steps{stage}, window speed {speed:.2e} m/s, "
                             f"max strain {history[-1][2]:.4f}\n")
        if quiet >= 2:
            converged = True
            break
        if rest_damping is not None and rest_step < 0 and final_step < 0 and speed < rest_phase_speed:
            # the fall is over; the fold pattern's creep is overdamped by the fabric's damping: lower it
            rest_step = steps
            pred.set_param_at_index(6, float(rest_damping))
            graph = None  # recapture with the new parameter
        if kinetic is not None and kinetic_step < 0 and speed < kinetic_damping_speed:
            kinetic_step = steps
            graph = None  # recapture with the kinetic-damping launches
        if not in_final and speed < final_phase_speed:
            # nearly at rest: the fabric's damping again, and the constraints (contact and attachments
            # included) iterated ``final_iterations`` times per step, to damp what the rest phase left moving
            # and to lower the strain residual (measured: neither settles the stiff 2 cm skirt; docs)
            in_final = True
            final_step = steps
            iters = final_iterations
            pred.set_param_at_index(6, float(p.damping))
            graph = None
    wp.synchronize_device(device)
    if strain_limiting in ("triangles", "jacobi"):  # the bounds are on principal stretches
        free = (model.inv_mass[model.triangles] > 0).any(axis=1)
        sigma = principal_stretches(snap, model.triangles[free], _corners(model.tri_rest[free]))
        over, under = sigma[:, 0] - 1.0, sigma[:, 1] - 1.0
    else:
        free = (model.inv_mass[model.edges] > 0).any(axis=1)  # an edge of two pinned vertices is held
        over = under = edge_strain(snap, model.edges[free], model.rest_length[free])
    residual = float(np.maximum(over - strain_limit, -compression_limit - under).clip(min=0.0).max()) \
        if strain_limit > 0 else float("nan")
    return SettleResult(bound_residual=residual, rest_phase_step=rest_step, final_phase_step=final_step,
                        velocities=v.numpy().astype(np.float64), bending_damping=beta,
                        extra_iterations=int(extra_total.numpy()[0]) if gate is not None else 0,
                        kinetic_step=kinetic_step,
                        kinetic_zeroings=int(kinetic_state.numpy()[3]) if kinetic is not None else 0,
                        positions=snap, steps=steps, converged=converged, speed=speed,
                        seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0,
                        compile_seconds=compile_s, sim_time=steps * dt, dt=dt, history=history, device=device)


# the arguments a ``polish`` stage takes from its call (the run's device, budget, test and bounds); the rest of
# the second stage's options are ``polish``'s over settle's defaults
POLISH_SHARED = ("device", "max_steps", "check_every", "speed_tol", "progress", "use_graph", "strain_limit",
                 "compression_limit", "thickness", "contact_offset")


def _settle_then_polish(model: TryonModel, garment: Garment, body: Body, polish: dict, options: dict) -> SettleResult:
    """``settle(..., polish=...)``: settle with ``options``, then again from that state with ``polish``'s options;
    one result for both stages (docstring of ``settle``)."""
    if "polish" in polish or "initial_positions" in polish or "initial_velocities" in polish:
        raise ValueError("a polish stage starts from the first stage's state and has no polish stage of its own")
    first = settle(model, garment, body, **options)
    second = settle(model, garment, body, **{**{k: options[k] for k in POLISH_SHARED}, "relax_passes": 0, **polish,
                                            "initial_positions": first.positions,
                                            "initial_velocities": first.velocities,
                                            "report_step_offset": first.steps})
    offset = first.steps
    return dataclasses.replace(
        second, steps=first.steps + second.steps, seconds=first.seconds + second.seconds,
        cpu_seconds=first.cpu_seconds + second.cpu_seconds,
        compile_seconds=first.compile_seconds + second.compile_seconds, sim_time=first.sim_time + second.sim_time,
        history=first.history + [(s + offset, v, e) for s, v, e in second.history],
        extra_iterations=first.extra_iterations + second.extra_iterations,
        kinetic_step=second.kinetic_step + offset if second.kinetic_step >= 0 else -1,
        rest_phase_step=second.rest_phase_step + offset if second.rest_phase_step >= 0 else -1,
        final_phase_step=second.final_phase_step + offset if second.final_phase_step >= 0 else -1,
        kinetic_zeroings=first.kinetic_zeroings + second.kinetic_zeroings, polish_step=offset)
