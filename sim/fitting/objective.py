"""Shape differences between a measured and a simulated drape, from per-level Fourier coefficients.

A level is described as in ``workbench measure`` (DESIGN §5): ``a = [a0, a1, ..., an]`` and
``b = [0, b1, ..., bn]`` in metres, with R(phi) = a0/2 + sum_i a_i cos(i phi) + b_i sin(i phi).

Three variants are offered, all summed over levels:

* :func:`fourier_difference` is the paper's Eq. 9, phase-sensitive.
* :func:`rotation_aligned_difference` is Eq. 9 after the best rigid rotation (and optionally reflection) of
  the simulated drape, because a real drape puts its nodes at random angles. Harmonics listed in
  ``locked`` keep their phase: the first harmonic is tied to the pedestal centre (an off-centre sample) and
  the second to the warp axis (bending anisotropy), so they carry physics that a rotation must not erase.
* :func:`amplitude_difference` compares harmonic amplitudes only, a lower bound of the aligned difference.

Internally a level is the complex vector ``c_i = a_i - 1j*b_i`` (i >= 1), so that R(phi) = a0/2 +
Re(sum_i c_i exp(1j*i*phi)), and rotating the drape by theta (R(phi) -> R(phi - theta)) multiplies c_i by
exp(-1j*i*theta).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError

_ROTATION_GRID = 720  # coarse search over theta before the parabolic refinement: 0.5 degree steps


def level_coefficients(levels: Sequence[dict], order: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stack levels into ``(half_a0 (L,), c (L, n))`` with ``c[:, i-1] = a_i - 1j*b_i``.

    Levels of different order are padded with zeros (a missing harmonic has zero amplitude) or cut to
    ``order`` when given.
    """
    if len(levels) == 0:
        raise InputError("no levels to compare: the drape has no usable cross-sections")
    n = order if order is not None else max(len(level["a"]) - 1 for level in levels)
    half_a0 = np.empty(len(levels))
    c = np.zeros((len(levels), n), dtype=complex)
    for k, level in enumerate(levels):
        a = np.asarray(level["a"], dtype=float)
        b = np.asarray(level["b"], dtype=float)
        if a.shape != b.shape or a.ndim != 1 or len(a) < 1:
            raise InputError(f"level {k}: Fourier coefficients a and b must be 1-D arrays of equal length")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise InputError(f"level {k} (z = {level.get('z_m')}) has non-finite Fourier coefficients")
        half_a0[k] = a[0] / 2.0
        m = min(n, len(a) - 1)
        c[k, :m] = a[1 : m + 1] - 1j * b[1 : m + 1]
    return half_a0, c


def _check_matching(measured: Sequence[dict], simulated: Sequence[dict]) -> None:
    if len(measured) != len(simulated):
        raise InputError(f"measured drape has {len(measured)} levels but the simulated one {len(simulated)}; "
                         "slice the simulation at the measured levels")
    for m, s in zip(measured, simulated):
        if "z_m" in m and "z_m" in s and abs(float(m["z_m"]) - float(s["z_m"])) > 1e-6:
            raise InputError(f"levels differ in height: measured z = {m['z_m']} m, simulated z = {s['z_m']} m")


def _paired(measured, simulated, order):
    _check_matching(measured, simulated)
    if order is None:
        order = min(max(len(l["a"]) for l in measured), max(len(l["a"]) for l in simulated)) - 1
    hm, cm = level_coefficients(measured, order)
    hs, cs = level_coefficients(simulated, order)
    return hm, cm, hs, cs


def fourier_difference(measured: Sequence[dict], simulated: Sequence[dict], order: int | None = None) -> float:
    """Eq. 9 of the paper, summed over levels (m²): phase-sensitive squared coefficient difference."""
    hm, cm, hs, cs = _paired(measured, simulated, order)
    return float(np.sum((hm - hs) ** 2) + np.sum(np.abs(cm - cs) ** 2))


def amplitude_difference(measured: Sequence[dict], simulated: Sequence[dict], order: int | None = None) -> float:
    """Rotation- and reflection-invariant: squared difference of a0/2 and of each harmonic's amplitude (m²)."""
    hm, cm, hs, cs = _paired(measured, simulated, order)
    return float(np.sum((hm - hs) ** 2) + np.sum((np.abs(cm) - np.abs(cs)) ** 2))


@dataclass(frozen=True)
class Alignment:
    """Best rigid alignment of a simulated drape onto a measured one."""

    difference: float  # Eq. 9 after alignment, m²
    rotation_rad: float  # the simulated drape is rotated by this angle (counter-clockwise)
    reflected: bool  # the simulated drape was mirrored about the x (warp) axis first


def _best_rotation(weights: np.ndarray, harmonics: np.ndarray) -> tuple[float, float]:
    """Maximise Re(sum_i w_i exp(-1j*k_i*theta)) over theta; returns (theta, value)."""
    if len(harmonics) == 0 or not np.any(weights):
        return 0.0, float(np.real(weights.sum()))
    theta = np.linspace(0.0, 2 * np.pi, _ROTATION_GRID, endpoint=False)
    values = np.real(np.exp(-1j * np.outer(theta, harmonics)) @ weights)
    j = int(np.argmax(values))
    # parabolic refinement through the neighbours: the coarse grid is 0.5 degrees
    step = theta[1] - theta[0]
    y0, y1, y2 = values[j - 1], values[j], values[(j + 1) % len(values)]
    denom = y0 - 2 * y1 + y2
    offset = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
    best = theta[j] + float(np.clip(offset, -1, 1)) * step
    value = float(np.real(np.exp(-1j * best * harmonics) @ weights))
    return best % (2 * np.pi), value


def rotation_aligned_difference(
    measured: Sequence[dict],
    simulated: Sequence[dict],
    order: int | None = None,
    locked: Sequence[int] = (1, 2),
    allow_reflection: bool = True,
) -> Alignment:
    """Eq. 9 after the best rotation (and reflection) of the simulated drape about the pedestal axis.

    The same rigid motion applies to every level. Harmonics in ``locked`` are compared without alignment
    (their phase is physical: placement for i = 1, the warp axis for i = 2). Reflection about the warp axis
    maps an isotropic or warp-aligned orthotropic drape onto an equally likely one, so it is allowed by
    default.
    """
    hm, cm, hs, cs = _paired(measured, simulated, order)
    n = cm.shape[1]
    harmonics = np.arange(1, n + 1)
    free = np.array([k not in set(locked) for k in harmonics])
    base = float(np.sum((hm - hs) ** 2))
    fixed_part = float(np.sum(np.abs(cm[:, ~free] - cs[:, ~free]) ** 2))
    best = None
    for reflected in ((False, True) if allow_reflection else (False,)):
        sim = np.conj(cs) if reflected else cs
        if reflected:
            fixed = float(np.sum(np.abs(cm[:, ~free] - sim[:, ~free]) ** 2))
        else:
            fixed = fixed_part
        # |cm - cs e^{-ik theta}|^2 = |cm|^2 + |cs|^2 - 2 Re(conj(cm) cs e^{-ik theta})
        weights = np.sum(np.conj(cm[:, free]) * sim[:, free], axis=0)
        theta, value = _best_rotation(weights, harmonics[free])
        energy = float(np.sum(np.abs(cm[:, free]) ** 2) + np.sum(np.abs(sim[:, free]) ** 2))
        difference = base + fixed + max(energy - 2.0 * value, 0.0)
        if best is None or difference < best.difference - 1e-18:
            best = Alignment(difference, theta, reflected)
    return best


def rotate_levels(levels: Sequence[dict], theta: float, reflect: bool = False, locked: Sequence[int] = ()) -> list[dict]:
    """Apply the rigid motion of an :class:`Alignment` to levels: mirror about x first, then rotate by theta.
    Harmonics in ``locked`` are left as they are (the alignment of :func:`aligned_level_rms`)."""
    out = []
    for level in levels:
        a = np.asarray(level["a"], dtype=float)
        b = np.asarray(level["b"], dtype=float)
        k = np.arange(len(a))
        moved = ~np.isin(k, list(locked))
        if reflect:
            b = np.where(moved, -b, b)
        c = (a - 1j * b) * np.exp(-1j * np.where(moved, k, 0) * theta)
        out.append({**level, "a": np.real(c).tolist(), "b": (-np.imag(c)).tolist()})
    return out


def rms_radial_error(measured: Sequence[dict], simulated: Sequence[dict], order: int | None = None) -> float:
    """RMS over levels and angle of R_measured(phi) - R_simulated(phi) (m), by Parseval from the coefficients."""
    hm, cm, hs, cs = _paired(measured, simulated, order)
    # mean over phi of (d0 + Re sum d_i e^{i i phi})^2 = d0^2 + sum |d_i|^2 / 2
    per_level = (hm - hs) ** 2 + 0.5 * np.sum(np.abs(cm - cs) ** 2, axis=1)
    return float(np.sqrt(np.mean(per_level)))


def _stack(captures: Sequence[Sequence[dict]], order: int) -> tuple[np.ndarray, np.ndarray]:
    pairs = [level_coefficients(levels, order) for levels in captures]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def difference_matrix(measured: Sequence[Sequence[dict]], simulated: Sequence[Sequence[dict]],
                      variant: str = "aligned", order: int | None = None, locked: Sequence[int] = (1, 2),
                      allow_reflection: bool = True, locked_weight: float = 1.0,
                      mean_weight: float = 1.0) -> np.ndarray:
    """Shape differences (m²) between every measured drape and every simulated one, shape (M, S).

    ``variant``: ``"eq9"`` (:func:`fourier_difference`), ``"amplitude"`` (:func:`amplitude_difference`) or
    ``"aligned"`` (:func:`rotation_aligned_difference` with ``locked`` harmonics). Vectorised over all pairs
    so that a whole database can be screened against every capture of a fabric at once; every drape must
    be sliced at the same levels (checked on the first of each). ``locked_weight`` scales the locked
    harmonics' term (0 leaves them out: :func:`locked_mean_difference` compares them over re-drapes),
    ``mean_weight`` the mean-radius (a0/2) term's (1 is Eq. 9).
    """
    if not measured or not simulated:
        raise InputError("no drapes to compare")
    _check_matching(measured[0], simulated[0])
    if order is None:
        order = min(max(len(l["a"]) for l in measured[0]), max(len(l["a"]) for l in simulated[0])) - 1
    hm, cm = _stack(measured, order)  # (M, L), (M, L, n)
    hs, cs = _stack(simulated, order)
    if hm.shape[1] != hs.shape[1]:
        raise InputError("measured and simulated drapes have different numbers of levels")
    base = mean_weight * ((hm[:, None, :] - hs[None, :, :]) ** 2).sum(axis=2)
    if variant == "eq9":
        return base + (np.abs(cm[:, None] - cs[None]) ** 2).sum(axis=(2, 3))
    if variant == "amplitude":
        return base + ((np.abs(cm)[:, None] - np.abs(cs)[None]) ** 2).sum(axis=(2, 3))
    if variant != "aligned":
        raise InputError(f"unknown objective variant {variant!r}; use eq9, amplitude or aligned")
    harmonics = np.arange(1, order + 1)
    free = np.array([k not in set(locked) for k in harmonics])
    energy = (np.abs(cm[:, :, free]) ** 2).sum(axis=(1, 2))[:, None] + (np.abs(cs[:, :, free]) ** 2).sum(axis=(1, 2))[None]
    best = None
    for reflected in ((False, True) if allow_reflection else (False,)):
        sim = np.conj(cs) if reflected else cs
        fixed = locked_weight * (np.abs(cm[:, None][..., ~free] - sim[None][..., ~free]) ** 2).sum(axis=(2, 3))
        weights = np.einsum("mlk,slk->msk", np.conj(cm[:, :, free]), sim[:, :, free])
        t = _best_rotations(weights, harmonics[free])
        value = np.real(np.einsum("msk,msk->ms", weights, np.exp(-1j * t[..., None] * harmonics[free])))
        diff = base + fixed + np.maximum(energy - 2.0 * value, 0.0)
        best = diff if best is None else np.minimum(best, diff)
    return best


def _best_rotations(weights: np.ndarray, harmonics: np.ndarray) -> np.ndarray:
    """Per pair, the angle maximising Re(sum_k w_k exp(-1j*h_k*theta)) (``weights`` (..., K)): a 0.5 degree
    grid, then the parabolic refinement of :func:`_best_rotation`."""
    if len(harmonics) == 0:
        return np.zeros(weights.shape[:-1])
    theta = np.linspace(0.0, 2 * np.pi, _ROTATION_GRID, endpoint=False)
    values = np.real(weights @ np.exp(-1j * np.outer(harmonics, theta)))  # (..., T)
    j = values.argmax(axis=-1)
    y1 = np.take_along_axis(values, j[..., None], -1)[..., 0]
    y0 = np.take_along_axis(values, ((j - 1) % len(theta))[..., None], -1)[..., 0]
    y2 = np.take_along_axis(values, ((j + 1) % len(theta))[..., None], -1)[..., 0]
    denom = y0 - 2 * y1 + y2
    offset = np.where(denom < 0, 0.5 * (y0 - y2) / np.where(denom < 0, denom, -1.0), 0.0)
    return theta[j] + np.clip(offset, -1, 1) * (theta[1] - theta[0])


def aligned_level_rms(measured: Sequence[Sequence[dict]], simulated: Sequence[Sequence[dict]],
                      order: int | None = None, locked: Sequence[int] = (1, 2),
                      allow_reflection: bool = True, return_motion: bool = False):
    """RMS radial error (m) per level between every measured and every simulated drape, shape (M, S, L);
    with ``return_motion`` also the motions' angles (M, S) and reflection flags (M, S).

    Each pair gets ONE motion for all its levels: the rotation (and reflection) of the simulated drape's
    free harmonics that minimises the total rms. The ``locked`` harmonics are compared as they are, neither
    rotated nor mirrored: their phase is physical in the pedestal frame (placement for k = 1, warp axis for
    k = 2), and the node pattern (k >= 3) is where a re-drape's randomness is. (``rotate_levels(...,
    locked=locked)`` applies the same motion to a drape.) By Parseval, per level ``rms^2 = (d a0/2)^2 +
    sum_k |d c_k|^2 / 2``; the total rms of a pair is the root of the mean over levels of the squares.
    """
    if not measured or not simulated:
        raise InputError("no drapes to compare")
    _check_matching(measured[0], simulated[0])
    if order is None:
        order = min(max(len(l["a"]) for l in measured[0]), max(len(l["a"]) for l in simulated[0])) - 1
    hm, cm = _stack(measured, order)
    hs, cs = _stack(simulated, order)
    if hm.shape[1] != hs.shape[1]:
        raise InputError("measured and simulated drapes have different numbers of levels")
    harmonics = np.arange(1, order + 1)
    free = np.array([k not in set(locked) for k in harmonics])
    mean_sq = (hm[:, None, :] - hs[None, :, :]) ** 2  # (M, S, L)
    energy = (np.abs(cm[:, None, :, free]) ** 2).sum(axis=3) + (np.abs(cs[None, :, :, free]) ** 2).sum(axis=3)
    best_total, best_levels, best_t, best_r = None, None, None, None
    for reflected in ((False, True) if allow_reflection else (False,)):
        sim = np.conj(cs) if reflected else cs
        fixed = (np.abs(cm[:, None][..., ~free] - cs[None][..., ~free]) ** 2).sum(axis=3)  # (M, S, L), unmoved
        per_level_w = np.conj(cm[:, None, :, free]) * sim[None, :, :, free]  # (M, S, L, K)
        t = _best_rotations(per_level_w.sum(axis=2), harmonics[free])  # one rotation for all levels
        value = np.real((per_level_w * np.exp(-1j * t[..., None, None] * harmonics[free])).sum(axis=3))
        sq = mean_sq + 0.5 * (fixed + np.maximum(energy - 2.0 * value, 0.0))
        total = sq.mean(axis=2)
        if best_total is None:
            best_total, best_levels, best_t, best_r = total, sq, t, np.zeros(t.shape, dtype=bool)
        else:
            better = total < best_total
            best_total = np.where(better, total, best_total)
            best_levels = np.where(better[..., None], sq, best_levels)
            best_t, best_r = np.where(better, t, best_t), better
    if return_motion:
        return np.sqrt(best_levels), best_t % (2 * np.pi), best_r
    return np.sqrt(best_levels)


def locked_mean_difference(measured: Sequence[Sequence[dict]], simulated: Sequence[Sequence[dict]],
                           harmonics: Sequence[int] = (2,)) -> float:
    """Squared difference (m², summed over levels) of the re-drape MEAN of the phase-locked harmonics.

    One capture's second harmonic is mostly the random placement of its nodes; its mean over re-drapes is
    what the warp axis (bending anisotropy) locks in place. Comparing means keeps that physics and drops
    the per-drape noise. (The first harmonic, placement, is left out by default: simulations are centred.)
    """
    order = max(harmonics)
    _, cm = _stack(measured, order)
    _, cs = _stack(simulated, order)
    idx = [k - 1 for k in harmonics]
    return float(np.sum(np.abs(cm[:, :, idx].mean(axis=0) - cs[:, :, idx].mean(axis=0)) ** 2))


def shadow_radius(dc_percent, sample_diameter: float = 0.30, pedestal_diameter: float = 0.18) -> np.ndarray:
    """Radius (m) of the disc whose area is the drape's shadow: DC = (A_shadow - A_pedestal) / (A_sample -
    A_pedestal), so r = sqrt(r_p^2 + DC (r_s^2 - r_p^2)). It puts the DC in the units of the mean radius."""
    rp, rs = 0.5 * pedestal_diameter, 0.5 * sample_diameter
    return np.sqrt(rp * rp + np.asarray(dc_percent, dtype=float) / 100.0 * (rs * rs - rp * rp))


def shadow_difference(measured_dc: Sequence[float], simulated_dc: Sequence[float], sample_diameter: float = 0.30,
                      pedestal_diameter: float = 0.18) -> np.ndarray:
    """Per measured drape, the squared difference (m²) of its shadow radius (:func:`shadow_radius`) from the
    simulated re-drapes' MEAN shadow radius: the drape coefficient, the test's own measurement, as a
    mean-shape term. (Its mean over the measured drapes is minimised where the mean DCs agree.)"""
    rm = shadow_radius(measured_dc, sample_diameter, pedestal_diameter)
    rs = shadow_radius(simulated_dc, sample_diameter, pedestal_diameter).mean()
    return (rm - rs) ** 2
