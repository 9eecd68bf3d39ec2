"""Residuals between measured and simulated drapes, per level and per harmonic.

A level's Fourier series (DESIGN §5) is held as ``half_a0`` and the complex vector ``c_k = a_k - 1j*b_k``
(k >= 1), so that R(phi) = a0/2 + Re(sum_k c_k exp(1j*k*phi)) (the convention of
:mod:`sim.fitting.objective`). Harmonic k then peaks at the angles phi = (-arg c_k + 2 pi j) / k.

Phase references (why they matter: a cause is recognised by what its phase is locked to):

* k = 1 is the drape's shift; a sample placed off the pedestal axis reaches further on the side it was
  shifted to, so c_1 points (peak angle) along the offset, in the pedestal frame;
* k = 2 of an orthotropic fabric peaks along the stiffer (warp) direction, so its phase is taken relative
  to the declared warp axis: c_k -> c_k exp(1j*k*warp) is the drape rotated so that the warp is along +x;
* k >= 3 carry the nodes, whose angular position is random from drape to drape: only their amplitudes
  can be compared between a measured and a simulated drape.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.fitting.objective import level_coefficients

LOCKED_HARMONICS = (1, 2)


def harmonic_stack(captures: Sequence[dict], order: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(half_a0 (M, L), c (M, L, n))`` of M capture dicts measured at the same L levels."""
    if len(captures) == 0:
        raise InputError("no captures to analyse")
    if order is None:
        order = min(len(l["a"]) for c in captures for l in c["levels"]) - 1
    if order < 2:
        raise InputError("the captures' Fourier series stop below the 2nd harmonic; measure with order >= 2")
    pairs = [level_coefficients(c["levels"], order) for c in captures]
    n_levels = {p[0].shape[0] for p in pairs}
    if len(n_levels) != 1:
        raise InputError("captures are measured at different numbers of levels; slice them at the same levels")
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def to_material_frame(c: np.ndarray, warp_angle_rad: float) -> np.ndarray:
    """Coefficients ``c[..., k-1]`` of the drape rotated by -warp (the warp then lies along +x)."""
    k = np.arange(1, c.shape[-1] + 1)
    return c * np.exp(1j * k * warp_angle_rad)


def peak_angle(c: np.ndarray, k: int) -> np.ndarray:
    """Angle (rad, in [0, 2 pi / k)) at which harmonic k with coefficient ``c`` peaks."""
    return np.mod(-np.angle(c), 2 * np.pi) / k


@dataclass
class HarmonicResidual:
    """Measured minus simulated, one harmonic at one level (SI: metres, radians)."""

    level_z_m: float
    harmonic: int
    locked: bool  # compared as complex re-drape means (phase kept) rather than amplitudes
    measured_m: float  # amplitude of the measured re-drape mean (locked) or rms amplitude (free)
    simulated_m: float
    residual_m: float  # |mean difference| (locked) or rms-amplitude difference (free, signed)
    phase_rad: float | None  # peak angle of the locked residual, in its reference frame

    def to_dict(self) -> dict:
        return {"z_m": self.level_z_m, "harmonic": self.harmonic, "locked": self.locked,
                "measured_mm": 1000 * self.measured_m, "simulated_mm": 1000 * self.simulated_m,
                "residual_mm": 1000 * self.residual_m,
                "phase_deg": None if self.phase_rad is None else float(np.degrees(self.phase_rad))}


def residual_spectrum(measured: Sequence[dict], simulated: Sequence[dict], warp_angle_deg: float = 0.0,
                      order: int | None = None, locked: Sequence[int] = LOCKED_HARMONICS) -> dict:
    """Per-level, per-harmonic residuals of measured captures against simulated drapes of the model.

    Locked harmonics are compared through their re-drape means (one capture's 2nd harmonic is mostly where
    its nodes fell; the mean is what the material or placement locks in place): k = 2 in the material frame
    (warp along +x), k = 1 in the pedestal frame. Free harmonics are compared by their rms amplitude over
    captures. The mean radius a0/2 is compared by its mean. Returns arrays (metres) and a table.
    """
    if order is None:
        order = min(min(len(l["a"]) for c in list(measured) + list(simulated) for l in c["levels"]) - 1, 20)
    hm, cm = harmonic_stack(measured, order)
    hs, cs = harmonic_stack(simulated, order)
    if hm.shape[1] != hs.shape[1]:
        raise InputError(f"measured drapes have {hm.shape[1]} levels, simulated {hs.shape[1]}; slice both at the "
                         "same levels")
    z = [float(l["z_m"]) for l in measured[0]["levels"]]
    zs = [float(l["z_m"]) for l in simulated[0]["levels"]]
    if np.max(np.abs(np.subtract(z, zs))) > 1e-6:
        raise InputError("measured and simulated drapes are sliced at different heights")
    warp = np.radians(warp_angle_deg)
    mat_m, mat_s = to_material_frame(cm, warp), to_material_frame(cs, warp)
    rows: list[HarmonicResidual] = []
    n = cm.shape[2]
    locked_res = np.zeros((len(z), n), dtype=complex)
    free_res = np.zeros((len(z), n))
    for k in range(1, n + 1):
        for li, zl in enumerate(z):
            if k in locked:
                src_m, src_s = (cm, cs) if k == 1 else (mat_m, mat_s)
                mm, ms = src_m[:, li, k - 1].mean(), src_s[:, li, k - 1].mean()
                d = mm - ms
                locked_res[li, k - 1] = d
                rows.append(HarmonicResidual(zl, k, True, float(abs(mm)), float(abs(ms)), float(abs(d)),
                                             float(peak_angle(d, k)) if abs(d) > 0 else None))
            else:
                am = float(np.sqrt(np.mean(np.abs(cm[:, li, k - 1]) ** 2)))
                as_ = float(np.sqrt(np.mean(np.abs(cs[:, li, k - 1]) ** 2)))
                free_res[li, k - 1] = am - as_
                rows.append(HarmonicResidual(zl, k, False, am, as_, am - as_, None))
    mean_radius = hm.mean(axis=0) - hs.mean(axis=0)
    return {"levels_z_m": z, "order": n, "locked_harmonics": list(locked),
            "mean_radius_residual_m": mean_radius, "locked_residual": locked_res, "free_residual_m": free_res,
            "measured_rms_amplitude_m": np.sqrt(np.mean(np.abs(cm) ** 2, axis=0)),
            "simulated_rms_amplitude_m": np.sqrt(np.mean(np.abs(cs) ** 2, axis=0)),
            "rows": rows}


def largest_residuals(spectrum: dict, count: int = 5) -> list[dict]:
    """The ``count`` largest residuals (by |residual|), as JSON rows: what the base model gets most wrong."""
    rows = sorted(spectrum["rows"], key=lambda r: -abs(r.residual_m))
    out = [r.to_dict() for r in rows[:count]]
    mr = spectrum["mean_radius_residual_m"]
    j = int(np.argmax(np.abs(mr)))
    out.append({"z_m": spectrum["levels_z_m"][j], "harmonic": 0, "locked": True,
                "residual_mm": 1000 * float(mr[j]), "what": "mean radius a0/2 (measured - simulated)"})
    return out


def spectrum_json(spectrum: dict) -> dict:
    """The residual spectrum in JSON units (mm, degrees)."""
    return {"levels_z_m": spectrum["levels_z_m"], "order": spectrum["order"],
            "locked_harmonics": spectrum["locked_harmonics"],
            "mean_radius_residual_mm": (1000 * spectrum["mean_radius_residual_m"]).tolist(),
            "locked_residual_mm": (1000 * np.abs(spectrum["locked_residual"])).tolist(),
            "free_residual_mm": (1000 * spectrum["free_residual_m"]).tolist(),
            "measured_rms_amplitude_mm": (1000 * spectrum["measured_rms_amplitude_m"]).tolist(),
            "simulated_rms_amplitude_mm": (1000 * spectrum["simulated_rms_amplitude_m"]).tolist(),
            "rows": [r.to_dict() for r in spectrum["rows"]]}
