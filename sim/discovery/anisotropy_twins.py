"""The anisotropy ratio re-estimated on twins: anisotropic drapes laid where the captures were laid.

Why (docs/discovery.md "The anisotropy ratio's bias"): the anisotropy response curve
(:mod:`sim.discovery.response`) is measured on CENTRED drapes, but every real or generated capture lies off
centre by its re-laying error (the generator: 1 mm sd per axis, ~1.5 mm rms), and an offset weakens an
anisotropic drape's 2nd harmonic: re-draped with the same seeds and laying angles but centred, the seed-2032
table's anisotropy cases have 1.1-1.27 x the captures' c_2 (7 of 8; the 8th, c 39 mm at ratio 1.17, 1.0),
while the curve's interpolation and the base bending length are within a few % of the truth's. Fitted on the
centred curve, the ratio came out 5-18 % low.

So once anisotropy is the verdict, its ratio is fitted again (axis kept) on a local response measured at the
held-out units' measured placements: for each unit u (a capture, or a specimen) an anisotropic twin at the
fitted axis and two ratios bracketing the first estimate, and an isotropic twin with its grid at the same
angle (the pair: same seed, grid and placement, so the seed's own 2nd harmonic cancels). The response at
ratio r is the mean over units, weighted by their captures, of c_2(anisotropic) - c_2(isotropic), turned to
the axis' frame; between the references it is interpolated linearly in ln r from 0, as the centred curve is.
The verdict is not touched: this runs after the selection, on the cause it named.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np
from scipy.optimize import minimize_scalar

# ln-ratio references as multiples of the first estimate's ln ratio: the centred curve's estimate was low by
# x 0.73-0.97 in ln r on seed 2032 (and high by up to x 1.1 at soft c on seeds 2030-2031), so the bracket reaches
# further up than down
TWIN_T_FACTORS = (0.85, 1.4)
MAX_TWIN_RATIO = 8.0  # the largest reference ratio simulated (well inside the stencils' limit of 13.9)
# a fit beyond the larger reference reads an extrapolated response (fabric 10: 1.52 against references up to
# 1.33): one more pass of twins bracketing that estimate
TWIN_PASSES = 2


def unit_seed(seeds: Sequence[int], u: int) -> int:
    """Unit ``u``'s drape seed: ``seeds[u]`` for the first units, then new ones. A seed of its own per unit, not
    the profile twins' ``seeds[u % len(seeds)]``: each unit's pair is then another node arrangement, and the
    local response averages over as many as there are units (at soft c a drape's 2nd harmonic varies
    several-fold with its node arrangement, which the pairing cancels only in part)."""
    n = len(seeds)
    return int(seeds[u % n]) + 104729 * (u // n)


def twin_parameter_sets(base, placements: Sequence[complex], axis_deg: float, ratios: Sequence[float]) -> list:
    """ClothParams, unit-major: for each placement the isotropic twin with its grid at ``axis_deg``, then the
    anisotropic twins at ``ratios`` (warp at ``axis_deg``; the grid follows the warp, builder.parameter_row)."""
    from sim.discovery.response import at_placements

    iso = dataclasses.replace(base, bending_ratio=1.0, bending_axis_deg=0.0, grid_angle_deg=axis_deg)
    variants = [iso] + [dataclasses.replace(base, bending_ratio=float(r), bending_axis_deg=axis_deg) for r in ratios]
    per_variant = [at_placements(v, placements) for v in variants]
    return [per_variant[k][u] for u in range(len(placements)) for k in range(len(variants))]


def unit_responses(c2_twins: np.ndarray, axis_deg: float) -> np.ndarray:
    """(U, R, L) complex: each unit's c_2 change (anisotropic - isotropic twin) at each reference ratio, turned
    to the axis' frame. ``c2_twins``: (U, 1 + R, L) complex, the isotropic twin first; NaN where a drape failed."""
    return (c2_twins[:, 1:, :] - c2_twins[:, :1, :]) * np.exp(2j * math.radians(axis_deg))


def fit_ln_ratio(t_ref: np.ndarray, p2: np.ndarray, mean_c2: np.ndarray, axis_deg: float) -> float:
    """ln r minimising sum_levels |P_2(ln r) e^{-2iA} - mean_c2|^2 with the axis A fixed; P_2 piecewise linear
    in ln r through 0 and the references (extrapolated linearly past the last, up to 2 x its ln r)."""
    from sim.discovery.response import interpolate_curve

    target = np.asarray(mean_c2) * np.exp(2j * math.radians(axis_deg))  # into the axis' frame
    cost = lambda t: float(np.sum(np.abs(interpolate_curve(t_ref, p2, t) - target) ** 2))
    hi = 2.0 * float(np.max(t_ref))
    grid = np.linspace(0.0, hi, 401)
    k = int(np.argmin([cost(t) for t in grid]))
    lo_b, hi_b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    if hi_b <= lo_b:
        return float(grid[k])
    sol = minimize_scalar(cost, bounds=(lo_b, hi_b), method="bounded", options={"xatol": 1e-6})
    return float(sol.x) if sol.fun <= cost(grid[k]) else float(grid[k])


def twin_ratio_estimate(material_c2: np.ndarray, fold_sets: Sequence[np.ndarray], responses: np.ndarray,
                        t_ref: np.ndarray, axis_deg: float) -> dict:
    """The ratio fitted to the captures' material c_2 on the twins' local response, and its jackknife SE.

    ``material_c2``: (M, L) complex, the captures' 2nd harmonic with the placement's own removed (what the
    selection fitted, :attr:`sim.discovery.select.Selection.material`); ``fold_sets``: the held-out units'
    capture indices; ``responses``: (U, R, L) from :func:`unit_responses`; ``t_ref``: (R,) ln ratios.
    Units whose twins failed are left out of the response (and their captures out of the fit)."""
    from sim.discovery.select import jackknife

    ok = [u for u in range(len(fold_sets)) if np.all(np.isfinite(responses[u]))]
    if len(ok) < 3:
        return {"ratio": None, "reason": f"only {len(ok)} units' twins draped"}

    def estimate(units):
        w = np.array([len(fold_sets[u]) for u in units], dtype=float)
        p2 = np.tensordot(w / w.sum(), responses[units], axes=1)  # (R, L)
        caps = np.concatenate([fold_sets[u] for u in units])
        return fit_ln_ratio(t_ref, p2, material_c2[caps].mean(axis=0), axis_deg), p2

    t, p2 = estimate(ok)
    loo = [estimate([v for v in ok if v != u])[0] for u in ok]
    return {"ratio": math.exp(t), "ratio_se": jackknife([math.exp(x) for x in loo]),
            "reference_ratios": np.exp(t_ref).tolist(), "units": len(ok),
            "extrapolated": bool(t > float(np.max(t_ref)) * 1.001),
            "response_c2_mm": [[round(1000 * abs(v), 3) for v in row] for row in p2]}


def reestimate_ratio(selection, captures: Sequence[dict], groups, placements: np.ndarray, bending_length_m: float,
                     meta, levels, seeds: Sequence[int], settings) -> dict:
    """Simulate the twins around the selection's anisotropy verdict and re-fit its ratio (axis kept); returns
    :func:`twin_ratio_estimate`'s dict plus the first estimate, the drapes simulated and their CPU time.

    Where the fit lands beyond the larger reference (the response extrapolated), the twins are simulated once
    more around that estimate, up to :data:`TWIN_PASSES` passes; ``passes`` lists each pass's references and
    ratio, and ``extrapolated`` is the last pass's."""
    import time

    from sim.discovery.response import base_params, simulate_captures
    from sim.discovery.select import folds, locked_coefficients

    t0 = time.process_time()
    v = selection.verdict
    r0, axis = float(v["params"]["ratio"]), float(v["params"]["axis_deg"])
    fold_sets = folds(len(captures), groups)
    base = base_params(bending_length_m, meta)
    n_var = 1 + len(TWIN_T_FACTORS)
    drape_seeds = [unit_seed(seeds, u) for u in range(len(placements)) for _ in range(n_var)]
    passes, simulations, centre = [], 0, r0
    for _ in range(TWIN_PASSES):
        t_centre = max(math.log(centre), 0.02)
        t_ref = np.array([min(f * t_centre, math.log(MAX_TWIN_RATIO)) for f in TWIN_T_FACTORS])
        params = twin_parameter_sets(base, list(placements), axis, np.exp(t_ref))
        caps = simulate_captures(params, drape_seeds, levels, meta, settings)
        simulations += len(params)
        c2 = np.full((len(placements), n_var, len(levels)), np.nan, dtype=complex)
        for i, cap in enumerate(caps):
            if cap is not None:
                c2[i // n_var, i % n_var] = locked_coefficients([cap])[0, :, 1]
        est = twin_ratio_estimate(selection.material[:, :, 1], fold_sets, unit_responses(c2, axis), t_ref, axis)
        passes.append({"reference_ratios": np.exp(t_ref).tolist(), "ratio": est["ratio"],
                       "extrapolated": est.get("extrapolated", False)})
        # a new bracket only helps where the last one was extrapolated and the references can still grow
        if est["ratio"] is None or not est["extrapolated"] or t_ref[-1] >= math.log(MAX_TWIN_RATIO) - 1e-9:
            break
        centre = est["ratio"]
    return {**est, "first_estimate_ratio": r0, "axis_deg": axis, "simulations": simulations, "passes": passes,
            "cpu_seconds": time.process_time() - t0,
            "method": "anisotropic twins at the held-out units' measured placements (axis kept), paired with "
                      "isotropic twins of the same grid angle, seed and placement"}
