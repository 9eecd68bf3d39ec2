"""Design of the expert database's parameter space, from the bending data of 618 real fabrics.

The ranges come from ``feng2022_bending.csv`` (Feng et al. 2022): per fabric the areal density w and the
linear warp, weft and bias rigidities. From them the bending length c = (sqrt(B_warp B_weft) / (w g))^(1/3)
spans 0.77–3.8 cm (5–95 %: 1.15–2.8 cm) and the warp/weft ratio 1–3.5 for ~90 % of fabrics. The plan is
a scrambled Sobol design (scipy.stats.qmc, seeded) over

* log c in [c_min, c_max] (default 0.75–4.5 cm, a little wider than the data so that the extreme real
  fabrics are inside the database rather than on its edge),
* log ratio in [0, log ratio_max] (default 3.5) for the orthotropic model,

(a quarter of the sets at ratio exactly 1, the isotropic model), with the bending axis at 0 (a drape of axis theta is the stored drape rotated by theta, so the axis needs
no dimension), and, for a fraction of the sets, the nonlinear-bending extension (``softening`` uniform in
[0, 0.35], the range of -k2 / (k1 c) in the same data). Every parameter set is simulated with several
seeds, because the node count of a drape is a random label (the same fabric re-draped gives 7 to 10 nodes).

A plan is JSON: ``{"version", "spacing_m", "levels_z_m", "order", "max_steps", "density_kg_m2",
"tasks": [{"id", "seed", "params": {ClothParams fields, SI}}]}``, readable with numpy alone
(:mod:`sim.fitting.gpu_batch` runs it on a GPU box).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from scanner_io.errors import InputError
from sim.fitting.capture import FIT_LEVELS_Z_M, FIT_ORDER

PLAN_VERSION = 1
DEFAULT_C_RANGE_M = (0.0075, 0.045)
DEFAULT_RATIO_MAX = 3.5
DEFAULT_SOFTENING_MAX = 0.35
PLAN_DENSITY = 0.2  # kg/m^2: the static drape depends on B/w only (see docs/fitting.md), so one density does


def feng_ranges(csv_path: str | Path) -> dict:
    """Percentiles of bending length (m), warp/weft ratio (>= 1), bias factor and softening in the
    Feng 2022 data. Used to check (and document) that the plan spans real fabrics."""
    data = np.genfromtxt(csv_path, delimiter=",", skip_header=1)
    if data.ndim != 2 or data.shape[1] < 7:
        raise InputError(f"{csv_path}: expected 7 columns (density, 3 linear and 3 nonlinear rigidities)")
    w, kw, kf, kb = data[:, 0], data[:, 1] * 1e-9, data[:, 2] * 1e-9, data[:, 3] * 1e-9
    b = np.sqrt(kw * kf)
    c = (b / (w * 9.81)) ** (1.0 / 3.0)
    ratio = np.maximum(kw, kf) / np.minimum(kw, kf)
    # M = k1 kappa + k2 kappa^2 against M = B kappa / (1 + s c kappa) ~ B kappa (1 - s c kappa)
    softening = -(0.5 * (data[:, 4] + data[:, 5]) * 1e-12) / (b * c)
    pct = [5, 25, 50, 75, 95]
    summary = {"rows": int(len(w))}
    for name, x in (("bending_length_m", c), ("ratio", ratio), ("bias_factor", kb / b), ("softening", softening),
                    ("areal_density_kg_m2", w)):
        summary[name] = {"min": float(x.min()), "max": float(x.max()),
                         **{f"p{p}": float(v) for p, v in zip(pct, np.percentile(x, pct))}}
    return summary


def make_plan(n_sets: int, seeds_per_set: int = 3, seed: int = 0, c_range_m=DEFAULT_C_RANGE_M,
              ratio_max: float = DEFAULT_RATIO_MAX, softening_fraction: float = 0.0,
              softening_max: float = DEFAULT_SOFTENING_MAX, isotropic_fraction: float = 0.25, spacing_m: float | None = None,
              max_steps: int | None = None, levels_z_m=FIT_LEVELS_Z_M, order: int = FIT_ORDER) -> dict:
    """A database plan of ``n_sets`` parameter sets x ``seeds_per_set`` seeds (see module notes)."""
    from scipy.stats import qmc

    from sim.builder import DEFAULT_SPACING
    from sim.drape import DEFAULT_MAX_STEPS

    if n_sets < 1 or seeds_per_set < 1:
        raise InputError("a plan needs at least one parameter set and one seed per set")
    c_lo, c_hi = float(c_range_m[0]), float(c_range_m[1])
    if not (0 < c_lo < c_hi):
        raise InputError(f"bending-length range must be 0 < min < max, got {c_range_m}")
    if not ratio_max >= 1:
        raise InputError(f"ratio_max must be >= 1, got {ratio_max}")
    if not (0 <= softening_fraction <= 1 and 0 <= isotropic_fraction <= 1):
        raise InputError("softening_fraction and isotropic_fraction must be in [0, 1]")
    sampler = qmc.Sobol(d=3, scramble=True, seed=seed)
    m = int(math.ceil(math.log2(max(n_sets, 2))))
    u = sampler.random_base2(m)[:n_sets]
    rng = np.random.default_rng(seed)
    log_c = math.log(c_lo) + u[:, 0] * (math.log(c_hi) - math.log(c_lo))
    ratio = np.exp(u[:, 1] * math.log(ratio_max))
    soft = np.where(rng.random(n_sets) < softening_fraction, u[:, 2] * softening_max, 0.0)
    # an isotropic slice (ratio exactly 1): most fits start with the isotropic model, which needs
    # neighbours of its own rather than the anisotropic sets' projection onto ratio = 1
    ratio[rng.random(n_sets) < isotropic_fraction] = 1.0
    tasks = []
    drape_seed = int(rng.integers(0, 2**31 - seeds_per_set * n_sets))
    for k in range(n_sets):
        c = float(math.exp(log_c[k]))
        params = {"bending_rigidity": PLAN_DENSITY * 9.81 * c**3, "areal_density": PLAN_DENSITY,
                  "bending_ratio": float(ratio[k]), "bending_axis_deg": 0.0, "softening": float(soft[k])}
        for j in range(seeds_per_set):
            tasks.append({"id": len(tasks), "set": k, "seed": drape_seed + len(tasks), "params": params})
    return {"version": PLAN_VERSION, "spacing_m": float(spacing_m or DEFAULT_SPACING),
            "levels_z_m": [float(z) for z in levels_z_m], "order": int(order),
            "max_steps": int(max_steps or DEFAULT_MAX_STEPS), "density_kg_m2": PLAN_DENSITY, "plan_seed": seed,
            "tasks": tasks}


def write_plan(plan: dict, path: str | Path) -> None:
    from scanner_io.atomic import atomic_write_text

    atomic_write_text(Path(path), json.dumps(plan, indent=1))


def read_plan(path: str | Path) -> dict:
    """Read a plan JSON (numpy + stdlib only, so the GPU box can read it)."""
    try:
        plan = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read plan {path}: {exc}") from None
    for key in ("spacing_m", "tasks"):
        if not isinstance(plan, dict) or key not in plan:
            raise InputError(f"{path} is not a database plan (no '{key}'); make one with 'workbench db plan'")
    return plan
