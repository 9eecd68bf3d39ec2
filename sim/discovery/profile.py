"""Causes that move no locked harmonic: ``nonlinear_bending`` and ``bias_shear_softness``, fitted jointly with
the bending length on the drape's PROFILE.

Neither cause breaks the drape's symmetry, so neither has a phase-locked 1st or 2nd harmonic; what they
change is the shape of the drape over the levels. Measured by simulation (docs/discovery.md, "Profile
causes"): softening (M = B k / (1 + s c k)) lowers the mean radius like a shorter bending length does, but
it also lowers the node harmonics' amplitude, which a shorter bending length hardly moves at c = 13 mm;
soft bias shear pulls the top level (5 mm below the rim, which the bending length hardly moves) inwards and
changes the mean-radius profile's slope down the levels. So the profile of one capture is the feature
vector

    x = [mean radius a0/2 per level (L)]   (m)   (the free harmonics' rms is measured but left out: see
                                                  :data:`USE_FREE_RMS`)

and a profile model predicts it from the bending length (ln c: ``g``) and the cause's magnitude ``m``
(softening s; 1 - shear_ratio), both through simulation with common random numbers:

    x(g, m) = X_c(g) + D(m),

X_c the isotropic drape's profile interpolated linearly in ln c between simulated bending lengths, D(m)
the cause's paired profile change at the base bending length, interpolated linearly in m from D(0) = 0.
The null ("the bending length alone") fits g only. Both are compared held out (one capture or specimen at
a time) in units of the per-feature noise (capture-to-capture sd, floored), with the AIC-type penalty.
Significant when the penalised gain is >= ``MIN_GAIN`` and the per-capture residuals of the null point
along the cause's profile change (orthogonal to the bending length's): a one-sided t-test of their mean
projection whose variance adds the response simulations' own seed scatter to the capture scatter, so a
simulated curve that is off by its seed noise is not taken for a cause.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim.discovery.residuals import harmonic_stack

# references of each profile cause: magnitude m and the ClothParams change that makes it
SOFTENINGS = (0.7, 2.0)  # softening s
SHEAR_SOFTNESS = (0.5, 0.85)  # m = 1 - shear_ratio (shear_ratio 0.5, 0.15)
# Noise floor per feature: a feature is a whole section's MEAN radius, so the scanner's per-vertex noise
# (0.3 mm, synthetic.VERTEX_NOISE_M) averages down over the section's points. A level of a 10 mm mesh is cut
# at ~80-140 edge crossings (perimeter 0.6-0.7 m); neighbouring crossings share vertices, so ~40 are taken as
# independent (conservative; denser real scans have more). The first floor, 0.3 mm per feature, capped
# the top level's weight exactly where soft bias shear shows (development shear 0.1 at c 14 mm: projection
# test p 6.6e-3 with it, 1.3e-5 without; no new false alarm on 19 non-shear development cases).
SECTION_INDEPENDENT_POINTS = 40
FEATURE_FLOOR_M = 0.0003 / math.sqrt(SECTION_INDEPENDENT_POINTS)
PROFILE_CAUSES = ("nonlinear_bending", "bias_shear_softness")


def reference_changes(cause: str) -> list[dict]:
    """The ClothParams fields of each reference of ``cause`` (in magnitude order)."""
    if cause == "nonlinear_bending":
        return [{"softening": s} for s in SOFTENINGS]
    if cause == "bias_shear_softness":
        return [{"shear_ratio": 1.0 - m} for m in SHEAR_SOFTNESS]
    raise ValueError(f"{cause} is not a profile cause")


def reference_magnitudes(cause: str) -> np.ndarray:
    return np.asarray(SOFTENINGS if cause == "nonlinear_bending" else SHEAR_SOFTNESS, dtype=float)


def magnitude_to_params(cause: str, m: float) -> dict:
    """DESIGN §5 parameters of the cause at magnitude ``m``."""
    return {"softening": float(m)} if cause == "nonlinear_bending" else {"shear_ratio": float(1.0 - m)}


# The free harmonics' rms (k >= 3) per level is appended to the mean radius (eighth session): at equal mean
# radius a softened drape's node harmonics are 0.3-1.6 mm weaker (c = 13 mm), which tells softening from a
# shorter bending length and from bias shear. The first try (before twins) was dropped: the rms also moves
# with where the nodes lock onto each capture's placement error and with the node-count mix of the few
# response seeds (development none case 15, c 24.5 mm: a false cause, p 0.004). With twins at each unit's
# measured placement it was tried again (seventh session, docs/discovery.md "Free-harmonic rms, tried
# again": shear 1/8 -> 3/8 on a paired rerun of 21 seed-2030 cases, no false cause on 12 none cases) and is
# on since the eighth, with the base-misfit rule (:func:`base_misfit_test`) that keeps a model gap the rms
# no longer lets a profile cause absorb (real fabric 06) from being called `none`.
USE_FREE_RMS = True


def profile_features(captures: Sequence[dict], free_rms: bool | None = None) -> np.ndarray:
    """(M, L) mean radius a0/2 per level (m); with the free rms (``free_rms``, default
    :data:`USE_FREE_RMS`), (M, 2L) with the rms amplitude of harmonics k >= 3 per level appended."""
    h, c = harmonic_stack(list(captures), None)
    if not (USE_FREE_RMS if free_rms is None else free_rms):
        return h
    free = np.sqrt(0.5 * np.sum(np.abs(c[:, :, 2:]) ** 2, axis=2))
    return np.concatenate([h, free], axis=1)


def _lerp(xs: np.ndarray, ys: np.ndarray, x: float) -> np.ndarray:
    """Piecewise linear through (xs, ys) (xs increasing), linear extrapolation from the end segments."""
    j = int(np.clip(np.searchsorted(xs, x) - 1, 0, len(xs) - 2))
    f = (x - xs[j]) / (xs[j + 1] - xs[j])
    return ys[j] + f * (ys[j + 1] - ys[j])


# ln c offsets from the base at which each cause's references are simulated. Both causes are first fitted
# by a SHORTER isotropic bending length (softening: dev case c 19.8 mm, s 1.77 -> 14.3 mm; shear softness:
# x 0.78-0.89 at shear_ratio 0.15-0.35, x 0.65, the refinement's bound, at 0.10), so the truth lies above the
# base and each cause gets a second row at e^0.3 x base. Shear had only the base row until the sixth session:
# dev shear 0.1 at c 14 mm (base 9.0 mm) was fitted at 0.36 at c 12.6 mm, its references far from the truth.
PROFILE_G_STEPS = {"nonlinear_bending": (0.0, 0.3), "bias_shear_softness": (0.0, 0.3)}


@dataclass
class ProfileCurves:
    """The simulated profiles: the isotropic drape over ln c, and each cause's change over its magnitude at
    two bending lengths (the base and e^0.3 x base: a softened or shear-soft drape is fitted by a SHORTER
    isotropic bending length, so the truth lies above the base).

    Each simulated point is a set of K TWINS, one per held-out unit (capture, or specimen), each laid at its
    unit's measured placement offset (:mod:`sim.discovery.placement`): a centred drape is symmetric, so its
    nodes and its mean radius do not move with the seed, while a re-laid capture's do move with its placement
    (measured, development none case seed 3/0, c 13.5 mm: 6 captures' mean radius 0.4-1.7 mm below centred
    drapes at the true bending length, their twins' within 0.07 mm, capture minus twin scatter 0.1-0.4 mm
    against 0.2-0.65 mm without twins). Without placements (sections-only input) K = 1: the mean of centred
    drapes of several seeds, shared by every unit."""

    ln_c: np.ndarray  # (C,) increasing
    x_c: np.ndarray  # (C, K, F) profile of the isotropic twins ((C, F) is taken as K = 1)
    base_ln_c: float  # the bending length the cause changes were simulated at
    seed_var: np.ndarray  # (F,) variance over seeds of one centred drape's features (used only when K = 1)
    n_seeds: int
    causes: dict  # cause -> (magnitudes (R,), ln c of the reference rows (G,), changes (G, R, K, F))
    # (n_seeds, F) the centred base drapes' features seed by seed (K = 1 only): their scatter along a test
    # direction (a node-count change moves every level together)
    seed_features: np.ndarray | None = None

    def __post_init__(self):
        self.x_c = np.asarray(self.x_c, dtype=float)
        if self.x_c.ndim == 2:
            self.x_c = self.x_c[:, None, :]
        for cause, (mags, gs, d) in list(self.causes.items()):
            d = np.asarray(d, dtype=float)
            self.causes[cause] = (np.asarray(mags, dtype=float), np.asarray(gs, dtype=float),
                                  d[:, :, None, :] if d.ndim == 3 else d)

    @property
    def paired(self) -> bool:
        """Twins per unit (True) or one shared centred profile (False)."""
        return self.x_c.shape[1] > 1

    def twins(self, n_units: int) -> np.ndarray:
        """Twin index of each held-out unit."""
        k = self.x_c.shape[1]
        if k not in (1, n_units):
            raise ValueError(f"{k} simulated twins for {n_units} held-out units")
        return np.arange(n_units) if k > 1 else np.zeros(n_units, dtype=int)

    def base(self, g: float) -> np.ndarray:
        """(K, F) the isotropic twins' profiles at ln c = g."""
        return _lerp(self.ln_c, self.x_c, g)

    def interpolation_error(self) -> np.ndarray:
        """(F,) how far the isotropic profile is from linear in ln c between simulated bending lengths: half
        the largest miss of an interior point by the line through its neighbours (twins averaged). Stiff
        drapes are nearly deterministic, so this model error is what an extra parameter could fit."""
        x = self.x_c.mean(axis=1)
        if len(self.ln_c) < 3:
            return np.zeros(x.shape[1])
        miss = [np.abs(x[k] - _lerp(self.ln_c[[k - 1, k + 1]], x[[k - 1, k + 1]], self.ln_c[k]))
                for k in range(1, len(self.ln_c) - 1)]
        return 0.5 * np.max(miss, axis=0)

    def change(self, cause: str, m: float, g: float | None = None) -> np.ndarray:
        """(K, F) the cause's profile change at magnitude m and bending length ln c = g: linear in m from 0
        at each simulated bending length, then linear in g between them (extrapolated past them)."""
        mags, gs, d = self.causes[cause]
        xs = np.concatenate([[0.0], mags])
        rows = [_lerp(xs, np.concatenate([np.zeros((1,) + d.shape[2:]), d[k]]), m) for k in range(len(gs))]
        if len(gs) == 1 or g is None:
            return rows[0]
        return _lerp(np.asarray(gs), np.array(rows), g)

    def to_dict(self) -> dict:
        return {"bending_lengths_m": np.exp(self.ln_c).tolist(), "base_bending_length_m": math.exp(self.base_ln_c),
                "features": "mean radius per level" + (", then rms of harmonics >= 3 per level" if USE_FREE_RMS else ""),
                "twins": int(self.x_c.shape[1]),
                "twins_what": ("one drape per held-out unit at its measured placement offset" if self.paired
                               else "mean of centred drapes (no placements measured)"),
                "profile_mm": (1000 * self.x_c.mean(axis=1)).round(3).tolist(),
                "changes_mm": {k: {"magnitudes": v[0].tolist(), "bending_lengths_m": np.exp(v[1]).tolist(),
                                   "change": (1000 * v[2].mean(axis=2)).round(3).tolist()}
                               for k, v in self.causes.items()}}


def _twin_features(caps: list, paired: bool) -> np.ndarray | None:
    """(K, F) features of one simulated point: the twins in order (a failed twin takes the mean of the
    others), or, unpaired, the mean over the seeds as K = 1. None when every drape failed."""
    ok = [x for x in caps if x is not None]
    if not ok:
        return None
    f_ok = profile_features(ok)
    if not paired:
        return f_ok.mean(axis=0)[None]
    mean = f_ok.mean(axis=0)
    it = iter(f_ok)
    return np.array([next(it) if x is not None else mean for x in caps])


def build_curves(c_groups: Sequence[tuple[float, list]], base_c: float, base_caps: list,
                 cause_groups: dict, paired: bool = False) -> ProfileCurves:
    """Curves from simulated capture dicts: ``c_groups`` [(bending length, captures)] of isotropic drapes,
    ``cause_groups`` {cause: [(ln c offset, magnitude, captures)]}. ``paired``: every list holds the twins of
    the held-out units in order (same placements); else every list is the same seeds (None where a drape
    failed), averaged. ``base_caps``: the centred base drapes by seed (their seed scatter, unpaired only).
    Each cause change is taken twin by twin against the isotropic twins at its own bending length (which
    must be in ``c_groups``)."""
    by_c = {}
    for c, caps in c_groups:
        f = _twin_features(caps, paired)
        if f is not None:
            by_c[round(math.log(c), 6)] = f
    ln_c = np.array(sorted(by_c))
    x_c = np.array([by_c[k] for k in ln_c])
    base_ok = [x for x in base_caps if x is not None]
    fb = profile_features(base_ok) if base_ok else np.zeros((0, x_c.shape[2]))
    seed_var = fb.var(axis=0, ddof=1) if len(base_ok) > 1 else np.zeros(x_c.shape[2])
    g0 = math.log(base_c)
    causes = {}
    for cause, refs in cause_groups.items():
        offsets = sorted({dg for dg, _, _ in refs})
        mags = sorted({m for _, m, _ in refs})
        table, ok_offsets = [], []
        for dg in offsets:
            iso = by_c.get(round(g0 + dg, 6))
            row = []
            for m in mags:
                f = next((_twin_features(caps, paired) for d, mm, caps in refs if d == dg and mm == m), None)
                ch = f - iso if f is not None and iso is not None else None
                if ch is not None and paired:
                    # the cause's change, twin minus twin, is averaged over the twins: the placement is taken
                    # out by the isotropic twin, and one twin's change is one drape's difference, whose node
                    # noise made the held-out unit's prediction worse than the null's (development softening
                    # 1.70 at c 14.4 mm: held-out gain -0.62 with each twin's own change, +0.29 with the mean)
                    ch = np.broadcast_to(ch.mean(axis=0, keepdims=True), ch.shape).copy()
                row.append(ch)
            if all(r is not None for r in row):
                table.append(row)
                ok_offsets.append(g0 + dg)
        if table:
            causes[cause] = (np.asarray(mags), np.asarray(ok_offsets), np.asarray(table))
    return ProfileCurves(ln_c, x_c, g0, seed_var, len(base_ok), causes, seed_features=None if paired else fb)


G_SPAN = 0.6  # how far (in ln c) from the base the joint fit may move the bending length


def _grids(curves: ProfileCurves, cause: str | None):
    """The fit's grid: g (ln c) around the base, m from 0 to 1.5 x the largest reference (shear softness at
    most 0.98), and the model's twin profiles on it, (G, M, K, F); cached on the curves."""
    cache = curves.__dict__.setdefault("_grid_cache", {})
    if cause not in cache:
        gs = curves.base_ln_c + np.linspace(-G_SPAN, G_SPAN, 241)
        base = np.array([curves.base(g) for g in gs])  # (G, K, F)
        if cause is None:
            ms = np.array([0.0])
            model = base[:, None]
        else:
            top = 1.5 * float(curves.causes[cause][0].max())
            ms = np.linspace(0.0, min(top, 0.98) if cause == "bias_shear_softness" else top, 61)
            mags, g_ref, d = curves.causes[cause]
            xs = np.concatenate([[0.0], mags])
            rows = np.array([[_lerp(xs, np.concatenate([np.zeros((1,) + d.shape[2:]), d[k]]), m) for m in ms]
                             for k in range(len(g_ref))])  # (Gref, M, K, F)
            if len(g_ref) == 1:
                change = np.broadcast_to(rows[0][None], (len(gs),) + rows.shape[1:])
            else:
                change = np.array([_lerp(np.asarray(g_ref), rows, g) for g in gs])
            model = base[:, None] + change
        cache[cause] = (gs, ms, model)
    return cache[cause]


def fit_profile(curves: ProfileCurves, target: np.ndarray, weights: np.ndarray, cause: str | None,
                twins: np.ndarray | None = None) -> dict:
    """Weighted least squares of ``target`` (F,), the mean of some units' features, over g (and the cause's
    magnitude m >= 0), on a grid; the model is the mean of those units' ``twins`` (all twins when None)."""
    gs, ms, model = _grids(curves, cause)
    pred = model.mean(axis=2) if twins is None else model[:, :, np.asarray(twins)].mean(axis=2)  # (G, M, F)
    cost = np.sum(((pred - target) * weights) ** 2, axis=2)  # (G, M)
    k, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    best = {"g": float(gs[k]), "m": float(ms[j]), "cost": float(cost[k, j])}
    # polish off the grid (the parabola through the neighbouring grid costs, each direction): a grid step in
    # ln c (0.005) moves the profile by ~0.2 mm, as much as the residual noise once twins take the placement
    # scatter out, and one grid point chosen for every held-out fold is a shared error that the projection
    # test would take for a cause (a null test set named causes on 2 of 10 before)
    g = best["g"] + _vertex(cost[:, j], k) * (gs[1] - gs[0])
    m = best["m"] + (_vertex(cost[k, :], j) * (ms[1] - ms[0]) if len(ms) > 1 else 0.0)
    fit = {"g": float(g), "m": float(min(max(m, 0.0), ms[-1]))}
    c = float(np.sum(((predict(curves, fit, cause, twins).mean(axis=0) - target) * weights) ** 2))
    return {**fit, "cost": c} if c < best["cost"] else best


def fit_at_edge(curves: ProfileCurves, cause: str, fit: dict) -> tuple[bool, bool]:
    """(at the grid's edge, bending length past every simulated one) for a joint fit of ``cause``: the edge
    is within one grid step of the ln c span (+-G_SPAN about the base) or of the magnitude's top."""
    gs, ms, _ = _grids(curves, cause)
    step_g, step_m = gs[1] - gs[0], ms[1] - ms[0]
    edge = bool(fit["g"] <= gs[0] + step_g or fit["g"] >= gs[-1] - step_g or fit["m"] >= ms[-1] - step_m)
    beyond = bool(fit["g"] < curves.ln_c.min() - 1e-9 or fit["g"] > curves.ln_c.max() + 1e-9)
    return edge, beyond


def _vertex(cost: np.ndarray, k: int) -> float:
    """Offset (in grid steps, within +-1) of the vertex of the parabola through cost[k-1], cost[k], cost[k+1]."""
    if k == 0 or k == len(cost) - 1:
        return 0.0
    cm, c0, cp = cost[k - 1], cost[k], cost[k + 1]
    den = cm - 2.0 * c0 + cp
    return float(np.clip(0.5 * (cm - cp) / den, -1.0, 1.0)) if den > 0 else 0.0


def predict(curves: ProfileCurves, fit: dict, cause: str | None, twins: np.ndarray | None = None) -> np.ndarray:
    """(len(twins), F) the twins' predicted profiles (all twins when None)."""
    x = curves.base(fit["g"]) + (curves.change(cause, fit["m"], fit["g"]) if cause is not None else 0.0)
    return x if twins is None else x[np.asarray(twins)]


def feature_weights(x: np.ndarray, fold_sets: Sequence[np.ndarray], model_error: np.ndarray | float = 0.0,
                    reference: np.ndarray | None = None) -> np.ndarray:
    """1 / per-feature noise: the scatter of the held-out units (specimen means where grouped) about their
    ``reference`` (their twins, (units, F); none: about their mean), the model's own interpolation error
    and a floor, in quadrature."""
    units = np.array([x[f].mean(axis=0) for f in fold_sets])
    if reference is not None:
        units = units - reference
    sd = units.std(axis=0, ddof=1) if len(units) > 1 else np.zeros(x.shape[1])
    return 1.0 / np.sqrt(sd ** 2 + np.asarray(model_error) ** 2 + FEATURE_FLOOR_M ** 2)


def _var_along(features: np.ndarray | None, direction: np.ndarray) -> float:
    """Variance (ddof 1) of the rows of ``features`` (N, F) projected on ``direction`` (F,)."""
    if features is None or len(features) < 2:
        return 0.0
    return float(np.var(features @ direction, ddof=1))


def _projection_test(curves: ProfileCurves, x: np.ndarray, proj: np.ndarray, dirs: list, w: np.ndarray,
                     model_error: np.ndarray, n_units: int) -> tuple[float, float]:
    """(p, z) of the one-sided t test that the held-out projections ``proj`` (one per unit, each on a
    direction ``dirs`` fitted without that unit) have a positive mean. The variance adds what the simulated
    curves share between the units: the interpolation error along the mean direction (a systematic miss,
    same sign for every unit) and, for one shared centred curve (no twins), its seed noise."""
    from scipy.stats import t as student_t

    if not dirs:
        return 1.0, 0.0
    u = np.mean(dirs, axis=0)
    along = u * w
    if curves.paired:
        # each unit is compared with its own twin: the twins' simulation noise is in the units' scatter
        # already (proj), nothing shared is left but the interpolation error
        var_sim = 0.0
    else:
        # one shared curve, the mean of n_seeds centred drapes (and the paired change: two such means): its
        # seed noise along u, the larger of the response drapes' and the captures' own (3 stiff drapes that
        # fell into the same node count say ~0)
        var_seed = _var_along(curves.seed_features, along) if curves.seed_features is not None \
            and len(curves.seed_features) > 1 else float(np.sum((along * np.sqrt(curves.seed_var)) ** 2))
        var_seed = max(var_seed, _var_along(x, along))
        var_sim = 2.0 * var_seed / max(curves.n_seeds, 1)
    var_sim += float(np.sum(u * model_error * w) ** 2)
    var = float(proj.var(ddof=1)) / n_units + var_sim
    z = float(proj.mean()) / math.sqrt(var) if var > 0 else 0.0
    return float(student_t.sf(z, n_units - 1)), z


def mean_radius_curves(curves: ProfileCurves, n_levels: int) -> ProfileCurves:
    """The curves cut to their first ``n_levels`` features, the mean radius per level (a run with
    :data:`USE_FREE_RMS` appends the free-harmonic rms after them): the same drapes, the base model's own
    observable."""
    if curves.x_c.shape[2] == n_levels:
        return curves
    causes = {k: (m, g, tab[..., :n_levels]) for k, (m, g, tab) in curves.causes.items()}
    return dataclasses.replace(curves, x_c=curves.x_c[..., :n_levels], seed_var=curves.seed_var[:n_levels],
                               causes=causes, seed_features=None if curves.seed_features is None
                               else curves.seed_features[:, :n_levels])


def base_misfit_test(captures: Sequence[dict], curves: ProfileCurves, fold_sets: Sequence[np.ndarray],
                     min_gain: float, alpha: float) -> dict:
    """Does the base model (the isotropic drape at the bending length alone) miss the captures' MEAN RADIUS
    per level by more than the capture-to-capture noise, and repeatably? The test behind "`none` only when
    the base model is already within the noise" (issue 5): where it is significant and no cause of the
    catalogue is, the verdict is ``unexplained``, not ``none`` (real fabric 06: every isotropic drape misses
    its mean radius by 2-3 mm rms against 0.3-0.7 mm specimen scatter).

    The same two-part rule as a cause's, with the cause replaced by a free per-level offset (L parameters)
    on top of the bending length: held out one unit (capture, or specimen) at a time, the bending length is
    fitted to the other units (each against its placement twin where there are twins) and their mean
    residual r per level is the offset. Significant when (1) the offset's penalised held-out gain
    (E x (1 + 2 L / n)) over the bending length alone is >= ``min_gain``, and (2) the held-out unit's own
    residual, projected on r (weighted by the per-feature noise; r fitted without it, so unbiased under
    the null), has a positive mean across units: one-sided t test at ``alpha`` with the curves'
    interpolation error (and, without twins, their seed noise) in the variance, as the profile causes'.
    One projection per unit, so correlated levels (a placement or a node count moves them together) do
    not count several times, which a chi-square over the levels would do. Mean radius only: the free-
    harmonic rms (:data:`USE_FREE_RMS`) is where real drapes' nodes differ from simulated ones, and the
    bending length, the base model's one parameter, is fitted to the mean radius."""
    x, _ = harmonic_stack(list(captures), None)  # (M, L) mean radius per level
    m_caps, n_levels = x.shape
    cur = mean_radius_curves(curves, n_levels)
    n_units = len(fold_sets)
    twin_of_unit = cur.twins(n_units)
    model_error = cur.interpolation_error()
    units = np.array([x[f].mean(axis=0) for f in fold_sets])
    ref = predict(cur, {"g": cur.base_ln_c, "m": 0.0}, None, twin_of_unit) if cur.paired else None
    w = feature_weights(x, fold_sets, model_error, ref)
    e0, e1, e0_m2 = np.empty(m_caps), np.empty(m_caps), np.empty(m_caps)
    proj, dirs, offsets = [], [], []
    for u, f in enumerate(fold_sets):
        train_units = np.delete(np.arange(n_units), u)
        tw = twin_of_unit[train_units]
        p0 = fit_profile(cur, np.delete(x, f, axis=0).mean(axis=0), w, None, tw)
        r = (units[train_units] - predict(cur, p0, None, tw)).mean(axis=0)  # the training units' mean misfit
        pred0 = predict(cur, p0, None, twin_of_unit[[u]])[0]
        e0[f] = np.sum(((x[f] - pred0[None]) * w) ** 2, axis=1)
        e1[f] = np.sum(((x[f] - pred0[None] - r[None]) * w) ** 2, axis=1)
        e0_m2[f] = np.mean((x[f] - pred0[None]) ** 2, axis=1)
        offsets.append(r)
        d = r * w
        n = float(np.linalg.norm(d))
        if n > 0:
            proj.append(float(((units[u] - pred0) * w) @ (d / n)))
            dirs.append(d / n)
    proj = np.asarray(proj)
    p, z = _projection_test(cur, x, proj, dirs, w, model_error, n_units)
    penalty = 1.0 + 2.0 * n_levels / (m_caps * n_levels)
    gain = 1.0 - e1.sum() / e0.sum() if e0.sum() > 0 else 0.0
    gain_pen = 1.0 - penalty * e1.sum() / e0.sum() if e0.sum() > 0 else 0.0
    return {"features": "mean radius per level", "held_out_rms_mm": 1000 * math.sqrt(float(e0_m2.mean())),
            # the per-level noise the misfit is measured against: the units' scatter about their twins, the
            # curves' interpolation error and the floor, in quadrature (rms over the levels)
            "noise_rms_mm": 1000 * math.sqrt(float(np.mean(1.0 / w ** 2))),
            "held_out_error": float(e0.mean()), "held_out_error_with_offset": float(e1.mean()),
            "offset_mm": (1000 * np.mean(offsets, axis=0)).round(3).tolist(),
            "gain": gain, "gain_penalised": gain_pen, "p_value": p, "z": z, "alpha": alpha, "min_gain": min_gain,
            "test": "held-out free per-level offset of the mean radius against the bending length alone: "
                    "penalised gain, and one-sided t test of the held-out residuals projected on the offset "
                    "fitted without them",
            "significant": bool(gain_pen >= min_gain and p < alpha)}


def profile_candidates(captures: Sequence[dict], curves: ProfileCurves, fold_sets: Sequence[np.ndarray],
                       min_gain: float, alpha: float) -> tuple[dict, list[dict]]:
    """The null (bending length alone) and one candidate per profile cause, held out fold by fold; unit u
    of ``fold_sets`` is compared with twin u of the curves (or with the shared profile when unpaired)."""
    from sim.discovery.select import jackknife

    # the captures' features as the curves were simulated: 2 L with the free rms, L without (curves built or
    # recorded with the mean radius only)
    n_levels = len(captures[0]["levels"])
    x = profile_features(captures, free_rms=curves.x_c.shape[2] == 2 * n_levels)
    m_caps, n_feat = x.shape
    n_units = len(fold_sets)
    twin_of_unit = curves.twins(n_units)
    model_error = curves.interpolation_error()
    units = np.array([x[f].mean(axis=0) for f in fold_sets])
    ref = predict(curves, {"g": curves.base_ln_c, "m": 0.0}, None, twin_of_unit) if curves.paired else None
    w = feature_weights(x, fold_sets, model_error, ref)
    n_obs = m_caps * n_feat

    def held_out(cause):
        """Held-out errors, the fold fits, and each held-out unit's null residual projected on the direction
        (cause's prediction - null's prediction) fitted WITHOUT that unit: under the null its mean is 0, so
        the test of a positive mean is not biased by the direction having been chosen to fit the data."""
        e = np.empty(m_caps)
        e_m2 = np.empty(m_caps)  # the same, unweighted: mean square over the features (m^2)
        fits, proj, dirs = [], [], []
        for u, f in enumerate(fold_sets):
            train_units = np.delete(np.arange(n_units), u)
            train = np.delete(x, f, axis=0).mean(axis=0)
            tw = twin_of_unit[train_units]
            p = fit_profile(curves, train, w, cause, tw)
            here = twin_of_unit[[u]]
            pred = predict(curves, p, cause, here)[0]
            e[f] = np.sum(((x[f] - pred[None]) * w) ** 2, axis=1)
            e_m2[f] = np.mean((x[f] - pred[None]) ** 2, axis=1)
            fits.append(p)
            if cause is not None:
                p0 = fit_profile(curves, train, w, None, tw)
                pred0 = predict(curves, p0, None, here)[0]
                d = (pred - pred0) * w
                n = float(np.linalg.norm(d))
                proj.append(float(((units[u] - pred0) * w) @ (d / n)) if n > 0 else 0.0)
                if n > 0:
                    dirs.append(d / n)
        return e, fits, np.asarray(proj), dirs, e_m2

    e0, fits0, _, _, e0_m2 = held_out(None)
    full0 = fit_profile(curves, x.mean(axis=0), w, None, twin_of_unit)
    null = {"bending_length_m": math.exp(full0["g"]), "held_out_error": float(e0.mean()),
            "rms_radial_mm": 1000 * math.sqrt(float(e0_m2.mean())),
            "bending_length_se_m": jackknife([math.exp(p["g"]) for p in fits0]),
            "twins": bool(curves.paired),
            "what": "profile (mean radius per level) fitted by the bending length alone",
            # is the base model within the noise? (the `none` verdict needs it: select.select)
            "misfit_test": base_misfit_test(captures, curves, fold_sets, min_gain, alpha)}
    out = []
    for cause in PROFILE_CAUSES:
        if cause not in curves.causes:
            continue
        e, fits, proj, dirs, e_m2 = held_out(cause)
        full = fit_profile(curves, x.mean(axis=0), w, cause, twin_of_unit)
        penalty = 1.0 + 2.0 * 1 / n_obs
        gain = 1.0 - e.sum() / e0.sum() if e0.sum() > 0 else 0.0
        gain_pen = 1.0 - penalty * e.sum() / e0.sum() if e0.sum() > 0 else 0.0
        mags = curves.causes[cause][0]
        edge, beyond = fit_at_edge(curves, cause, full)
        p_sig, z = _projection_test(curves, x, proj, dirs, w, model_error, n_units)
        params = magnitude_to_params(cause, full["m"])
        name = next(iter(params))
        se = jackknife([magnitude_to_params(cause, p["m"])[name] for p in fits])
        out.append({"cause": cause, "method": "profile (joint fit with the bending length)", "params": params,
                    "params_se": {name: se}, "bending_length_m": math.exp(full["g"]),
                    "bending_length_se_m": jackknife([math.exp(p["g"]) for p in fits]),
                    "held_out_error": float(e.mean()),
                    # held-out rms misfit of the mean radius per level (mm): the profile's, not harmonics 1-2
                    "rms_radial_mm": 1000 * math.sqrt(float(e_m2.mean())),
                    "gain": gain, "gain_penalised": gain_pen,
                    "signature_p": p_sig, "signature_z": z,
                    "signature_test": "one-sided t test of the held-out null residuals projected on the cause's "
                                      "change fitted without them" +
                                      ("; units against their placement twins" if curves.paired else
                                       "; capture + simulation seed variance"),
                    "extrapolated": bool(full["m"] > float(mags.max())),
                    "at_grid_edge": edge, "bending_length_extrapolated": beyond,
                    # a fit that runs to the grid's edge, or past every simulated reference in magnitude AND
                    # bending length, is the profile family absorbing a shape no simulated drape has (real
                    # fabric 06: softening 2.60 at c 38 mm = e^0.6 x base): significant, but not a finding
                    "nameable": not (edge or (beyond and full["m"] > float(mags.max()))),
                    "significant": bool(gain_pen >= min_gain and p_sig < alpha and full["m"] > 0), "n_params": 1})
    return null, out
