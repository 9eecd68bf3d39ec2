"""Fitted parameters as JSON that the simulator and ``workbench tryon`` take back, and their mapping to
common cloth-simulator parameters (docs/fitting.md has the derivations and caveats).

The fit JSON carries ``"cloth_params"``: every :class:`sim.params.ClothParams` field (SI), with the fitted
ones (bending) and the assumed ones (density when unknown, stretch, shear, damping, friction: not measured
by a static drape) listed in ``"fitted"`` and ``"assumed"``. :func:`load_cloth_params` reads it back from a
fit JSON (or a bare ClothParams dict).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from scanner_io.errors import InputError

EXPORT_FORMAT = "drape-workbench-cloth/1"
_FITTED = ("bending_rigidity", "bending_ratio", "bending_axis_deg")
_NOT_MEASURED = ("stretch_stiffness", "shear_stiffness", "damping", "friction")


def cloth_params_json(bending_length_m: float, bending_ratio: float, bending_axis_deg: float,
                      density_kg_m2: float | None, sample_diameter_m: float = 0.30,
                      pedestal_diameter_m: float = 0.18, shear_ratio: float | None = None,
                      softening: float | None = None) -> dict:
    """The export block of a fit: ClothParams fields plus which were fitted and which assumed. ``shear_ratio``
    (and ``softening``): set where the fit's node-count stage fitted them (None: the simulator's defaults,
    assumed, and the block as without the stage)."""
    from sim.params import DEFAULT_DENSITY, ClothParams

    w = density_kg_m2 if density_kg_m2 is not None else DEFAULT_DENSITY
    node_fitted = {} if shear_ratio is None else {"shear_ratio": shear_ratio, "softening": softening or 0.0}
    p = ClothParams.from_bending_length(bending_length_m, w, bending_ratio=bending_ratio,
                                        bending_axis_deg=bending_axis_deg, sample_diameter=sample_diameter_m,
                                        pedestal_diameter=pedestal_diameter_m, **node_fitted)
    fields = dataclasses.asdict(p)
    # the node-count stage fits the effective shear stiffness shear_stiffness x shear_ratio (the first a scale)
    assumed = [f for f in _NOT_MEASURED if not (node_fitted and f == "shear_stiffness")]
    assumed += [] if density_kg_m2 is not None else ["areal_density", "bending_rigidity"]
    fitted = ["bending_length"] + [f for f in _FITTED if f not in assumed]
    if node_fitted:
        fitted += ["shear_ratio"] + (["softening"] if node_fitted["softening"] else [])
    out = {"format": EXPORT_FORMAT, "cloth_params": fields, "fitted": fitted, "assumed": assumed,
           "note": ("the static drape fixes the bending length c = (B/(w g))^(1/3); B is fitted only where the "
                    "areal density w is known" + ("" if density_kg_m2 is not None else
                                                 f", here it is not, so B is given for the assumed w = {w} kg/m²")),
           "simulators": simulator_mapping(p)}
    if node_fitted:
        out["note"] += ("; the in-plane shear stiffness (shear_stiffness x shear_ratio) was fitted by the node-count "
                        "stage, through the node count only: known to a factor of about 3 (the ladder's spacing)")
        out["simulators"]["in_plane_shear"] = {
            "shear_stiffness_N_per_m": p.shear_stiffness * p.shear_ratio,
            "comment": "G·t of the membrane, the cell-diagonal springs' or shear-angle energy's modulus; for a "
                       "shell of thickness t, G = this / t; identifiable only through the node count"}
        if node_fitted["softening"]:
            out["simulators"]["nonlinear_bending"] = {
                "softening": p.softening,
                "comment": "moment M = B k / (1 + s c k) (sim.params.ClothParams); feng2022's s = -k2/(k1 c)"}
    return out


def simulator_mapping(p) -> dict:
    """Equivalent parameters for common cloth models (SI), from B (N·m), w (kg/m²) and the ratio.

    * Kirchhoff–Love plate: B = E t³ / (12 (1 − ν²)); for a chosen thickness t and ν = 0.3 this gives E.
    * Discrete hinge (dihedral) bending, E_hinge = k_e (θ − θ₀)² with k_e = B·3|e|²/(2 A_e)
      (Grinspun et al. 2003 / Tamstorf & Grinspun 2013 normalisation; A_e the area of the two triangles):
      reported per unit of 3|e|²/A_e, i.e. k = B / 2.
    * Mass-spring bending over two edges (this project's stencils): c_warp, c_weft, c_twist in N·m.
    """
    t = 0.5e-3  # m, a typical woven-fabric thickness; E scales as 1/t³
    nu = 0.3
    cx, cy, ct = p.stencil_weights()
    return {
        "kirchhoff_love_plate": {"thickness_m": t, "poisson_ratio": nu,
                                 "youngs_modulus_warp_Pa": 12 * (1 - nu**2) * p.bending_warp / t**3,
                                 "youngs_modulus_weft_Pa": 12 * (1 - nu**2) * p.bending_weft / t**3},
        "dihedral_hinge": {"k_per_3e2_over_A_warp_Nm": 0.5 * p.bending_warp,
                           "k_per_3e2_over_A_weft_Nm": 0.5 * p.bending_weft},
        "workbench_mass_spring": {"c_warp_Nm": cx, "c_weft_Nm": cy, "c_twist_Nm": ct},
        "areal_density_kg_m2": p.areal_density,
        "bending_length_m": p.bending_length,
        "bending_length_deg_cantilever_41_5": {"overhang_m": 2 * p.bending_length,
                                               "comment": "Peirce: a strip bent 41.5 deg under its weight has "
                                                          "overhang 2c"},
    }


def load_cloth_params(path: str | Path):
    """ClothParams from a fit JSON (``cloth_params`` block), an export block, or a bare field dict."""
    from sim.params import ClothParams

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read parameters {path}: {exc}") from None
    block = data.get("export", data) if isinstance(data, dict) else None
    fields = block.get("cloth_params", block) if isinstance(block, dict) else None
    if not isinstance(fields, dict) or "bending_rigidity" not in fields:
        raise InputError(f"{path} holds no cloth parameters (expected the JSON of 'workbench fit')")
    known = {f.name for f in dataclasses.fields(ClothParams)}
    try:
        p = ClothParams(**{k: v for k, v in fields.items() if k in known})
    except TypeError as exc:
        raise InputError(f"{path}: bad cloth parameters ({exc})") from None
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (p.bending_rigidity, p.areal_density)):
        raise InputError(f"{path}: bending_rigidity and areal_density must be numbers")
    return p.validate()
