"""Build a Model: the rectilinear grid cut to the sample, per-cloth parameter rows, rest and initial
positions (with the seeded symmetry-breaking perturbation). numpy only."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim import kernels as K
from sim.model import MASK_ACTIVE, MASK_FIXED, Grid, Model
from sim.params import ClothParams, _input_error

DEFAULT_SPACING = 0.006  # m; 30 cm sample -> 1961 particles (see docs/simulator.md for the choice)
DT_SAFETY = 0.9  # fraction of the symplectic-Euler stability limit 2/omega_max


def neighbour_flags(active: np.ndarray, fixed: np.ndarray, nx: int, ny: int) -> np.ndarray:
    """Per-node int32 flags for the step kernel (kernels.F_*): active, fixed, and which of the twelve
    neighbours and four surrounding cells lie in the sample. Grid borders count as outside."""
    a = np.zeros((ny + 4, nx + 4), dtype=bool)
    a[2:-2, 2:-2] = active.reshape(ny, nx)

    def at(di, dj):  # active[j + dj, i + di] for every node (i, j)
        return a[2 + dj:2 + dj + ny, 2 + di:2 + di + nx]

    bits = [((1, 0), 2), ((-1, 0), 3), ((0, 1), 4), ((0, -1), 5), ((1, 1), 6), ((-1, 1), 7), ((1, -1), 8),
            ((-1, -1), 9), ((2, 0), 10), ((-2, 0), 11), ((0, 2), 12), ((0, -2), 13)]
    flags = at(0, 0).astype(np.int64) * MASK_ACTIVE
    for (di, dj), bit in bits:
        flags |= at(di, dj).astype(np.int64) << bit
    for (ci, cj), bit in (((-1, -1), 14), ((0, -1), 15), ((-1, 0), 16), ((0, 0), 17)):
        cell = at(ci, cj) & at(ci + 1, cj) & at(ci, cj + 1) & at(ci + 1, cj + 1)
        flags |= cell.astype(np.int64) << bit
    flags = flags.reshape(-1)
    flags[~active] = 0
    flags[fixed & active] |= MASK_FIXED
    # a triplet end i-2 needs i-1 too; the kernel relies on it
    assert not np.any((flags >> 11 & 1) & ~(flags >> 3 & 1))
    return flags.astype(np.int32)


def disc_grid(sample_diameter: float, spacing: float = DEFAULT_SPACING) -> Grid:
    """Cell-centred grid cut to a disc: node (i, j) is the centre of an h × h cell and belongs to the sample
    when that centre lies inside the circle, so the cells' total area is the sample's area to O(h).
    A margin of two inactive nodes on every side lets the mesh writer add its boundary ring."""
    if not (spacing > 0 and math.isfinite(spacing)):
        raise _input_error(f"grid spacing must be a positive number of metres, got {spacing}")
    radius = 0.5 * sample_diameter
    half = int(math.ceil(radius / spacing))
    if half < 4:
        raise _input_error(f"grid spacing {spacing} m is too coarse for a {sample_diameter} m sample")
    if half > 2000:
        raise _input_error(f"grid spacing {spacing} m is too fine (more than 16 million nodes)")
    n = 2 * half + 5
    c = (n - 1) / 2.0
    j, i = np.divmod(np.arange(n * n), n)
    u, v = (i - c) * spacing, (j - c) * spacing
    active = u * u + v * v < radius * radius
    mask = neighbour_flags(active, np.zeros_like(active), n, n)
    return Grid(nx=n, ny=n, h=spacing, icx=c, icy=c, mask=mask)


def strip_grid(length: float, width: float, spacing: float, clamped_columns: int = 2) -> Grid:
    """A rectangular strip along +x for the cantilever test, its first ``clamped_columns`` columns held.

    The hinge at the last clamped node represents bending over the cell around it, so the continuum clamp
    lies half a spacing before that node: material u = 0 is put there, and the free length to the tip
    cell's edge is (free columns + 1) h = :func:`strip_free_length` (round(length/h) h)."""
    nfree = max(int(round(length / spacing)) - 1, 2)
    ncols = clamped_columns + nfree
    nrows = max(int(round(width / spacing)), 1) + 1
    j, i = np.divmod(np.arange(nrows * ncols), ncols)
    mask = neighbour_flags(np.ones(nrows * ncols, dtype=bool), i < clamped_columns, ncols, nrows)
    return Grid(nx=ncols, ny=nrows, h=spacing, icx=clamped_columns - 1.5, icy=(nrows - 1) / 2.0, mask=mask)


def strip_free_length(grid: Grid, clamped_columns: int = 2) -> float:
    return (grid.nx - clamped_columns + 1) * grid.h


def stable_dt(p: ClothParams, h: float, mass: float | None = None,
              row_bounds: tuple[float, float, float] | None = None) -> float:
    """Time step at DT_SAFETY of the stability limit of symplectic Euler, dt < 2/omega_max.

    omega_max^2 = lambda_max / m, bounded by the sum of the springs' and the bending stencils' largest
    eigenvalues (Weyl): the spring lattice's is at most 4 k_s + 4 k_d (exact for the infinite lattice, at the
    wave vector (pi, 0); a cut or held lattice has less by interlacing; tests/test_sim_speed.py), the three
    bending stencils' at most 16 (c_x + c_y + c_t) / h^2 (Gershgorin per displacement component, tight for
    the checkerboard mode). Implicit damping adds no limit.

    ``row_bounds``: the largest Gershgorin row sum of the x-line, y-line and twist stencils over the moving nodes
    (:func:`bending_row_bounds`, each at least the interior's 16) where the clamp weights exceed the interior's
    (``clamp_order`` 2 and 3); None: 16 for each, the shipped bound.
    """
    cx, cy, ct = p.stencil_weights()
    if row_bounds is None:
        bend = 16.0 * (cx + cy + ct) / h**2
    else:
        rx, ry, rt = (max(16.0, float(r)) for r in row_bounds)
        bend = (rx * cx + ry * cy + rt * ct) / h**2
    lam = 4.0 * p.stretch_stiffness + 4.0 * p.shear_stiffness * p.shear_ratio + bend
    mass = p.areal_density * h * h if mass is None else mass
    return DT_SAFETY * 2.0 * math.sqrt(mass / lam)


def param_row(p: ClothParams, h: float, dt: float | None = None, pedestal: bool = True,
              node_area: float | None = None) -> np.ndarray:
    """The kernels' parameter row (kernels.P_*) of one cloth. ``node_area``: the sample area each node
    carries (default h^2)."""
    cx, cy, ct = p.stencil_weights()
    row = np.zeros(K.NPARAM, dtype=np.float64)
    row[K.P_H] = h
    row[K.P_MASS] = p.areal_density * (h * h if node_area is None else node_area)
    row[K.P_KS] = p.stretch_stiffness
    # the in-plane shear stiffness G t goes to the diagonal springs or to the cell-shear term (shear_model)
    shear = p.shear_stiffness * p.shear_ratio
    row[K.P_KD] = shear if p.shear_model == "springs" else 0.0
    row[K.P_KC] = shear if p.shear_model == "cell" else 0.0
    row[K.P_BANGLE] = 1.0 if p.bend_form == "angle" else 0.0
    row[K.P_BX] = cx / h**2
    row[K.P_BY] = cy / h**2
    row[K.P_BT] = ct / h**2
    row[K.P_DAMP] = p.damping
    row[K.P_DT] = stable_dt(p, h, row[K.P_MASS]) if dt is None else dt
    row[K.P_MU] = p.friction
    row[K.P_RP] = 0.5 * p.pedestal_diameter if pedestal else 0.0
    row[K.P_RE] = p.edge_radius
    # the tester's upper disc has the pedestal's diameter: the sample is clamped up to the pedestal's edge
    clamp_r = 0.5 * p.pedestal_diameter if p.clamp_radius is None else p.clamp_radius
    row[K.P_CLAMP] = clamp_r if (p.clamp and pedestal) else 0.0
    row[K.P_SOFT] = p.softening * p.bending_length / h**2
    row[K.P_G] = p.gravity
    angle = math.radians(p.bending_axis_deg + p.grid_angle_deg)
    row[K.P_COS], row[K.P_SIN] = math.cos(angle), math.sin(angle)
    row[K.P_OX], row[K.P_OY] = p.offset_x, p.offset_y
    # the lowered support plate (opt-in): it starts at the pedestal's top, where the flat sample lies
    row[K.P_SUPV] = p.support_speed if pedestal else 0.0
    row[K.P_SUPZ] = 0.0
    return row


HEM_WEIGHTS = False  # weight the free edge's bending stencils (hem_weights): measured, not adopted (docs/simulator.md)
CLAMP_WEIGHT_RANGE = (0.5, 6.0)  # clamp-line triplet weights; 6 keeps the stable_dt bound (see clamp_arrays)


CLAMP2_HOLD = 0.4  # clamp_order 2: a node is held when it lies within 0.4 h beyond the clamp (see clamp2_weights)
CLAMP2_HINGE_RANGE = (0.5, 12.5)  # clamp_order 2: the clamp hinge's weight 2/e^2 for e in [0.4, 2]
CLAMP2_FIRST_RANGE = (1.0, 4.0 / 3.0)  # clamp_order 2: the first free node's hinge 2/(1 + 2e - e^2) >= 1 at gamma 0
# clamp_order 2's gamma (clamp2_weights): 0 = exact for constant curvature
CLAMP2_GAMMA = 0.0


@dataclasses.dataclass(frozen=True)
class Clamp2Rule:
    """One member of the second-order clamp family (:func:`clamp2_weights`): its gamma, the held set (a node is held
    within ``hold`` h beyond the clamp) and the clip ranges of the clamp hinge's and the first free node's weights."""

    gamma: float
    hold: float
    hinge_range: tuple[float, float]
    first_range: tuple[float, float]


def clamp2_rule(order: int) -> Clamp2Rule:
    """The rule of ClothParams.clamp_order ``order`` (2 or 3). Order 2 reads the CLAMP2_* constants (so the
    session-6 studies that patched them still work); order 3 is the balanced variant measured in session 6:
    gamma = 1/16 with the held set 0.5 h, so that c_H = 1/(e^2/2 - 1/16) reaches 16 at e = 0.5 and c_F
    = 2/(1 + 2e - e^2 + 1/8) lies in [0.94, 1.07] for e in [0.5, 1.5) (docs/simulator.md, "The balanced
    second-order clamp")."""
    if order == 2:
        return Clamp2Rule(CLAMP2_GAMMA, CLAMP2_HOLD, CLAMP2_HINGE_RANGE, CLAMP2_FIRST_RANGE)
    if order == 3:
        return CLAMP2_BALANCED
    raise _input_error(f"clamp order {order!r} has no second-order rule (2 or 3)")


# clamp_order 3, "order 2, balanced": gamma 1/16 balances the family's two constant O(h^2) clamp errors (position
# -gamma kappa_0 h^2, slope (gamma - 1/8) w_xxx h^2) against the interior's for a hanging strip; it needs the 0.5 h
# held set (at 0.4 h, c_H = 1/(0.08 - 1/16) = 57). First-free weights below 1 (0.94 at e = 1) are allowed.
CLAMP2_BALANCED = Clamp2Rule(gamma=1.0 / 16.0, hold=0.5, hinge_range=(0.5, 16.0), first_range=(0.5, 4.0 / 3.0))


def clamp2_weights(e: np.ndarray, gamma: float | None = None,
                   rule: Clamp2Rule | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weights (clamp hinge at the last held node H, hinge at the first free node F) of the second-order clamp, for
    the first free node at ``e`` spacings beyond the clamp line along the grid line (held H at e - 1).

    Along a line the clamped continuum near the clamp is w = a xi^2 + O(xi^3) (w = w' = 0 at the clamp, xi the
    distance beyond it). The weights make the sampled w = a xi^2 (held nodes at 0, free nodes at a xi_k^2) an exact
    equilibrium of the discrete line: with F at e, F+1 at e + 1, ... the force on F+1 vanishes for
    c_F (1 + 2e - e^2) = 2 and the force on F for c_H e^2 = 4 - 2 = 2, so

        c_H = 2 / e^2,    c_F = 2 / (1 + 2e - e^2).

    Then the first free node lies where the continuum puts it (to O(h^3)) at every clamp position, instead of the
    held node K sitting flat up to h/2 beyond the clamp (clamp_order 1, docs/simulator.md, "... it is the clamp").
    For e = 1 (the clamp on a node) this is the textbook finite-difference clamp (ghost node w_-1 = w_1: c_H = 2,
    c_F = 1). What is left is a constant O(h^2) slope error -w_xxx(0) h^2 / 8 after F (two scalar weights cannot
    also be exact for the cubic part), the same at every e, so the spread over clamp positions is O(h^3).
    Clipped to the rule's ranges (grazing lines, e > 1.7).

    ``gamma`` (None: CLAMP2_GAMMA): the one-parameter family c_H = 1 / (e^2/2 - gamma), c_F = 1 / (e + 1/2 - e^2/2 +
    gamma), whose error is also the same at every e; gamma = 0 is the one above (position exact), gamma = 1/8 makes
    the slope after F exact and leaves the first free node h^2 w''(0)/8 high (the "2 held columns" strip at every e).

    ``rule`` (None: clamp_order 2's, :func:`clamp2_rule`) gives gamma (unless ``gamma`` is given) and the clip ranges;
    :data:`CLAMP2_BALANCED` is clamp_order 3's."""
    e = np.asarray(e, dtype=float)
    rule = clamp2_rule(2) if rule is None else rule
    gamma = rule.gamma if gamma is None else gamma
    first_range = rule.first_range
    c_h = np.clip(1.0 / np.maximum(0.5 * e * e - gamma, 1e-30), *rule.hinge_range)
    den = 1.0 + 2.0 * e - e * e + 2.0 * gamma
    c_f = np.where(den > 2.0 / first_range[1], 2.0 / np.maximum(den, 1e-30), first_range[1])
    return c_h, np.clip(c_f, *first_range)


def clamp_arrays(grid: Grid, rest: np.ndarray, clamp_r: float, rotation: tuple[float, float] = (1.0, 0.0),
                 weight_twist: bool = True, weight_hem: bool | None = None, order: int = 1) -> np.ndarray:
    """(ncell, 4) per-node clamp data of one cloth for the step kernel: (weight of the x-line bending
    triplet centred on the node, the same for the y-line, 1.0 if the node is held by the clamp, weight of
    the twist stencil of the cell whose lower-left corner is the node: :func:`twist_weights`).
    ``rotation``: (cos, sin) of the grid's rotation in the pedestal frame (kernels.P_COS, P_SIN).

    The clamp holds the sample flat for r < ``clamp_r`` (rest radius in the pedestal frame). Every node
    stands for the h × h cell around it, so a node is held when the inner part of its cell is clamped,
    r < clamp_r + h/2; the cells of free nodes then lie wholly outside the clamp. Along a grid line, the
    bending triplet centred on the last held node K (neighbour K+1 free) is the rotational spring
    between the clamped line and the first free segment; in the strip discretisation (cantilever test)
    it stands for the bending of a whole cell of beam, flexibility h/B. Here only the part of K's cell
    beyond the clamp bends, of length l = h/2 - s with s the distance from K to the clamp circle along the
    line, so its weight is h/l: the discrete clamp then lies on the clamp circle at every resolution
    instead of up to 1.5 h inside it (a DC bias of ~1 point per mm of clamp radius). l -> 0 (a stiff
    spring) is capped at 6, which keeps every node's Gershgorin row within the bound that
    :func:`stable_dt` uses (a first free node's line row is then 6 + 10 <= 16 of the interior's 16); a
    line that meets the circle at a grazing angle gets at least 0.5.

    The free edge's stencils are weighted by :func:`hem_weights` (``weight_hem``), multiplied into
    columns 0, 1 and 3 (None: the module's HEM_WEIGHTS).

    ``order`` 2 or 3 (ClothParams.clamp_order): a node is held when r < clamp_r + hold h, and along each grid line the
    clamp hinge (the triplet centred on the last held node) and the first free node's triplet get
    :func:`clamp2_weights` of the first free node's distance beyond the clamp circle along the line, with the rule
    :func:`clamp2_rule` (order 2: gamma 0, hold 0.4; order 3, balanced: gamma 1/16, hold 0.5). The twist cells
    across the clamp keep :func:`twist_weights` (with this held set). Order 1 is the sub-cell hinge rule above.
    """
    weight_hem = HEM_WEIGHTS if weight_hem is None else weight_hem
    cw = np.ones((grid.ncell, 4))
    cw[:, 2] = 0.0
    if clamp_r <= 0:
        if weight_hem:
            cw[:, [0, 1, 3]] *= hem_weights(grid, (grid.mask & MASK_FIXED) != 0)
        return cw
    h, nx, ny = grid.h, grid.nx, grid.ny
    active = grid.active
    xy = rest[:, :2]
    rule = None if order == 1 else clamp2_rule(order)
    margin = 0.5 if order == 1 else rule.hold
    held = active & (np.hypot(xy[:, 0], xy[:, 1]) < clamp_r + margin * h)
    cw[:, 2] = held
    lo, hi = CLAMP_WEIGHT_RANGE
    free = np.zeros((ny + 2, nx + 2), dtype=bool)
    free[1:-1, 1:-1] = (active & ~held).reshape(ny, nx)
    for axis, (di, dj) in enumerate(((1, 0), (0, 1))):
        plus = free[1 + dj:1 + dj + ny, 1 + di:1 + di + nx].reshape(-1)
        minus = free[1 - dj:1 - dj + ny, 1 - di:1 - di + nx].reshape(-1)
        edge = held & (plus != minus)  # on the clamp line along this axis (interior and one-node-wide: plain)
        sign = np.where(plus, 1.0, -1.0)[edge]
        d = np.zeros((len(sign), 2))
        d[:, 0 if axis == 0 else 1] = sign  # unit vector along the line towards the free side, grid frame
        c, s_ = rotation
        d = np.stack([c * d[:, 0] - s_ * d[:, 1], s_ * d[:, 0] + c * d[:, 1]], axis=1)  # pedestal frame
        p = xy[edge]
        pd = np.einsum("ij,ij->i", p, d)
        disc = pd * pd - np.einsum("ij,ij->i", p, p) + clamp_r * clamp_r
        s = -pd + np.sqrt(np.maximum(disc, 0.0))  # distance from K to the clamp circle along the line
        if order == 1:
            free_len = 0.5 * h - s
            w = np.where(free_len <= h / hi, hi, np.clip(h / np.maximum(free_len, 1e-30), lo, hi))
            cw[edge, axis] = np.where(disc < 0, lo, w)  # disc < 0: the line misses the clamp circle
            continue
        # order 2: K is the last held node H, its neighbour towards the free side the first free node F
        c_h, c_f = clamp2_weights((h - s) / h, rule=rule)
        cw[edge, axis] = np.where(disc < 0, rule.hinge_range[0], c_h)
        first = np.flatnonzero(edge) + np.where(plus, 1, -1)[edge] * (1 if axis == 0 else nx)
        first_w = np.zeros(grid.ncell)
        np.maximum.at(first_w, first, np.where(disc < 0, 1.0, c_f))  # first free from both sides (rare): the larger
        cw[first_w > 0, axis] = first_w[first_w > 0]
    if weight_twist:
        cw[:, 3] = twist_weights(grid, xy, held, clamp_r, rotation)
    if weight_hem:
        cw[:, [0, 1, 3]] *= hem_weights(grid, held | ((grid.mask & MASK_FIXED) != 0))
    return cw



def hem_weights(grid: Grid, pinned: np.ndarray) -> np.ndarray:
    """(ncell, 3) weights of the bending stencils at the sample's free edge: x-line and y-line triplet
    centred on each node, twist cell whose lower-left corner is the node (1 in the interior).

    Each line triplet (b-1, b, b+1) stands for the bending energy of b's cell, each twist cell for a
    quarter of each of its four corners' cells. At the free edge a node whose own triplet is missing (its
    outer neighbour is outside the sample) or whose cells are incomplete has part of its cell counted by no
    stencil, so a band about h wide along the edge is too soft in bending. Where the edge runs along the
    line's normal that is harmless (the moment about the edge vanishes there, and so does the missing
    energy to O(h^3)), but where the edge is oblique to the grid (the staircase of the circular hem; a
    strip at 45°) the line curvature does not vanish at the edge and the missing band makes the edge
    O(h) soft (the diagonal cantilever: -8 % in c at 32 mm width, h = 4 mm). Giving the missing cell's
    energy to the nearest stencil (curvature extrapolated as constant over that cell) restores an O(h^2)
    quadrature of the bending energy: a line triplet gets 1 + one for each end neighbour that ends its
    chain, and a twist cell the sum over its corners of 1/(number of complete cells at that corner).
    ``pinned`` nodes (held by the clamp, rig-fixed) are not free edges, and the stencils that touch them
    (the clamp's hinges, weighted by :func:`clamp_arrays` and :func:`twist_weights`) keep weight 1 here:
    multiplying a clamp weight up to 6 by 2 where the clamp line meets the free edge made the strip's
    corners stiffer than the time step allows."""
    nx, ny = grid.nx, grid.ny
    a = np.zeros((ny + 4, nx + 4), dtype=bool)
    a[2:-2, 2:-2] = grid.active.reshape(ny, nx)
    free = np.zeros_like(a)
    free[2:-2, 2:-2] = (grid.active & ~pinned).reshape(ny, nx)

    def at(arr, di, dj):  # arr[j + dj, i + di] for every node (i, j)
        return arr[2 + dj:2 + dj + ny, 2 + di:2 + di + nx]

    out = np.ones((ny, nx, 3))
    for axis, (di, dj) in enumerate(((1, 0), (0, 1))):
        centre = at(a, -di, -dj) & at(a, 0, 0) & at(a, di, dj)
        end_minus = at(free, -di, -dj) & ~at(a, -2 * di, -2 * dj)  # b-1 ends the chain
        end_plus = at(free, di, dj) & ~at(a, 2 * di, 2 * dj)
        # a triplet centred on a pinned node is the clamp's hinge (clamp_arrays weights it): left alone
        out[..., axis] = np.where(centre & at(free, 0, 0), 1.0 + end_minus + end_plus, 1.0)
    # complete twist cells: cell (i, j) has corners (i, j), (i+1, j), (i, j+1), (i+1, j+1)
    cell = at(a, 0, 0) & at(a, 1, 0) & at(a, 0, 1) & at(a, 1, 1)
    c = np.zeros((ny + 2, nx + 2), dtype=bool)
    c[1:-1, 1:-1] = cell
    ncells = c[1:-1, 1:-1].astype(int) + c[1:-1, :-2] + c[:-2, 1:-1] + c[:-2, :-2]  # cells at each node
    share = np.where(at(free, 0, 0) & (ncells > 0), 1.0 / np.maximum(ncells, 1), 0.25)  # pinned: as interior
    sp = np.full((ny + 2, nx + 2), 0.25)
    sp[1:-1, 1:-1] = share
    tw = sp[1:-1, 1:-1] + sp[1:-1, 2:] + sp[2:, 1:-1] + sp[2:, 2:]
    # cells with a pinned corner straddle the clamp (twist_weights weights them): left alone
    all_free = at(free, 0, 0) & at(free, 1, 0) & at(free, 0, 1) & at(free, 1, 1)
    out[..., 2] = np.where(cell & all_free, tw, 1.0)
    return out.reshape(-1, 3)


TWIST_WEIGHT_RANGE = (0.5, 4.0)  # twist weights of the cells across the clamp (see twist_weights)


def twist_weights(grid: Grid, xy: np.ndarray, held: np.ndarray, clamp_r: float,
                  rotation: tuple[float, float] = (1.0, 0.0)) -> np.ndarray:
    """(ncell,) weight of the twist stencil of the cell whose lower-left corner is each node: h_n / l for
    the cells that straddle the clamp circle (some corners held, some free), 1 elsewhere.

    The twist stencil t = x00 - x10 - x01 + x11 measures the change of the slope across the cell between
    its two columns (or rows), as if the slope changed over the cell's width. In a cell that straddles the
    clamp the held corners have zero slope up to the clamp circle, so the slope changes only between the
    clamp and the cell's outermost corner, over l = (outermost corner's rest radius) - R_c instead of over the
    cell's width along the clamp normal n, h_n = h (|n_x| + |n_y|). The twist energy of the cell then scales
    with h_n / l, the same rule as the line triplets' h / (free part of the cell) in :func:`clamp_arrays`
    (for a clamp along a grid line it is exact: the slope of column K+1 changes from the clamp at X_c over
    x_{K+1} - X_c). Clipped to TWIST_WEIGHT_RANGE; 4 keeps every free node's Gershgorin row within the
    interior's (a cell with three held corners adds 1 x its weight to the free corner's row, an interior
    cell 4; checked for 3-6 mm grids)."""
    w = np.ones(grid.ncell)
    nx, ny, h = grid.nx, grid.ny, grid.h
    n = np.arange(grid.ncell)
    idx = n[(n % nx < nx - 1) & (n // nx < ny - 1)]
    corners = np.stack([idx, idx + 1, idx + nx, idx + nx + 1], axis=1)
    held_c = held[corners]
    straddle = grid.active[corners].all(axis=1) & held_c.any(axis=1) & ~held_c.all(axis=1)
    idx, corners = idx[straddle], corners[straddle]
    centre = xy[corners].mean(axis=1)
    normal = centre / np.maximum(np.hypot(centre[:, :1], centre[:, 1:]), 1e-30)
    # the cell's edges run along the grid's axes, which ``rotation`` (cos, sin) turns in the pedestal frame of
    # ``xy``: its extent along the clamp normal takes the normal's components on those axes
    c, s = rotation
    along = np.abs(c * normal[:, 0] + s * normal[:, 1]) + np.abs(-s * normal[:, 0] + c * normal[:, 1])
    width = h * along  # the cell's extent along the clamp normal
    free_len = np.hypot(xy[corners, 0], xy[corners, 1]).max(axis=1) - clamp_r
    w[idx] = np.clip(width / np.maximum(free_len, 1e-30), *TWIST_WEIGHT_RANGE)
    return w


def bending_row_bounds(grid: Grid, cw: np.ndarray) -> tuple[float, float, float]:
    """Largest Gershgorin row sum, over the moving nodes of one cloth, of the x-line, y-line and twist stencil
    matrices with the weights ``cw`` (clamp_arrays' columns 0, 1, 3; held nodes, column 2, do not move). A triplet
    (a, b, c) of weight w adds w |coef_i| sum_{j moving} |coef_j| to row i (coefficients 1, -2, 1), a cell w times
    its number of moving corners to each moving corner's row. The interior's rows are 16 in each family."""
    nx, ny = grid.nx, grid.ny
    a = grid.active.reshape(ny, nx)
    mov = a & (cw[:, 2] < 0.5).reshape(ny, nx) & ((grid.mask & MASK_FIXED) == 0).reshape(ny, nx)
    out = []
    for axis in (0, 1):
        w = cw[:, axis].reshape(ny, nx)
        if axis == 0:
            sl = [(slice(None), slice(k, nx - 2 + k)) for k in range(3)]
        else:
            sl = [(slice(k, ny - 2 + k), slice(None)) for k in range(3)]
        exists = a[sl[0]] & a[sl[1]] & a[sl[2]]
        wb = np.where(exists, w[sl[1]], 0.0)
        mm, mb, mp = (mov[s].astype(float) for s in sl)
        colsum = mm + 2.0 * mb + mp  # sum over the triplet's moving nodes of |coef|
        rows = np.zeros((ny, nx))
        rows[sl[0]] += wb * colsum * mm
        rows[sl[1]] += wb * 2.0 * colsum * mb
        rows[sl[2]] += wb * colsum * mp
        out.append(float(rows.max()))
    w = cw[:, 3].reshape(ny, nx)[:-1, :-1]
    cell = a[:-1, :-1] & a[:-1, 1:] & a[1:, :-1] & a[1:, 1:]
    corners = [mov[:-1, :-1], mov[:-1, 1:], mov[1:, :-1], mov[1:, 1:]]
    wc = np.where(cell, w, 0.0) * sum(c.astype(float) for c in corners)
    rows = np.zeros((ny, nx))
    rows[:-1, :-1] += wc * corners[0]
    rows[:-1, 1:] += wc * corners[1]
    rows[1:, :-1] += wc * corners[2]
    rows[1:, 1:] += wc * corners[3]
    out.append(float(rows.max()))
    return out[0], out[1], out[2]


def rest_positions(grid: Grid, row: np.ndarray) -> np.ndarray:
    """(ncell, 3) flat rest positions of one cloth in the pedestal frame."""
    uv = grid.material_coords()
    c, s = row[K.P_COS], row[K.P_SIN]
    xy = np.stack([c * uv[:, 0] - s * uv[:, 1] + row[K.P_OX], s * uv[:, 0] + c * uv[:, 1] + row[K.P_OY]], axis=1)
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)


# the angular profile's peak is taken on this many equally spaced angles: with harmonics up to 12 the sampled
# maximum is within ~1e-5 of the true one, far below anything a drape resolves
PERTURBATION_PHI_SAMPLES = 8192


def perturbation(rest: np.ndarray, p: ClothParams, seed: int, max_order: int = 12) -> np.ndarray:
    """Seeded smooth out-of-plane perturbation (m) of the overhanging part: random angular harmonics 2..12
    times the radial ramp ((r - R_p)/(R_s - R_p))^2, scaled so that its peak at the sample's free edge
    (r = R_s, ramp 1) is ``p.perturbation``. The scale comes from the seed's coefficients alone (the angular
    profile's maximum over a fixed fine sampling of phi), not from the nodes of ``rest``, so the field is a
    function of position, seed and sample only: the same on every grid, peak <= A on the sample. (Before session
    14 the peak was taken over all nodes of the square grid, whose corners outside the disc reach ramp ~4: the
    sample got only 0.36-0.96 mm of the default 2 mm, and 10-20 % more on 3 mm than on 6 mm.) Breaks the axial
    symmetry so that the buckling mode (node count) is chosen by the seed, as a real drape's is by its handling."""
    rng = np.random.default_rng(seed)
    x, y = rest[:, 0], rest[:, 1]
    r = np.hypot(x, y)
    phi = np.arctan2(y, x)
    rp, rs = 0.5 * p.pedestal_diameter, 0.5 * p.sample_diameter
    ramp = np.clip((r - rp) / (rs - rp), 0.0, None) ** 2
    orders = np.arange(2, max_order + 1)
    a = rng.standard_normal(len(orders))
    phase = rng.uniform(0, 2 * np.pi, len(orders))

    def angular(angles: np.ndarray) -> np.ndarray:
        return (a[None, :] * np.cos(orders[None, :] * angles[:, None] + phase[None, :])).sum(axis=1)

    edge_peak = np.abs(angular(np.linspace(0.0, 2 * np.pi, PERTURBATION_PHI_SAMPLES, endpoint=False))).max()
    field = angular(phi) * ramp
    return field * (p.perturbation / edge_peak) if edge_peak > 0 else field


def build_drape_model(params: list[ClothParams], seeds: list[int], spacing: float = DEFAULT_SPACING,
                      device: str = "cpu", dt: float | None = None) -> tuple[Model, np.ndarray]:
    """B Cusick drapes on one grid. Returns the model and the (B*ncell, 3) initial positions."""
    if not params:
        raise _input_error("no parameter sets to simulate")
    for p in params:
        p.validate()
    diameters = {p.sample_diameter for p in params}
    if len(diameters) != 1:
        raise _input_error("all drapes of one batch must share the sample diameter (they share a grid)")
    grid = disc_grid(params[0].sample_diameter, spacing)
    # every node is a cell centre; scale the cell mass so that the nodes carry the whole sample's weight
    # (the cells cover the disc only to O(h): 98.9 % of it at 6 mm)
    area_per_node = math.pi * (0.5 * params[0].sample_diameter) ** 2 / grid.n_active
    rows = np.stack([param_row(p, spacing, dt, node_area=area_per_node) for p in params])
    rest = np.stack([rest_positions(grid, r) for r in rows])
    clamp = np.stack([clamp_arrays(grid, rest[b], float(rows[b, K.P_CLAMP]),
                                   (float(rows[b, K.P_COS]), float(rows[b, K.P_SIN])), order=params[b].clamp_order)
                      for b in range(len(params))])
    _clamp2_dt(params, rows, grid, clamp, spacing, dt)
    init = rest.copy()
    for b, (p, seed) in enumerate(zip(params, seeds)):
        # held nodes stay flat in the clamp (those beyond the pedestal radius would otherwise keep a trace of it)
        init[b, :, 2] += np.where(clamp[b, :, 2] > 0.5, 0.0, perturbation(rest[b], p, seed))
    clamp = clamp.reshape(-1, 4)
    model = Model(grid=grid, params=list(params), prm=rows.astype(np.float32), rest=rest, device=device,
                  clamp=clamp.astype(np.float32))
    return model, init.reshape(-1, 3)


def _clamp2_dt(params, rows, grid, clamp, spacing, dt) -> None:
    """clamp_order 2 and 3 weight the clamp hinges up to 12.5 / 16 (clamp2_rule): re-bound those cloths' time step with
    the actual Gershgorin rows (stable_dt's row_bounds). Order-1 cloths keep the shipped bound (bit-identical)."""
    if dt is not None:
        return
    for b, p in enumerate(params):
        if p.clamp_order != 1:
            rows[b, K.P_DT] = stable_dt(p, spacing, float(rows[b, K.P_MASS]), bending_row_bounds(grid, clamp[b]))


def build_strip_model(params: list[ClothParams], length: float, width: float, spacing: float,
                      device: str = "cpu", dt: float | None = None,
                      clamp_line: float | None = None) -> tuple[Model, np.ndarray]:
    """Cantilevered strips (no pedestal), clamped horizontally at x = 0, free length
    :func:`strip_free_length` (``length`` rounded to whole spacings).

    ``clamp_line`` (m, within half a spacing of 0): instead of holding whole columns, clamp the strip for
    x < clamp_line with the drape's clamp discretisation (:func:`clamp_arrays` on a circle of 1 km radius,
    i.e. a straight clamp line across the strip, with the cloths' ``clamp_order``); the free length is then
    ``strip_free_length(grid, 3) - clamp_line``. Tests the clamp between grid nodes against the elastica.
    Without ``clamp_line`` the strip is held on two whole columns with unit hinge weights, whatever the
    ``clamp_order``: the order is the rule for a clamp line between nodes, and this strip has none."""
    for p in params:
        p.validate()
    grid = strip_grid(length, width, spacing, clamped_columns=2 if clamp_line is None else 3)
    if clamp_line is not None:  # no fixed columns: the clamp array holds the nodes
        grid.mask = neighbour_flags(np.ones(grid.ncell, dtype=bool), np.zeros(grid.ncell, dtype=bool),
                                    grid.nx, grid.ny)
    rows = np.stack([param_row(p, spacing, dt, pedestal=False) for p in params])
    rows[:, K.P_COS], rows[:, K.P_SIN], rows[:, K.P_OX], rows[:, K.P_OY] = 1.0, 0.0, 0.0, 0.0
    rest = np.stack([rest_positions(grid, r) for r in rows])
    clamp = np.concatenate([clamp_arrays(grid, rest[0], 0.0)] * len(params)).astype(np.float32)
    if clamp_line is not None:
        big = 1000.0  # m: the clamp circle's centre lies far on -x, so x < clamp_line is inside it
        shifted = rest[0] + np.array([big - clamp_line, 0.0, 0.0])
        per = [clamp_arrays(grid, shifted, big, order=p.clamp_order) for p in params]
        _clamp2_dt(params, rows, grid, per, spacing, dt)
        clamp = np.concatenate(per).astype(np.float32)
    model = Model(grid=grid, params=list(params), prm=rows.astype(np.float32), rest=rest, device=device,
                  clamp=clamp)
    return model, rest.reshape(-1, 3).copy()
