"""The named causes of a model discrepancy (DESIGN §5) and how each maps onto the simulator's ClothParams.

Every cause is a parameter of the same simulator model (sim/params.py), neutral at the base model, so a
fitted cause is always compared against its own base case. JSON parameter names and units are those of
DESIGN §5 (``ratio``, ``axis_deg``, ``dx_mm``, ``dy_mm``, ``shear_ratio``, ``softening``); inside, SI.

``signature`` says which locked harmonic carries the cause and in which frame: this is what discovery
looks at first, and what tells the causes apart.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping

from scanner_io.errors import InputError
from sim.params import ClothParams


@dataclass(frozen=True)
class Parameter:
    name: str  # JSON name (DESIGN §5)
    unit: str
    low: float
    high: float
    neutral: float  # the base model's value


@dataclass(frozen=True)
class Cause:
    name: str
    parameters: tuple[Parameter, ...]
    signature: str
    description: str
    evaluated: bool  # whether discovery can fit it yet (see docs/discovery.md)
    not_evaluated_reason: str = ""

    def check(self, values: Mapping[str, float]) -> dict:
        """Values by JSON name, each finite and inside its range; raises InputError otherwise."""
        out = {}
        for p in self.parameters:
            if p.name not in values:
                raise InputError(f"cause {self.name} needs parameter {p.name} ({p.unit})")
            v = float(values[p.name])
            if not math.isfinite(v) or not p.low <= v <= p.high:
                raise InputError(f"{self.name}.{p.name} = {v} {p.unit} is outside [{p.low}, {p.high}]")
            out[p.name] = v
        return out

    def neutral(self) -> dict:
        return {p.name: p.neutral for p in self.parameters}

    def cloth_params(self, base: ClothParams, values: Mapping[str, float]) -> ClothParams:
        """The base parameters with this cause switched on at ``values`` (JSON names and units)."""
        v = self.check(values)
        if self.name == "bending_anisotropy":
            changed = dict(bending_ratio=v["ratio"], bending_axis_deg=v["axis_deg"])
        elif self.name == "off_centre":
            changed = dict(offset_x=v["dx_mm"] / 1000.0, offset_y=v["dy_mm"] / 1000.0)
        elif self.name == "bias_shear_softness":
            changed = dict(shear_ratio=v["shear_ratio"])
        elif self.name == "nonlinear_bending":
            changed = dict(softening=v["softening"])
        else:
            changed = {}
        return dataclasses.replace(base, **changed).validate()


CAUSES: dict[str, Cause] = {c.name: c for c in (
    Cause("bending_anisotropy",
          (Parameter("ratio", "", 1.0, 10.0, 1.0), Parameter("axis_deg", "deg", 0.0, 180.0, 0.0)),
          "2nd harmonic locked to the material (peaks along the stiffer direction)",
          "warp/weft bending ratio B_warp/B_weft >= 1 with the stiffer direction at axis_deg (pedestal frame, "
          "may differ from the declared warp)", True),
    Cause("off_centre",
          (Parameter("dx_mm", "mm", -20.0, 20.0, 0.0), Parameter("dy_mm", "mm", -20.0, 20.0, 0.0)),
          "1st harmonic locked to the pedestal frame (and a 2nd harmonic along the offset axis)",
          "placement offset of the sample centre from the pedestal axis", True),
    Cause("bias_shear_softness",
          (Parameter("shear_ratio", "", 0.02, 1.0, 1.0),),
          "drape profile: the top level pulled in and the mean-radius slope down the levels changed, at the "
          "bending length that fits the rest (no locked phase)",
          "low in-plane shear stiffness: the bias directions are compliant", True),
    Cause("nonlinear_bending",
          (Parameter("softening", "", 0.0, 5.0, 0.0),),
          "drape profile: lower node-harmonic amplitudes than the bending length that fits the mean radius "
          "(no locked phase)",
          "curvature-dependent bending stiffness M = B k / (1 + s c k)", True),
)}

VERDICTS = ("none", *CAUSES, "unexplained")


def cause(name: str) -> Cause:
    if name not in CAUSES:
        raise InputError(f"unknown cause {name!r}; the catalogue has {', '.join(CAUSES)}")
    return CAUSES[name]
