"""Is a residual pattern repeatable across captures (deterministic) or does it wander with the nodes (noise)?

For harmonic k of capture m, the k-fold angle theta_m = k * (peak angle - reference) = -arg(c_k) - k*ref
is a point on the circle. A pattern locked to the material (k = 2 against the warp axis: the doubled-angle
statistic of axial data) or to the placement (k = 1 in the pedestal frame) puts the theta_m together; a
pattern made by where the nodes fell spreads them uniformly. Two tests:

* the Rayleigh test of the angles alone (uniform against unimodal; Zar's p-value approximation), which is
  blind to the amplitudes, so a weak but steady phase still counts;
* Hotelling's one-sample T² on the complex coefficients (Re, Im): is their re-drape MEAN nonzero, given
  the capture-to-capture scatter. This is what a model must reproduce, and it weighs amplitude.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.discovery.residuals import harmonic_stack, to_material_frame

DEFAULT_ALPHA = 0.01


def rayleigh_test(angles: np.ndarray) -> tuple[float, float]:
    """(mean resultant length R̄, p-value) of the Rayleigh test of uniformity for ``angles`` (rad)."""
    theta = np.asarray(angles, dtype=float).ravel()
    n = len(theta)
    if n < 2:
        raise InputError("the Rayleigh test needs at least 2 captures")
    resultant = abs(np.exp(1j * theta).sum())
    rbar = resultant / n
    if n < _EXACT_BELOW:
        return float(rbar), _rayleigh_p_small(n, rbar)
    # Zar (1999) eq. 27.4: accurate to a few per cent of p for n >= 10
    p = math.exp(math.sqrt(1 + 4 * n + 4 * (n * n - resultant * resultant)) - (1 + 2 * n))
    return float(rbar), float(min(max(p, 0.0), 1.0))


_EXACT_BELOW = 10
_NULL_DRAWS = 40000
_null_cache: dict = {}


def _rayleigh_p_small(n: int, rbar: float) -> float:
    """P(R̄ >= rbar) for n uniform angles from a fixed-seed null sample: Zar's approximation is far too
    conservative for few captures (for n = 4 it never goes below 0.0076, even for identical angles)."""
    if n not in _null_cache:
        rng = np.random.default_rng(12345 + n)
        _null_cache[n] = np.sort(np.abs(np.exp(1j * rng.uniform(0, 2 * np.pi, (_NULL_DRAWS, n))).mean(axis=1)))
    null = _null_cache[n]
    count = len(null) - np.searchsorted(null, rbar - 1e-12)
    return float((count + 1) / (len(null) + 1))


def isotropic_mean_test(z: np.ndarray) -> tuple[float, float, float]:
    """Is the mean of M complex values non-zero, their scatter assumed isotropic? ``(F, p, per-axis sd)``.

    F = M |mean|^2 / (2 s^2), s^2 the pooled per-axis variance (2 (M - 1) degrees of freedom), F-distributed
    with (2, 2 (M - 1)) under a zero mean. Isotropic scatter is what random node positions and re-laying
    errors give (they prefer no direction); with few captures the test is far more powerful than
    Hotelling's T^2, which must estimate a full covariance, and than the Rayleigh test, which drops the
    amplitudes (a capture whose nodes happened to cancel the pattern has a random phase but a small weight).
    """
    from scipy.stats import f as f_dist

    z = np.asarray(z, dtype=complex).ravel()
    m = len(z)
    if m < 3:
        raise InputError(f"a test of a repeatable mean needs at least 3 captures, got {m}")
    mean = z.mean()
    s2 = float(np.sum(np.abs(z - mean) ** 2)) / (2 * (m - 1))
    if s2 == 0:
        return (math.inf, 0.0, 0.0) if abs(mean) > 0 else (0.0, 1.0, 0.0)
    stat = m * abs(mean) ** 2 / (2 * s2)
    return float(stat), float(f_dist.sf(stat, 2, 2 * (m - 1))), math.sqrt(s2)


def shaped_mean_test(z: np.ndarray, n_draws: int = 200_000, seed: int = 0) -> tuple[float, float, float]:
    """:func:`isotropic_mean_test`'s statistic, its p-value taken under Gaussian scatter of the SAMPLE's own
    shape instead of isotropic scatter (a parametric bootstrap): ``(F, p, noncircularity)``.

    Why: the isotropic F test is too liberal when the scatter is longer in one direction (stiff drapes whose
    nodes lock onto the mesh grid scatter their 2nd harmonic along a line: at 6 units and a true
    noncircularity of 0.6 / 0.95 it rejects 1.0 % / 2.3 % at a nominal 0.5 %; docs/discovery.md "The
    anisotropy test's null"). The statistic F = M |mean|^2 / (2 s^2) does not depend on the scatter's scale or
    orientation, only on its noncircularity kappa = (major - minor) / (major + minor) of the principal
    variances; with variances 1 +- kappa, M |mean|^2 = (1 + kappa) X1 + (1 - kappa) X2 and 2 (M - 1) s^2 =
    (1 + kappa) Y1 + (1 - kappa) Y2 (X chi-square 1, Y chi-square M - 1, all independent), drawn ``n_draws``
    times (fixed ``seed``: the p-value is reproducible) at the sample's kappa. Measured by Monte Carlo at
    M = 6 (tests/test_discover_stats.py): size 0.3-0.7 % at nominal 0.5 % for every true kappa from 0 to 1,
    where Hotelling's T^2 (exact, any covariance) keeps 0.5 % but has a third to a half of the power.
    """
    z = np.asarray(z, dtype=complex).ravel()
    m = len(z)
    stat, p_iso, _ = isotropic_mean_test(z)
    d = z - z.mean()
    den = float(np.sum(np.abs(d) ** 2))
    if den == 0:
        return stat, p_iso, 0.0
    kappa = min(float(abs(np.sum(d ** 2)) / den), 1.0)
    rng = np.random.default_rng(seed)
    x = rng.chisquare(1, (2, n_draws))
    y = rng.chisquare(m - 1, (2, n_draws))
    a, b = 1.0 + kappa, 1.0 - kappa
    null = (m - 1) * (a * x[0] + b * x[1]) / (a * y[0] + b * y[1])
    p = float((np.sum(null >= stat) + 1) / (n_draws + 1))
    return float(stat), p, kappa


def hotelling_mean_test(c: np.ndarray) -> tuple[float, float]:
    """(T², p-value) of Hotelling's test that the mean of the complex samples ``c`` (M,) is zero."""
    from scipy.stats import f as f_dist

    c = np.asarray(c, dtype=complex).ravel()
    n = len(c)
    if n < 3:
        raise InputError("the Hotelling test needs at least 3 captures")
    x = np.stack([c.real, c.imag], axis=1)
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False)
    # a degenerate scatter (identical captures) makes any nonzero mean infinitely significant
    cov = cov + np.eye(2) * 1e-12 * max(np.trace(cov), 1e-30)
    t2 = float(n * mean @ np.linalg.solve(cov, mean))
    fstat = (n - 2) / (2.0 * (n - 1)) * t2
    return t2, float(f_dist.sf(fstat, 2, n - 2))


def phase_locking(c: np.ndarray, k: int, reference_rad: float = 0.0, alpha: float = DEFAULT_ALPHA) -> dict:
    """Locking of harmonic ``k`` with per-capture coefficients ``c`` (M,) against an angle ``reference_rad``.

    Returns the Rayleigh and Hotelling statistics, the mean peak direction (deg, relative to the
    reference, in [0, 360/k)), the amplitude of the mean and the rms amplitude (m), and ``locked``: both
    tests significant at ``alpha`` where Hotelling applies (M >= 3), the Rayleigh test alone otherwise.
    """
    c = np.asarray(c, dtype=complex).ravel() * np.exp(1j * k * reference_rad)
    theta = np.mod(-np.angle(c), 2 * np.pi)
    rbar, p_r = rayleigh_test(theta)
    mean_dir = np.angle(np.exp(1j * theta).sum())
    t2, p_h = hotelling_mean_test(c) if len(c) >= 3 else (float("nan"), float("nan"))
    locked = p_r < alpha and (len(c) < 3 or p_h < alpha)
    return {"harmonic": k, "captures": int(len(c)), "rayleigh_rbar": rbar, "rayleigh_p": p_r,
            "hotelling_t2": t2, "hotelling_p": p_h,
            "mean_direction_deg": float(np.degrees(np.mod(mean_dir, 2 * np.pi)) / k),
            "mean_amplitude_m": float(abs(c.mean())), "rms_amplitude_m": float(np.sqrt(np.mean(np.abs(c) ** 2))),
            "locked": bool(locked), "alpha": alpha}


def level_sum(c: np.ndarray) -> np.ndarray:
    """Per-capture sum over levels (M, L, n) -> (M, n): levels of one drape share a locked pattern's phase,
    and summing weights the levels by their amplitude."""
    return np.asarray(c).sum(axis=1)


def locking_table(captures: Sequence[dict], warp_angle_deg: float = 0.0, harmonics: Sequence[int] = (1, 2, 3, 4),
                  alpha: float = DEFAULT_ALPHA, order: int | None = None) -> dict:
    """Phase locking of each harmonic across the captures of one fabric.

    k = 1 is tested in the pedestal frame (placement), k = 2 against the declared warp axis (material),
    the others in the pedestal frame (a locked k >= 3 is neither cause of the catalogue: a candidate for
    'unexplained'). Also reports, per harmonic, how many levels are locked on their own.
    """
    order = max(max(harmonics), order or 0)
    _, c = harmonic_stack(captures, order)
    warp = math.radians(warp_angle_deg)
    out = {}
    for k in harmonics:
        ref = warp if k == 2 else 0.0
        summed = phase_locking(level_sum(c)[:, k - 1], k, ref, alpha)
        per_level = [phase_locking(c[:, li, k - 1], k, ref, alpha) for li in range(c.shape[1])]
        summed["reference"] = "warp axis" if k == 2 else "pedestal frame"
        summed["levels_locked"] = int(sum(p["locked"] for p in per_level))
        summed["levels"] = len(per_level)
        out[str(k)] = summed
    return out


def residual_locking(measured: Sequence[dict], predicted_mean: np.ndarray, k: int, reference_rad: float = 0.0,
                     alpha: float = DEFAULT_ALPHA, order: int | None = None) -> dict:
    """Locking of the residual of harmonic k after a model's prediction ``predicted_mean`` (L,) complex (in
    the pedestal frame): is a repeatable pattern left that the model does not explain?"""
    _, c = harmonic_stack(measured, max(k, order or 0))
    resid = c[:, :, k - 1] - np.asarray(predicted_mean)[None, :]
    return phase_locking(resid.sum(axis=1), k, reference_rad, alpha)


def material_frame_captures(c: np.ndarray, warp_angle_deg: float) -> np.ndarray:
    """Convenience: ``c`` (M, L, n) rotated so that the declared warp lies along +x."""
    return to_material_frame(c, math.radians(warp_angle_deg))
