"""Response of the locked harmonics to each evaluated cause, measured with the simulator's extended model.

The isotropic, centred base model has no locked 1st or 2nd harmonic: by symmetry its re-drape means are zero
(the grid is 4-fold symmetric), so its prediction for them is exactly 0 and needs no simulation. A cause
moves them by an amount the simulator tells us, at the fabric's bending length:

* ``bending_anisotropy`` (ratio r, stiffer direction A): c_2(z) = g_2(z) u with u = ln r e^{-2iA}
  (rotating the drape by A multiplies c_2 by e^{-2iA}); g_2 = [c_2(r_ref, A=0) - c_2(base)] / ln r_ref;
* ``off_centre`` (w = dx - i dy): c_1(z) = g_1(z) w and c_2(z) = h_2(z) w² (c_2 is even in the offset, so
  its leading term is quadratic), from one simulation moved by d_ref along +x.

Base and variants are draped with the SAME seeds (common random numbers), so the seed's own 1st and 2nd
harmonics cancel in the differences. The linear response is exact only for small causes; the fit is then
refined by one secant step through a simulation at the fitted parameters (:func:`secant_scale`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.discovery.residuals import harmonic_stack
from sim.params import ClothParams

RATIO_REF = 2.0
OFFSET_REF_M = 0.005
DEFAULT_SPACING = 0.01  # m: coarse, so that a whole discovery runs in minutes on a CPU
DEFAULT_MAX_STEPS = 20000


@dataclass
class SimSettings:
    spacing: float = DEFAULT_SPACING
    max_steps: int = DEFAULT_MAX_STEPS
    device: str = "cpu"
    order: int = 20
    progress: bool = False


@dataclass
class Responses:
    levels_z_m: list
    bending_length_m: float
    seeds: list
    g2: np.ndarray  # (L,) complex, m per unit ln(ratio)
    g1: np.ndarray  # (L,) complex, m per m of offset
    h2: np.ndarray  # (L,) complex, m per m² of offset
    base_captures: list  # capture dicts of the base drapes (for the residual spectrum and plots)
    base_captures_all: list  # the same, one per seed, None where a drape failed (pairs with later runs)
    simulations: int
    seconds: float

    def to_dict(self) -> dict:
        return {"bending_length_m": self.bending_length_m, "seeds": self.seeds, "simulations": self.simulations,
                "seconds": self.seconds, "ratio_ref": RATIO_REF, "offset_ref_mm": 1000 * OFFSET_REF_M,
                "anisotropy_g2_mm_per_ln_ratio": [[1000 * v.real, 1000 * v.imag] for v in self.g2],
                "offset_g1_mm_per_mm": [[v.real, v.imag] for v in self.g1],
                "offset_h2_per_mm": [[v.real / 1000, v.imag / 1000] for v in self.h2]}


def base_params(bending_length_m: float, meta) -> ClothParams:
    """The isotropic linear base model at the fabric's bending length and the sample's geometry."""
    from sim.fitting.plan import PLAN_DENSITY

    return ClothParams.from_bending_length(bending_length_m, PLAN_DENSITY, sample_diameter=meta.sample_diameter_m,
                                           pedestal_diameter=meta.pedestal_diameter_m).validate()


def simulate_captures(params: Sequence[ClothParams], seeds: Sequence[int], levels_z_m, meta,
                      settings: SimSettings) -> list:
    """Drape every parameter set (one Warp batch) and measure it at the levels; None where a drape failed."""
    import contextlib

    from scanner_io.meshio import mesh_from_arrays
    from sim.drape import simulate_drapes
    from sim.fitting.capture import measure_at_levels

    with contextlib.redirect_stdout(sys.stderr):  # Warp logs to stdout, where '--json -' writes
        batch = simulate_drapes(list(params), list(seeds), spacing=settings.spacing, device=settings.device,
                                max_steps=settings.max_steps, measure_meshes=False, raise_on_failure=False)
    out = []
    for d in batch.drapes:
        if d.failure is not None:
            out.append(None)
            continue
        out.append(measure_at_levels(mesh_from_arrays(d.vertices, d.faces), meta, levels_z_m, order=settings.order,
                                     name=f"sim_seed{d.seed}", check=False))
    return out


def _paired_mean(variant: list, base: list, k: int) -> np.ndarray:
    """Mean over seeds of c_k(variant) - c_k(base), pairing drapes of the same seed; (L,) complex."""
    pairs = [(v, b) for v, b in zip(variant, base) if v is not None and b is not None]
    if not pairs:
        raise InputError("every response simulation failed; try a larger --spacing or check the bending length")
    _, cv = harmonic_stack([p[0] for p in pairs], max(k, 2))
    _, cb = harmonic_stack([p[1] for p in pairs], max(k, 2))
    return (cv[:, :, k - 1] - cb[:, :, k - 1]).mean(axis=0)


def measure_responses(bending_length_m: float, meta, levels_z_m, seeds: Sequence[int],
                      settings: SimSettings | None = None) -> Responses:
    """One Warp batch: base, anisotropy (r_ref along x) and offset (d_ref along x), every one with ``seeds``."""
    settings = settings or SimSettings()
    t0 = time.perf_counter()
    base = base_params(bending_length_m, meta)
    variants = [base, dataclasses.replace(base, bending_ratio=RATIO_REF),
                dataclasses.replace(base, offset_x=OFFSET_REF_M)]
    params = [p for p in variants for _ in seeds]
    all_seeds = [s for _ in variants for s in seeds]
    if settings.progress:
        sys.stderr.write(f"discover: simulating {len(params)} response drapes (c = {1000 * bending_length_m:.1f} mm, "
                         f"spacing {1000 * settings.spacing:.0f} mm)\n")
    caps = simulate_captures(params, all_seeds, levels_z_m, meta, settings)
    s = len(seeds)
    b, a, o = caps[:s], caps[s:2 * s], caps[2 * s:]
    if sum(c is not None for c in b) == 0:
        raise InputError("every base simulation failed; the bending length is outside what the simulator can drape")
    g2 = _paired_mean(a, b, 2) / math.log(RATIO_REF)
    g1 = _paired_mean(o, b, 1) / OFFSET_REF_M
    h2 = _paired_mean(o, b, 2) / OFFSET_REF_M**2
    return Responses(levels_z_m=list(levels_z_m), bending_length_m=bending_length_m, seeds=list(seeds), g2=g2, g1=g1,
                     h2=h2, base_captures=[c for c in b if c is not None], base_captures_all=b, simulations=len(params),
                     seconds=time.perf_counter() - t0)


def secant_scale(target: np.ndarray, linear: np.ndarray, simulated: np.ndarray) -> float:
    """Factor by which to scale a cause's magnitude so that the simulated pattern reaches the measured one.

    ``linear`` is the linear model's prediction at the fitted magnitude (which matches ``target``, the
    measured mean, in least squares); ``simulated`` what the simulator really gives there. Their
    projection ratio is the response's secant slope relative to the linear one."""
    denom = float(np.real(np.vdot(linear, simulated)))
    norm = float(np.real(np.vdot(linear, linear)))
    if norm <= 0 or denom <= 0:
        return 1.0
    return float(np.clip(norm / denom, 0.5, 2.0))
