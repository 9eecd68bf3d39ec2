"""Which cause explains the captures: leave-one-capture-out prediction of the locked harmonics.

What is compared: the 1st and 2nd harmonics of every level, in the pedestal frame, the part of the drape
that a deterministic cause fixes (placement: k = 1, material axes: k = 2). The free harmonics carry the
nodes, whose angular position is random; they are the same for every candidate here and stay out of the
comparison (their amplitudes are the base fit's business).

Each model is fitted to the re-drape MEAN of all captures but one and predicts the held-out capture; the
held-out error of capture j is E_j = mean over levels of ½ sum_k |c_jk - prediction_k|² (its radial
mean square error by Parseval). Models:

* ``base``: the isotropic centred model, prediction 0 (exact by symmetry, :mod:`sim.discovery.response`);
* one per evaluated cause, through its simulated response;
* ``repeatable``: the free per-level mean (4 real numbers per level): the floor set by capture-to-capture
  noise, and the test of an ``unexplained`` residual.

Significance rule (both): (1) the held-out gain 1 - sum E_cand / sum E_base, after the parameter
penalty (E_cand x (1 + 2 p / n), n real observations: an AIC-type correction), is at least ``MIN_GAIN``;
(2) the cause's signature repeats: its parameter estimated from each capture alone (the projection of the
capture's locked harmonics on the cause's response, a complex number whose phase is the axis or the
offset direction) is phase-locked across captures, Rayleigh test at ``ALPHA`` / (number of candidates)
(Bonferroni). Reported as well: the candidate's share of the held-out gain of the free repeatable
pattern (well below 1 where the simulated profile over the levels differs from the measured one: the
lower levels of an off-centre drape depend on where its nodes lock), and a one-sided paired t-test of the per-capture improvements is reported as well; it is
not required, because one capture whose nodes fell unluckily (a simulated anisotropic drape's 2nd harmonic
varies several-fold with its node arrangement) sinks it with few captures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from scanner_io.errors import InputError
from sim.discovery.catalogue import CAUSES
from sim.discovery.repeatability import isotropic_mean_test, rayleigh_test, shaped_mean_test
from sim.discovery.residuals import harmonic_stack

MIN_GAIN = 0.05
ALPHA = 0.01
# the projection (signature) tests' p-value under the projections' own scatter shape (a parametric bootstrap,
# repeatability.shaped_mean_test) instead of isotropic scatter, which stiff drapes' 2nd harmonic does not have.
# Off: it holds its size for Gaussian scatter of any shape, but the scatter measured on development nulls is
# often bimodal (discrete node arrangements), where it helps little, and it cost a soft 1.30 anisotropy
# (docs/discovery.md "The anisotropy test's null", ninth session)
SHAPED_SIGNATURE_TEST = False
# anisotropy needs its units' mean projection at least this many times the isotropic twins' rms projection (the
# lattice's own node-arrangement modes; isotropic_mode_ratio). 1 is the modes' bound, 1.5 adds the 6-twin rms's
# ~30 % sampling error; set with the seed-2035 none false alarms (ratios 0.78-1.36) and weak true cases (1.66-1.71)
# in view (benchmarks/results/discover_aniso_twins_null.jsonl). 0: off.
ISO_MODE_FLOOR = 1.5


def locked_coefficients(captures: Sequence[dict]) -> np.ndarray:
    """(M, L, 2) complex: c_1 and c_2 of every level, pedestal frame."""
    _, c = harmonic_stack(captures, 2)
    return c[:, :, :2]


@dataclass
class Model:
    """A candidate: ``fit(mean (L, 2)) -> params``, ``predict(params) -> (L, 2)``, ``n_params`` real numbers."""

    name: str
    n_params: int
    fit: Callable[[np.ndarray], dict]
    predict: Callable[[dict], np.ndarray]
    # (one capture's (L, 2), the full-data fit) -> that capture's signature: a complex number whose phase is
    # the cause's direction seen in that capture alone
    project: Callable[[np.ndarray, dict], complex] | None = None


def base_model(n_levels: int) -> Model:
    return Model("none", 0, lambda mean: {}, lambda p: np.zeros((n_levels, 2), dtype=complex))


def repeatable_model() -> Model:
    return Model("repeatable", -1, lambda mean: {"mean": mean}, lambda p: p["mean"])


def _fit_polar(residual, v0: complex, scale: float) -> complex:
    """Least squares over a complex parameter v (magnitude and phase), from ``v0``."""
    if abs(v0) == 0:
        return v0

    def resid(x):
        d = residual(complex(x[0], x[1]))
        return np.concatenate([d.real.ravel(), d.imag.ravel()]) * 1000.0

    sol = least_squares(resid, [v0.real, v0.imag], x_scale=[scale, scale])
    return complex(sol.x[0], sol.x[1])


N_POLISHED_STARTS = 3  # grid starts refined by least squares (the projection start always is)


def _best_starts(starts: list, cost: Callable[[complex], float]) -> list:
    """The first start (the projection) and the :data:`N_POLISHED_STARTS` - 1 grid starts of lowest cost: a
    least-squares run from every grid point costs ~6x the time for the same optimum (the grid is there to
    find the right basin, which its cheapest points do)."""
    rest = sorted((x for x in starts[1:] if abs(x) > 0), key=cost)
    return [starts[0]] + rest[:N_POLISHED_STARTS - 1]


def anisotropy_model(t_ref: np.ndarray, p2: np.ndarray) -> Model:
    """c_2 = P_2(t) e^{-2iA} with v = t e^{-2iA}, t = ln r (response curve of :mod:`sim.discovery.response`)."""
    from sim.discovery.response import interpolate_curve

    t_ref, p2 = np.asarray(t_ref, dtype=float), np.asarray(p2, dtype=complex)
    mid = p2[len(p2) // 2]
    norm = float(np.sum(np.abs(mid) ** 2))
    if norm <= 0:
        raise InputError("the anisotropy response is zero; the simulated drape did not respond to the ratio")

    def c2(v):
        t = abs(v)
        return interpolate_curve(t_ref, p2, t) * (v / t) if t > 0 else np.zeros(p2.shape[1], dtype=complex)

    def fit(mean):
        v0 = complex(np.vdot(mid, mean[:, 1]) / norm) * t_ref[len(p2) // 2]
        # the profile changes shape with magnitude: start from the projection and from a grid of magnitudes
        # and axes, keep the best
        starts = _best_starts([v0] + [t * np.exp(-2j * math.radians(a)) for t in t_ref for a in range(0, 180, 30)],
                              lambda v: float(np.sum(np.abs(c2(v) - mean[:, 1]) ** 2)))
        best = None
        for s0 in starts:
            if abs(s0) == 0:
                continue
            v = _fit_polar(lambda v: c2(v) - mean[:, 1], s0, max(abs(s0), 0.05))
            cost = float(np.sum(np.abs(c2(v) - mean[:, 1]) ** 2))
            if best is None or cost < best[0]:
                best = (cost, v)
        v = best[1] if best else 0j
        return {"ratio": math.exp(abs(v)), "axis_deg": (-math.degrees(np.angle(v)) / 2.0) % 180.0, "v": v}

    def predict(p):
        out = np.zeros((p2.shape[1], 2), dtype=complex)
        out[:, 1] = c2(p["v"])
        return out

    def project(c, full):
        # the profile shape at the fitted magnitude (not its phase, which would bias the test towards locking)
        prof = interpolate_curve(t_ref, p2, abs(full["v"])) if abs(full["v"]) > 0 else mid
        return complex(np.vdot(prof, c[:, 1]))

    return Model("bending_anisotropy", 2, fit, predict, project)


def offset_model(d_ref: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> Model:
    """c_1 = P_1(d) e^{-i alpha}, c_2 = P_2(d) e^{-2i alpha}, w = d e^{-i alpha} = dx - i dy (m)."""
    from sim.discovery.response import interpolate_curve

    d_ref = np.asarray(d_ref, dtype=float)
    p1, p2 = np.asarray(p1, dtype=complex), np.asarray(p2, dtype=complex)
    mid = p1[len(p1) // 2]
    norm = float(np.sum(np.abs(mid) ** 2))
    if norm <= 0:
        raise InputError("the offset response is zero; the simulated drape did not respond to the offset")

    def predict_w(w):
        d = abs(w)
        if d == 0:
            return np.zeros((p1.shape[1], 2), dtype=complex)
        e = w / d
        return np.stack([interpolate_curve(d_ref, p1, d) * e, interpolate_curve(d_ref, p2, d) * e * e], axis=1)

    def fit(mean):
        w0 = complex(np.vdot(mid, mean[:, 0]) / norm) * d_ref[len(p1) // 2]
        best = None
        # the c_1 profile changes shape (even sign, down the levels) with the magnitude: start from the
        # projection and from a grid of magnitudes and directions, keep the best
        starts = _best_starts([w0] + [d * np.exp(1j * math.radians(a)) for d in d_ref for a in range(0, 360, 45)],
                              lambda w: float(np.sum(np.abs(predict_w(w) - mean) ** 2)))
        for s0 in starts:
            if abs(s0) == 0:
                continue
            w = _fit_polar(lambda w: predict_w(w) - mean, s0, max(abs(s0), 1e-4))
            cost = float(np.sum(np.abs(predict_w(w) - mean) ** 2))
            if best is None or cost < best[0]:
                best = (cost, w)
        w = best[1] if best else 0j
        return {"dx_mm": 1000 * w.real, "dy_mm": -1000 * w.imag, "w": w}

    def project(c, full):
        prof = interpolate_curve(d_ref, p1, abs(full["w"])) if abs(full["w"]) > 0 else mid
        return complex(np.vdot(prof, c[:, 0]))

    return Model("off_centre", 2, fit, lambda p: predict_w(p["w"]), project)


def folds(m: int, groups: Sequence | None = None) -> list[np.ndarray]:
    """Index sets held out together: one capture each, or, where captures are grouped (re-drapes of one
    specimen share its cut and are not independent), one group each."""
    if groups is None:
        return [np.array([j]) for j in range(m)]
    g = np.asarray(groups)
    if len(g) != m:
        raise InputError(f"{len(g)} specimen labels for {m} captures")
    return [np.flatnonzero(g == label) for label in dict.fromkeys(g.tolist())]


def group_means(x: np.ndarray, fold_sets: list[np.ndarray]) -> np.ndarray:
    """Mean of ``x`` (M, ...) over each fold: the independent units of the across-capture tests."""
    return np.array([x[f].mean(axis=0) for f in fold_sets])


def held_out_errors(c: np.ndarray, model: Model, groups: Sequence | None = None) -> tuple[np.ndarray, list[dict]]:
    """Per-capture held-out mean square radial error (m²) and the parameters fitted without each capture
    (without each group of captures where ``groups`` is given)."""
    m = c.shape[0]
    fold_sets = folds(m, groups)
    if len(fold_sets) < 3:
        raise InputError(f"discovery needs at least 3 captures (re-drapes) to tell a repeatable pattern from noise; "
                         f"got {len(fold_sets)}" + (" specimens" if groups is not None else ""))
    errors, fits = np.empty(m), []
    for f in fold_sets:
        train = np.delete(c, f, axis=0).mean(axis=0)
        p = model.fit(train)
        d = c[f] - model.predict(p)[None]
        errors[f] = np.mean(0.5 * np.sum(np.abs(d) ** 2, axis=2), axis=1)
        fits.append(p)
    return errors, fits


def paired_p(base: np.ndarray, cand: np.ndarray) -> float:
    """One-sided paired t-test p-value that ``cand`` has smaller errors than ``base``."""
    from scipy.stats import t

    d = base - cand
    n = len(d)
    sd = float(np.std(d, ddof=1))
    if sd == 0:
        return 0.0 if d.mean() > 0 else 1.0
    return float(t.sf(d.mean() / (sd / math.sqrt(n)), n - 1))


def jackknife(values: Sequence[float]) -> float:
    """Jackknife standard error from leave-one-out estimates."""
    v = np.asarray(values, dtype=float)
    n = len(v)
    return float(math.sqrt((n - 1) / n * np.sum((v - v.mean()) ** 2)))


def _axial_jackknife_deg(axes_deg: Sequence[float]) -> float:
    """Jackknife SE of an axis (period 180 deg): unwrap around the circular mean of the doubled angles."""
    a = np.radians(np.asarray(axes_deg)) * 2
    mean = np.angle(np.exp(1j * a).mean())
    return jackknife(np.degrees(np.angle(np.exp(1j * (a - mean)))) / 2.0)


def _any_locked(c: np.ndarray) -> bool:  # c: (units, L, 2)
    """Is the 1st or the 2nd harmonic phase-locked across captures at any level (Rayleigh, Bonferroni over
    levels and the two harmonics)? Per level, because a locked profile may change sign down the levels."""
    n = c.shape[1] * 2
    return any(rayleigh_test(np.angle(c[:, li, k]))[1] < ALPHA / n for k in (0, 1) for li in range(c.shape[1]))


@dataclass
class Selection:
    baseline: dict
    candidates: list
    verdict: dict
    repeatable: dict
    rule: dict = field(default_factory=dict)
    # (M, L, 2) complex: the locked harmonics the locked causes were fitted on (c_2 corrected for the placement
    # where placements are known): what a later re-estimate of a cause's parameter fits (pipeline)
    material: np.ndarray | None = None


def placement_candidate(w: np.ndarray, c: np.ndarray, offset: Model | None, e_base: np.ndarray,
                        alpha: float, groups: Sequence | None = None) -> dict:
    """The ``off_centre`` candidate from the per-capture placement offsets ``w`` (M,) complex, m, measured on
    the meshes (:mod:`sim.discovery.placement`, no simulation).

    Held out one capture at a time: the systematic offset is the mean of the other captures' offsets; it
    predicts the held-out capture's offset (base: 0). Gain after the AIC-type penalty (2 parameters, 2 M real
    observations) >= ``MIN_GAIN`` and the F test of a non-zero mean offset (isotropic scatter) at ``alpha``
    make it significant. Where the offset response ``offset`` is given, the same held-out offsets also
    predict the locked harmonics through it (``harmonics_gain``, reported and used to rank causes).
    """
    from sim.discovery.placement import mean_offset_test

    m = len(w)
    fold_sets = folds(m, groups)
    loo = np.empty(m, dtype=complex)
    for f in fold_sets:
        loo[f] = np.delete(w, f).mean()
    loo_fold = np.array([loo[f[0]] for f in fold_sets])
    e0 = np.abs(w) ** 2
    e1 = np.abs(w - loo) ** 2
    penalty = 1.0 + 2.0 * 2 / (2 * m)
    gain = 1.0 - e1.sum() / e0.sum() if e0.sum() > 0 else 0.0
    gain_pen = 1.0 - penalty * e1.sum() / e0.sum() if e0.sum() > 0 else 0.0
    stat, p_mean, sd = mean_offset_test(group_means(w, fold_sets))
    mean = complex(w.mean())
    params = {"dx_mm": 1000 * mean.real, "dy_mm": 1000 * mean.imag}
    se = {"dx_mm": 1000 * jackknife(loo_fold.real), "dy_mm": 1000 * jackknife(loo_fold.imag)}
    out = {"cause": "off_centre", "params": params, "params_se": se, "method": "placement (hanging-area moment)",
           "placement_rms_mm": 1000 * math.sqrt(e1.mean()), "placement_base_rms_mm": 1000 * math.sqrt(e0.mean()),
           "placement_scatter_sd_mm": 1000 * sd, "placement_f": stat,
           "gain": gain, "gain_penalised": gain_pen, "p_value": paired_p(e0, e1),
           "signature_rayleigh_rbar": abs(np.exp(1j * np.angle(w)).mean()), "signature_p": p_mean,
           "signature_test": "F test of a non-zero mean placement offset",
           "significant": bool(gain_pen >= MIN_GAIN and p_mean < alpha), "n_params": 2,
           "_full": {"w": mean.conjugate(), "dx_mm": params["dx_mm"], "dy_mm": params["dy_mm"]}}
    # what the placement locks in place: the repeatable 1st harmonic (no other cause of the catalogue has one;
    # anisotropy is 2-fold symmetric), predicted held out by the other captures' mean. Its held-out error
    # reduction ranks off_centre against the other causes on the same observable as theirs.
    e_c1 = np.empty(m)
    for f in fold_sets:
        pred = np.zeros(c.shape[1:], dtype=complex)
        pred[:, 0] = np.delete(c[:, :, 0], f, axis=0).mean(axis=0)
        e_c1[f] = np.mean(0.5 * np.sum(np.abs(c[f] - pred[None]) ** 2, axis=2), axis=1)
    out["held_out_reduction_mm2"] = 1e6 * float((e_base - e_c1).mean())
    if offset is not None:
        # the response model's w is dx - i dy (its phase convention, see offset_model)
        e_h = np.array([0.5 * np.sum(np.abs(c[j] - offset.predict({"w": loo[j].conjugate()})) ** 2, axis=1).mean()
                        for j in range(m)])
        out["rms_radial_mm"] = 1000 * math.sqrt(e_h.mean())
        out["harmonics_gain"] = 1.0 - e_h.sum() / e_base.sum() if e_base.sum() > 0 else 0.0
    return out


def correct_for_placement(c: np.ndarray, w: np.ndarray, offset: Model) -> np.ndarray:
    """The captures' locked harmonics with each capture's own placement effect on c_2 removed (through the
    offset response at its measured offset): what is left of c_2 is the material's."""
    out = c.copy()
    for j in range(len(w)):
        out[j, :, 1] -= offset.predict({"w": complex(w[j]).conjugate()})[:, 1]
    return out


def isotropic_mode_ratio(units: np.ndarray, twin_c2: np.ndarray, c: np.ndarray, model: Model, full: dict,
                         fold_sets: list[np.ndarray]) -> float:
    """|mean of the units' projections| over the rms of the isotropic twins' projections on the same response.

    An isotropic drape on the square lattice locks its nodes in one of a few arrangements, each with a small
    2nd harmonic of amplitude A along one line (docs/discovery.md, "How often a `none` case gets a cause"); six
    captures that all lock the same way have a mean projection of about A, which the F test takes for a
    material-locked c_2. The twins (isotropic drapes of the base model at each unit's measured placement, their
    own seeds) show the same arrangements, so their rms projection estimates A: under that null the ratio is at
    most about 1, with the 6-twin rms's sampling error (~30 %) on top."""
    twins = np.zeros_like(c)
    twins[:, :, 1] = twin_c2
    t = group_means(np.array([model.project(cj, full) for cj in twins]), fold_sets)
    rms_t = float(np.sqrt(np.mean(np.abs(t) ** 2)))
    return float(abs(np.mean(units)) / rms_t) if rms_t > 0 else math.inf


def named_verdict(named: dict, significant: Sequence[dict]) -> dict:
    """The verdict that names candidate ``named``, with the other significant candidates beside it."""
    return {"cause": named["cause"], "params": named["params"], "params_se": named["params_se"],
            "gain": named["gain"], "also_significant": [x["cause"] for x in significant if x is not named]}


def attribute_misfit(misfit_test: dict, candidates: Sequence[dict]) -> dict | None:
    """The profile cause that explains a significant base misfit, or None (the verdict is then `unexplained`).

    Once :func:`sim.discovery.profile.base_misfit_test` has shown that the base model misses the profile
    repeatably (at the profile family's per-test alpha), which cause it is, is a choice between models of an
    established effect, made on held-out error: a one-parameter catalogue cause is preferred to the free
    per-level offset (L parameters) when its penalised held-out gain is at least the offset's and at least
    MIN_GAIN, its fit lies inside the simulated references (``nameable``) and its magnitude is not neutral.
    Its own signature test, a second detection of the same effect at the Bonferroni-split alpha, is not
    asked again (seed-2033 cases 13 and 18: shear gains 0.99 and 0.97 against the offset's 0.88 and 0.90, p
    0.0105 and 0.0104 against 0.005, were `unexplained`)."""
    def explains(x: dict) -> bool:
        neutral = CAUSES[x["cause"]].neutral()
        return (x.get("method", "").startswith("profile") and x.get("nameable", True)
                and x["gain_penalised"] >= max(MIN_GAIN, misfit_test["gain_penalised"])
                and any(x["params"][k] != v for k, v in neutral.items()))

    return max((x for x in candidates if explains(x)), key=lambda x: x["gain_penalised"], default=None)


def select(captures: Sequence[dict], models: Sequence[Model], placements: np.ndarray | None = None,
           groups: Sequence | None = None, profile: Callable | None = None,
           placement_c2: np.ndarray | None = None) -> Selection:
    """Compare ``models`` against the base on held-out captures; returns the DESIGN §5 pieces.

    With ``placements`` (per-capture offsets measured on the meshes), ``off_centre`` is judged on them
    (:func:`placement_candidate`) instead of through its simulated response, and the other causes see the
    2nd harmonics corrected for each capture's placement (:func:`correct_for_placement`). With ``groups``
    (specimen labels), whole specimens are held out and the across-capture tests run on specimen means.
    With ``profile`` ((fold sets, alpha) -> (null, candidates), :func:`sim.discovery.profile.profile_candidates`),
    the causes that move no locked harmonic are judged on the drape's profile, as a second family: each
    family is tested at ``ALPHA`` (Bonferroni inside it), and a profile cause is named only when no locked
    cause is significant (a locked harmonic is the more specific evidence; an anisotropic or off-centre
    drape's profile is only roughly the isotropic one's).
    With ``placement_c2`` ((M, L) complex: the 2nd harmonic that each capture's placement alone makes, read
    off an isotropic twin draped at its measured offset) and the placement test significant, that is what is removed before the material's
    anisotropy is fitted, instead of the offset response interpolated at the offset: the response is the
    mean of 3 centred-seed drapes moved along x, whose nodes lock differently from a capture's at a large
    offset, and its c_2 misses the capture's by more than an anisotropy's (seed-2027 cases 7 and 22, offsets
    7.6 and 4.5 mm, were named anisotropy with the off_centre placement test significant).
    """
    c = locked_coefficients(captures)
    m, n_levels = c.shape[0], c.shape[1]
    n_obs = m * n_levels * 4
    fold_sets = folds(m, groups)
    e_base, _ = held_out_errors(c, base_model(n_levels), groups)
    e_rep, _ = held_out_errors(c, repeatable_model(), groups)
    bonferroni = ALPHA / max(len(models), 1)

    def judge(errors, n_params, e_ref=e_base):
        penalty = 1.0 + 2.0 * n_params / n_obs
        gain = 1.0 - errors.sum() / e_ref.sum() if e_ref.sum() > 0 else 0.0
        gain_pen = 1.0 - penalty * errors.sum() / e_ref.sum() if e_ref.sum() > 0 else 0.0
        return gain, gain_pen, paired_p(e_ref, errors)

    rep_gain, rep_pen, rep_p = judge(e_rep, 4 * n_levels)
    candidates = []
    offset = next((x for x in models if x.name == "off_centre"), None)
    c_material, e_base_material = c, e_base
    if placements is not None:
        placements = np.asarray(placements, dtype=complex)
        if len(placements) != m:
            raise InputError(f"{len(placements)} placement offsets for {m} captures")
        candidates.append(placement_candidate(placements, c, offset, e_base, bonferroni, groups))
        # the twins' c_2 is one drape's, with its node noise: subtracted where the placement is not significantly
        # off it only adds noise (development anisotropy 1.30, c 14.8 mm: p 0.0004 -> 0.15), so it is used
        # only where the placement test says the sample lies off centre
        if placement_c2 is not None and candidates[-1]["significant"]:
            c_material = c.copy()
            c_material[:, :, 1] -= np.asarray(placement_c2, dtype=complex)
            e_base_material, _ = held_out_errors(c_material, base_model(n_levels), groups)
        elif offset is not None:
            c_material = correct_for_placement(c, placements, offset)
            e_base_material, _ = held_out_errors(c_material, base_model(n_levels), groups)
    for model in models:
        if placements is not None and model.name == "off_centre":
            continue
        cm, eb = (c_material, e_base_material) if placements is not None else (c, e_base)
        e, fits = held_out_errors(cm, model, groups)
        full = model.fit(cm.mean(axis=0))
        gain, gain_pen, p = judge(e, model.n_params, eb)
        share = gain / rep_gain if rep_gain > 0 else 0.0
        if model.project:
            proj = np.array([model.project(cj, full) for cj in cm])
            rbar = rayleigh_test(np.angle(proj))[0]
            units = group_means(proj, fold_sets)
            p_iso = isotropic_mean_test(units)[1]
            # the p-value under scatter of the units' own shape, not assumed isotropic (repeatability.shaped_mean_test)
            _, p_shaped, kappa = shaped_mean_test(units)
            p_lock = p_shaped if SHAPED_SIGNATURE_TEST else p_iso
        else:
            rbar, p_lock, p_iso, kappa = 0.0, 1.0, 1.0, 0.0
        significant = bool(gain_pen >= MIN_GAIN and p_lock < bonferroni)
        mode_ratio = None
        if model.project and model.name == "bending_anisotropy" and placement_c2 is not None and ISO_MODE_FLOOR:
            mode_ratio = isotropic_mode_ratio(units, placement_c2, cm, model, full, fold_sets)
            significant = significant and mode_ratio >= ISO_MODE_FLOOR
        params = {k: float(v) for k, v in full.items() if isinstance(v, float)}
        unc = {}
        for k in params:
            vals = [f[k] for f in fits]
            unc[k] = _axial_jackknife_deg(vals) if k == "axis_deg" else jackknife(vals)
        candidates.append({"cause": model.name, "params": params, "params_se": unc,
                           "rms_radial_mm": 1000 * math.sqrt(e.mean()), "gain": gain, "gain_penalised": gain_pen,
                           "held_out_reduction_mm2": 1e6 * float((eb - e).mean()),
                           "p_value": p, "signature_rayleigh_rbar": rbar, "signature_p": p_lock,
                           "signature_test": ("F statistic of a non-zero mean projection, p under Gaussian scatter of "
                                              "the projections' own shape" if SHAPED_SIGNATURE_TEST else
                                              "F test of a non-zero mean projection (isotropic scatter)"),
                           "signature_p_isotropic": p_iso, "signature_noncircularity": kappa,
                           "share_of_repeatable": share, "isotropic_mode_ratio": mode_ratio, "significant": significant,
                           "n_params": model.n_params, "_full": full})
    significant = [x for x in candidates if x["significant"]]
    # rank on one observable: how much of the held-out locked-harmonic error (mm^2) each cause removes (the
    # placement candidate's own gain is on its offsets, so its gains are not comparable with the others')
    best = max(significant, key=lambda x: x["held_out_reduction_mm2"], default=None)
    profile_null = None
    unnameable = []
    if profile is not None:
        profile_null, prof = profile(fold_sets, ALPHA / 2)
        candidates.extend(prof)
        prof_sig = [x for x in prof if x["significant"]]
        significant += prof_sig
        if best is None:  # the profile family: ranked by its own held-out gain (both causes have 1 parameter)
            # only fits inside the simulated references may be named (profile.fit_at_edge)
            best = max((x for x in prof_sig if x.get("nameable", True)), key=lambda x: x["gain_penalised"],
                       default=None)
            unnameable = [x["cause"] for x in prof_sig if not x.get("nameable", True)] if best is None else []
    repeatable = {"rms_radial_mm": 1000 * math.sqrt(e_rep.mean()), "gain": rep_gain, "gain_penalised": rep_pen,
                  "p_value": rep_p,
                  "significant": bool(rep_pen >= MIN_GAIN and _any_locked(group_means(c, fold_sets)))}
    if best is not None:
        verdict = named_verdict(best, significant)
    elif profile is not None and unnameable:
        verdict = {"cause": "unexplained", "params": {}, "gain": 0.0, "profile_significant": unnameable,
                   "note": "the drape's profile differs significantly from the base model's, but the profile "
                           "causes fit it only at the edge of their grid or past every simulated reference: "
                           "a shape that no simulated cause has"}
    elif repeatable["significant"]:
        verdict = {"cause": "unexplained", "params": {}, "gain": rep_gain,
                   "note": "the 1st/2nd harmonics repeat across captures, but no cause of the catalogue predicts them"}
    elif profile_null is not None and profile_null.get("misfit_test", {}).get("significant") and (
            attributed := attribute_misfit(profile_null["misfit_test"], candidates)) is not None:
        verdict = {**named_verdict(attributed, significant), "base_misfit": True, "attributed_to_misfit": True,
                   "note": f"the base model misses the mean radius per level repeatably (p "
                           f"{profile_null['misfit_test']['p_value']:.1g}); {attributed['cause']} explains that "
                           f"misfit better held out (penalised gain {attributed['gain_penalised']:.2f}) than a free "
                           f"per-level offset ({profile_null['misfit_test']['gain_penalised']:.2f})"}
    elif profile_null is not None and profile_null.get("misfit_test", {}).get("significant"):
        # `none` says the base model is within the noise; a significant, repeatable misfit of the mean radius
        # that no cause fits is a model gap (real fabric 06), not nothing (profile.base_misfit_test)
        mt = profile_null["misfit_test"]
        verdict = {"cause": "unexplained", "params": {}, "gain": mt["gain"], "base_misfit": True,
                   "note": f"the base model misses the mean radius per level by {mt['held_out_rms_mm']:.2f} mm rms "
                           f"held out, against {mt['noise_rms_mm']:.2f} mm capture-to-capture noise (repeatable: "
                           f"p {mt['p_value']:.1g}), and no cause of the catalogue fits it"}
    else:
        verdict = {"cause": "none", "params": {}, "gain": 0.0}
    baseline = {"rms_radial_mm": 1000 * math.sqrt(e_base.mean()),
                "noise_rms_radial_mm": 1000 * math.sqrt(e_rep.mean()),
                "rms_radial_mm_per_capture": (1000 * np.sqrt(e_base)).tolist(), "captures": m,
                "levels": n_levels, "held_out_units": len(fold_sets),
                "compared": "harmonics 1 and 2 of every level, held out one "
                            + ("specimen (all its re-drapes)" if groups is not None else "capture") + " at a time"}
    rule = {"min_gain": MIN_GAIN, "alpha": ALPHA, "bonferroni_alpha": bonferroni,
            "penalty": "E x (1 + 2 p / n)", "n_observations": n_obs}
    if profile_null is not None:
        baseline["profile"] = profile_null
        rule["profile_family"] = {"alpha": ALPHA, "bonferroni_alpha": ALPHA / 2,
                                  "order": "a profile cause is named only when no locked cause is significant"}
        rule["none_needs"] = ("the base model within the noise: no significant held-out misfit of the mean radius "
                              "per level (profile.base_misfit_test, gain >= min_gain and p < the profile family's "
                              "per-test alpha); else `unexplained`, unless a profile cause explains that misfit")
        rule["misfit_attribution"] = ("with a significant base misfit and no other cause named, the nameable profile "
                                      "cause whose penalised held-out gain is largest and at least the free per-level "
                                      "offset's (and min_gain) is named (select.attribute_misfit)")
    return Selection(baseline, candidates, verdict, repeatable, rule,
                     material=c_material if placements is not None else c)
