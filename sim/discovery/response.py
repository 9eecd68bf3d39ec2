"""Response of the locked harmonics to each evaluated cause, measured with the simulator's extended model.

The isotropic, centred base model has no locked 1st or 2nd harmonic: by symmetry its re-drape means are zero
(the grid is 4-fold symmetric), so its prediction for them is exactly 0 and needs no simulation. A cause
moves them by an amount only the simulator can tell, at the fabric's bending length, and far from linearly
(a 1.5 mm offset moves c_1 by 1-2 mm per mm at the lower levels, a 5 mm offset by 0.1-0.5 mm per mm: the
nodes lock onto the offset). So each cause's response is measured as a CURVE over magnitudes:

* ``bending_anisotropy`` (ratio r, stiffer direction A): P_2(z; ln r) = c_2(r, A=0) - c_2(base) at
  r in :data:`RATIOS`; then c_2(z) = P_2(z; t) e^{-2iA} (rotating the drape by A multiplies c_2 by e^{-2iA});
* ``off_centre`` (w = dx - i dy = d e^{-i alpha}): P_1(z; d), P_2(z; d) from drapes moved by d along +x at
  d in :data:`OFFSETS_M`; then c_1 = P_1 e^{-i alpha} and c_2 = P_2 e^{-2i alpha}.

Between the references the curves are interpolated linearly in the magnitude, from 0 at the base model.
Base and variants are draped with the SAME seeds (common random numbers), so the seed's own 1st and 2nd
harmonics cancel in the differences.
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

RATIOS = (1.3, 2.0, 3.2)
OFFSETS_M = (0.0015, 0.003, 0.006)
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
    aniso_t: np.ndarray  # (R,) ln ratio of the references
    aniso_p2: np.ndarray  # (R, L) complex: mean c_2 change, m
    offset_d: np.ndarray  # (D,) offsets of the references, m
    offset_p1: np.ndarray  # (D, L) complex: mean c_1 change, m
    offset_p2: np.ndarray  # (D, L) complex: mean c_2 change, m
    base_captures: list  # capture dicts of the base drapes (for the residual spectrum and plots)
    simulations: int
    seconds: float
    base_all: list = dataclasses.field(default_factory=list)  # base drapes by seed (None where failed)
    extra: dict = dataclasses.field(default_factory=dict)  # label -> capture list by seed (extra variants)

    def to_dict(self) -> dict:
        mm = lambda a: [[[1000 * v.real, 1000 * v.imag] for v in row] for row in a]
        return {"bending_length_m": self.bending_length_m, "seeds": self.seeds, "simulations": self.simulations,
                "seconds": self.seconds, "anisotropy_ratios": np.exp(self.aniso_t).tolist(),
                "anisotropy_c2_change_mm": mm(self.aniso_p2), "offsets_mm": (1000 * self.offset_d).tolist(),
                "offset_c1_change_mm": mm(self.offset_p1), "offset_c2_change_mm": mm(self.offset_p2)}


def interpolate_curve(x_ref: np.ndarray, profiles: np.ndarray, x: float) -> np.ndarray:
    """Profile (L,) at magnitude ``x``: piecewise linear through (0, 0) and the references, linear
    extrapolation past the last one (from its last segment)."""
    xs = np.concatenate([[0.0], np.asarray(x_ref, dtype=float)])
    ps = np.concatenate([np.zeros((1, profiles.shape[1]), dtype=complex), profiles])
    j = int(np.clip(np.searchsorted(xs, x) - 1, 0, len(xs) - 2))
    f = (x - xs[j]) / (xs[j + 1] - xs[j])
    return ps[j] + f * (ps[j + 1] - ps[j])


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
                                max_steps=settings.max_steps, measure_meshes=False, raise_on_failure=False,
                                progress=settings.progress)  # a line every 2 s: discover was silent for ~50 s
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


REFINE_FACTORS = (0.8, 1.0, 1.25)  # bending lengths simulated around the start point (x start)
REFINE_LIMITS = (0.65, 1.55)  # how far (x start) the refined bending length may move


def at_placements(params: ClothParams, placements: Sequence[complex]) -> list[ClothParams]:
    """``params`` laid at each placement offset (complex dx + i dy, m): the twins of the held-out units."""
    return [dataclasses.replace(params, offset_x=params.offset_x + float(w.real),
                                offset_y=params.offset_y + float(w.imag)).validate() for w in placements]


def refine_bending_length(captures: Sequence[dict], start_m: float, meta, levels_z_m, seeds: Sequence[int],
                          settings: SimSettings | None = None,
                          placements: Sequence[complex] | None = None) -> tuple[float, dict]:
    """The base model's bending length fitted to the captures' mean radius per level, by simulation with the
    SAME simulator settings (mesh spacing, steps) as the responses.

    Why: a start point from elsewhere (the expert database, another mesh) is off by 10-25 % for soft fabrics
    at discovery's coarse mesh, and the locked harmonics' response to a cause scales with the bending
    length (an anisotropy ratio comes out low when the base is too stiff). The mean radius a0/2 per level
    hardly moves with anisotropy (the geometric-mean rigidity is kept) or a small offset, so it fixes the
    bending length alone. Drapes at :data:`REFINE_FACTORS` x start, the mean radius interpolated linearly in
    ln c (extrapolated up to :data:`REFINE_LIMITS`), least squares over the levels on a fine grid.

    With ``placements`` (one per held-out unit, measured on the meshes), every bending length is draped once
    at each placement (the units' twins, :class:`sim.discovery.profile.ProfileCurves`) instead of centred
    with every seed: a centred drape's mean radius does not vary with the seed, a re-laid one's does.
    """
    settings = settings or SimSettings()
    meta_levels = list(levels_z_m)
    factors = np.asarray(REFINE_FACTORS)
    cs = start_m * factors
    if placements is not None:
        per_c = len(placements)
        params = [p for c in cs for p in at_placements(base_params(float(c), meta), placements)]
        drape_seeds = [seeds[k % len(seeds)] for _ in cs for k in range(per_c)]
    else:
        per_c = len(seeds)
        params = [base_params(float(c), meta) for c in cs for _ in seeds]
        drape_seeds = [s for _ in cs for s in seeds]
    caps = simulate_captures(params, drape_seeds, meta_levels, meta, settings)
    h_meas, _ = harmonic_stack(list(captures), 2)
    target = h_meas.mean(axis=0)
    profiles = []
    for k in range(len(cs)):
        ok = [x for x in caps[k * per_c:(k + 1) * per_c] if x is not None]
        if not ok:
            return start_m, {"refined": False, "reason": f"every drape at {1000 * cs[k]:.1f} mm failed"}
        profiles.append(harmonic_stack(ok, 2)[0].mean(axis=0))
    profiles = np.array(profiles)  # (3, L) mean radius, m
    x = np.log(factors)
    grid = np.linspace(math.log(REFINE_LIMITS[0]), math.log(REFINE_LIMITS[1]), 181)
    cost = []
    for g in grid:
        j = int(np.clip(np.searchsorted(x, g) - 1, 0, len(x) - 2))
        f = (g - x[j]) / (x[j + 1] - x[j])
        cost.append(float(np.sum((profiles[j] + f * (profiles[j + 1] - profiles[j]) - target) ** 2)))
    best = float(np.exp(grid[int(np.argmin(cost))]))
    c = start_m * best
    groups = [(float(cs[k]), caps[k * per_c:(k + 1) * per_c]) for k in range(len(cs))]
    return c, {"refined": True, "start_m": start_m, "factor": best, "simulations": len(params),
               "_groups": groups, "twins": placements is not None,
               "at_limit": bool(best <= REFINE_LIMITS[0] * 1.001 or best >= REFINE_LIMITS[1] * 0.999),
               "mean_radius_rms_mm": 1000 * math.sqrt(min(cost) / profiles.shape[1]),
               "what": "mean radius a0/2 per level, simulated at the discovery's mesh spacing"}


def measure_responses(bending_length_m: float, meta, levels_z_m, seeds: Sequence[int],
                      settings: SimSettings | None = None, extra: Sequence[tuple[str, ClothParams]] = (),
                      extra_sets: Sequence[tuple[str, Sequence[ClothParams]]] = ()) -> Responses:
    """One Warp batch: the base, the anisotropy references (stiffer along x) and the offset references
    (moved along +x), every one with ``seeds``; plus ``extra`` variants (label, ClothParams), each with
    every seed, and ``extra_sets`` (label, [ClothParams]), each parameter set draped once (seed k of the
    set: ``seeds[k % len(seeds)]``: the placement twins); both come back in ``Responses.extra`` by label
    (the profile causes' references)."""
    settings = settings or SimSettings()
    t0 = time.perf_counter()
    base = base_params(bending_length_m, meta)
    variants = [base] + [dataclasses.replace(base, bending_ratio=r) for r in RATIOS] + \
               [dataclasses.replace(base, offset_x=d) for d in OFFSETS_M] + \
               [p for _, p in extra]
    params = [p for p in variants for _ in seeds] + [p for _, ps in extra_sets for p in ps]
    all_seeds = [s for _ in variants for s in seeds] + \
        [seeds[k % len(seeds)] for _, ps in extra_sets for k in range(len(ps))]
    if settings.progress:
        sys.stderr.write(f"discover: simulating {len(params)} response drapes (c = {1000 * bending_length_m:.1f} mm, "
                         f"spacing {1000 * settings.spacing:.0f} mm)\n")
    caps = simulate_captures(params, all_seeds, levels_z_m, meta, settings)
    s = len(seeds)
    groups = [caps[k * s:(k + 1) * s] for k in range(len(variants))]
    b = groups[0]
    if sum(c is not None for c in b) == 0:
        raise InputError("every base simulation failed; the bending length is outside what the simulator can drape")
    aniso = groups[1:1 + len(RATIOS)]
    offs = groups[1 + len(RATIOS):1 + len(RATIOS) + len(OFFSETS_M)]
    extra_caps = {label: g for (label, _), g in zip(extra, groups[1 + len(RATIOS) + len(OFFSETS_M):])}
    at = len(variants) * s
    for label, ps in extra_sets:
        extra_caps[label] = caps[at:at + len(ps)]
        at += len(ps)
    return Responses(levels_z_m=list(levels_z_m), bending_length_m=bending_length_m, seeds=list(seeds),
                     aniso_t=np.log(RATIOS), aniso_p2=np.array([_paired_mean(g, b, 2) for g in aniso]),
                     offset_d=np.asarray(OFFSETS_M), offset_p1=np.array([_paired_mean(g, b, 1) for g in offs]),
                     offset_p2=np.array([_paired_mean(g, b, 2) for g in offs]),
                     base_captures=[c for c in b if c is not None], simulations=len(params),
                     seconds=time.perf_counter() - t0, base_all=b, extra=extra_caps)
