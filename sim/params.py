"""Material and test parameters of one simulated drape (SI units), with the model-extension hooks.

The base model of the paper (§4.1, Eq. 7) is the special case ``bending_ratio=1, bias_factor=1,
softening=0, shear_ratio=1, offset=(0, 0)``. Every extension that discovery needs is a parameter of the
same model, so a fitted extension is always compared against its own base case.

Only numpy and the standard library are imported here: the solver core must run where only numpy and
warp are installed (the GPU benchmark machine).
"""

from __future__ import annotations

import dataclasses
import math

GRAVITY = 9.81  # m/s^2
DEFAULT_DENSITY = 0.2  # kg/m^2: DESIGN §4 default areal density, used when only a bending length is given
# beyond this the 0.3 m sample is a flat plate (DC ~100 %) and the float32 explicit solve breaks down: at c = 5 m
# and a 6 mm grid its bending forces' round-off blows a drape up within 50 steps (docs/audit_session13.md)
MAX_BENDING_LENGTH = 0.5  # m


SHEAR_MODELS = ("springs", "cell")  # ClothParams.shear_model
BEND_FORMS = ("chord", "angle")  # ClothParams.bend_form
CLAMP_ORDERS = (1, 2, 3)  # ClothParams.clamp_order (CLAMP_ORDER_NAMES says what each is)
CLAMP_ORDER_NAMES = {
    1: "first order in the last held node's position (sub-cell hinge weight)",
    2: "order 2, exact for constant curvature (gamma 0, hold 0.4 h)",
    3: "order 2, balanced (gamma 1/16, hold 0.5 h)",
}
# the fields that choose the discrete model rather than a material: drapes made with other values of them are
# another simulator, so the expert database records them (model_settings) and a fit compares them
MODEL_FIELDS = ("shear_model", "bend_form", "clamp_order")
# how builder.perturbation scales the seed's field: "edge" = peak ClothParams.perturbation at the sample's free edge
# (session 14). The earlier scaling (peak over the whole square grid, "grid" in words; no entry in a database's
# model) gave other initial conditions, so a database without this entry is another simulator's.
PERTURBATION_SCALE = "edge"


class ParameterError(ValueError):
    """A parameter set the model cannot represent. Converted to InputError at the CLI."""


def _input_error(message: str) -> Exception:
    # scanner_io.errors has no heavy imports; fall back to ValueError where scanner_io is absent (GPU box).
    try:
        from scanner_io.errors import InputError
    except ImportError:  # pragma: no cover - only on a bare numpy+warp machine
        return ParameterError(message)
    return InputError(message)


@dataclasses.dataclass(frozen=True)
class ClothParams:
    """One fabric on one Cusick test. All values SI.

    Bending: ``bending_rigidity`` B (N·m, moment per unit width per unit curvature) is the geometric mean of
    the warp and weft rigidities; ``bending_ratio`` = B_warp / B_weft with the warp direction at
    ``bending_axis_deg`` (counter-clockwise from +x in the pedestal frame); the bias (45°) rigidity is
    ``bias_factor * B``. ``softening`` s makes bending nonlinear: the moment is M = B·κ / (1 + s·c·κ) with c
    the bending length, so s = 0 is linear and s > 0 softens at high curvature (as nearly all real fabrics
    do, see feng2022_bending.csv).

    In-plane: ``stretch_stiffness`` (N/m) is the spring constant of the warp/weft springs (tensile stiffness
    per unit width, E·t), ``shear_stiffness`` (N/m) the in-plane shear modulus G·t, carried either by springs on
    both cell diagonals (``shear_model="springs"``, the paper's Fig. 8: then E·t = 80 N/m and Poisson 1/3 at the
    defaults) or by one shear-angle energy per cell (``"cell"``: E·t and G·t exactly the two parameters, Poisson
    0, and less membrane locking at folds oblique to the grid; docs/simulator.md, "Cell-shear membrane");
    ``shear_ratio`` scales it (the soft-bias-shear extension).
    Damping is mass-proportional (force −m·``damping``·v, Eq. 7's K = damping·M).
    """

    bending_rigidity: float  # N·m
    areal_density: float = DEFAULT_DENSITY  # kg/m^2
    bending_ratio: float = 1.0  # B_warp / B_weft (orthotropic extension)
    bending_axis_deg: float = 0.0  # direction of the warp (stiffer for ratio > 1) in the pedestal frame
    bias_factor: float = 1.0  # B_bias / sqrt(B_warp B_weft)
    softening: float = 0.0  # nonlinear-bending extension, dimensionless
    stretch_stiffness: float = 60.0  # N/m
    shear_stiffness: float = 30.0  # N/m; = stretch/2 makes the square lattice isotropic in-plane (either model)
    shear_ratio: float = 1.0  # soft-bias-shear extension: multiplies shear_stiffness
    # how the lattice resists in-plane shear (SHEAR_MODELS): "springs", springs on both cell diagonals (the
    # paper's Fig. 8); "cell", one shear-angle energy per cell (fewer constraints: less membrane locking)
    shear_model: str = "cell"
    # the bending stencils' large-angle form (BEND_FORMS): "chord", the shipped |x_a - 2x_b + x_c|^2/(2h^2)
    # (energy 2c sin^2(theta/2) per turning angle theta: soft at large theta); "angle", c theta^2/2 per triplet and
    # the angles between each cell's opposite edges (docs/simulator.md, "Bending energy on an oblique cylinder")
    bend_form: str = "angle"
    # how the clamp is put between grid nodes (CLAMP_ORDERS, CLAMP_ORDER_NAMES): 1, the sub-cell hinge weight (second
    # order in the clamp's flexibility, first order in the position of the last held node); 2, hold only nodes within
    # 0.4 h of the clamp and weight the clamp hinge and the first free node's hinge so that a constant-curvature field
    # is an exact discrete equilibrium (docs/simulator.md, "A second-order clamp"); 3, "order 2, balanced": the same
    # two-hinge closure with gamma = 1/16 and the 0.5 h held set, which balances the closure's constant O(h^2) errors
    # (docs/simulator.md, "The balanced second-order clamp"; the default since session 8). builder.clamp_arrays,
    # builder.clamp2_rule
    clamp_order: int = 3
    friction: float = 0.3  # Coulomb coefficient between fabric and pedestal
    damping: float = 12.0  # 1/s, mass-proportional
    sample_diameter: float = 0.30  # m
    pedestal_diameter: float = 0.18  # m
    edge_radius: float = 0.003  # m, rounding of the pedestal's top edge
    # the tester clamps the sample between the pedestal and an upper disc of the same diameter (18 cm)
    clamp: bool = True
    clamp_radius: float | None = None  # m; None: the pedestal radius (the clamp ends where the pedestal does)
    offset_x: float = 0.0  # m, placement offset of the sample centre from the pedestal axis
    offset_y: float = 0.0  # m
    grid_angle_deg: float = 0.0  # extra rotation of the grid (and the material axes) about the sample centre
    perturbation: float = 2e-3  # m, amplitude of the seeded symmetry-breaking perturbation
    gravity: float = GRAVITY
    # m/s: a support plate under the overhang (r > pedestal radius), starting at the pedestal's top (z = 0) and going
    # down at this speed, so that the sample is lowered instead of dropped (docs/simulator.md, "A lowered support
    # plate"); 0 = no plate, the flat sample is released at t = 0 (the default). Measured, not adopted.
    support_speed: float = 0.0

    @classmethod
    def from_bending_length(cls, bending_length: float, areal_density: float = DEFAULT_DENSITY, **kw) -> "ClothParams":
        """B from the bending length c = (B / (w g))^(1/3) (Peirce), at the given areal density."""
        if not (bending_length > 0 and math.isfinite(bending_length)):
            raise _input_error(f"bending length must be a positive number of metres, got {bending_length}")
        g = kw.get("gravity", GRAVITY)
        return cls(bending_rigidity=areal_density * g * bending_length**3, areal_density=areal_density, **kw)

    # Derived quantities -------------------------------------------------------------------------------
    @property
    def bending_length(self) -> float:
        return (self.bending_rigidity / (self.areal_density * self.gravity)) ** (1.0 / 3.0)

    @property
    def bending_warp(self) -> float:
        return self.bending_rigidity * math.sqrt(self.bending_ratio)

    @property
    def bending_weft(self) -> float:
        return self.bending_rigidity / math.sqrt(self.bending_ratio)

    @property
    def bending_bias(self) -> float:
        return self.bending_rigidity * self.bias_factor

    def stencil_weights(self) -> tuple[float, float, float]:
        """Weights (c_warp, c_weft, c_twist) in N·m of the three bending stencils (docs/simulator.md).

        Energy per unit area ½[c_x κ_xx² + c_y κ_yy² + c_t κ_xy²] gives D11 = c_x, D22 = c_y, D12 = 0 and
        4·D66 = c_t, so the cylindrical-bending rigidity at 45° is (c_x + c_y + c_t)/4 = B_bias.
        """
        cx, cy = self.bending_warp, self.bending_weft
        ct = 4.0 * self.bending_bias - cx - cy
        return cx, cy, ct

    def validate(self) -> "ClothParams":
        """Raise InputError naming the offending parameter; return self for chaining."""
        positive = ("bending_rigidity", "areal_density", "bending_ratio", "bias_factor", "stretch_stiffness",
                    "sample_diameter", "pedestal_diameter", "gravity")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise _input_error(f"{name} must be a positive finite number, got {value!r}")
        for name in ("shear_stiffness", "shear_ratio"):
            # the in-plane shear stiffness is shear_stiffness x shear_ratio; at 0 the square lattice keeps only its
            # axial springs, which have zero-energy shear modes besides the rigid motions (a mechanism:
            # tests/test_sim_physics_shear.py), so the membrane is singular and the drape's folds are not the cloth's
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise _input_error(f"{name} must be a positive finite number, got {value!r} (at 0 the lattice has "
                                   f"no in-plane shear stiffness: a mechanism; soft bias shear is a small "
                                   f"positive shear_ratio, e.g. 0.03)")
        for name in ("friction", "damping", "edge_radius", "softening", "perturbation", "support_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise _input_error(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("offset_x", "offset_y", "bending_axis_deg", "grid_angle_deg"):
            if not math.isfinite(getattr(self, name)):
                raise _input_error(f"{name} must be finite")
        if self.shear_model not in SHEAR_MODELS:
            raise _input_error(f"shear model must be one of {', '.join(SHEAR_MODELS)}, got {self.shear_model!r}")
        if self.bend_form not in BEND_FORMS:
            raise _input_error(f"bend form must be one of {', '.join(BEND_FORMS)}, got {self.bend_form!r}")
        if isinstance(self.clamp_order, bool) or self.clamp_order not in CLAMP_ORDERS:
            names = "; ".join(f"{k}: {v}" for k, v in CLAMP_ORDER_NAMES.items())
            raise _input_error(f"clamp order must be one of {', '.join(map(str, CLAMP_ORDERS))} ({names}), "
                               f"got {self.clamp_order!r}")
        if self.clamp_radius is not None and not (math.isfinite(self.clamp_radius)
                                                  and 0 < self.clamp_radius < 0.5 * self.sample_diameter):
            raise _input_error(f"clamp radius must be positive and smaller than the sample radius, "
                               f"got {self.clamp_radius!r}")
        if self.pedestal_diameter >= self.sample_diameter:
            raise _input_error(f"pedestal diameter {self.pedestal_diameter} m must be smaller than the sample "
                               f"diameter {self.sample_diameter} m")
        if self.edge_radius >= 0.5 * self.pedestal_diameter:
            raise _input_error(f"edge radius {self.edge_radius} m must be smaller than the pedestal radius")
        if math.hypot(self.offset_x, self.offset_y) > 0.5 * (self.sample_diameter - self.pedestal_diameter):
            raise _input_error("placement offset is so large that the pedestal is not covered by the sample")
        if self.bending_length > MAX_BENDING_LENGTH:
            raise _input_error(
                f"bending length {self.bending_length:.3g} m is beyond what the simulator handles "
                f"(at most {MAX_BENDING_LENGTH:g} m, where a 0.3 m sample is already a flat plate; real fabrics "
                f"0.008-0.04 m): check the units (metres) of the bending length, rigidity (N m) and density (kg/m^2)")
        ct = self.stencil_weights()[2]
        if ct < 0:
            r = self.bending_ratio
            raise _input_error(
                f"bending anisotropy ratio {r:g} with bias factor {self.bias_factor:g} needs a negative twist "
                f"rigidity; use 4*bias_factor >= sqrt(ratio) + 1/sqrt(ratio) (ratio <= 13.9 at bias factor 1)")
        return self

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["bending_length"] = self.bending_length
        return d


def model_settings(params: "ClothParams | None" = None) -> dict:
    """The discrete-model choices (MODEL_FIELDS) of ``params``, or of the defaults, and the seed field's scaling
    (PERTURBATION_SCALE): what a stored drape's simulator was, beyond the material parameters."""
    if params is None:
        settings = {f.name: f.default for f in dataclasses.fields(ClothParams) if f.name in MODEL_FIELDS}
    else:
        settings = {name: getattr(params, name) for name in MODEL_FIELDS}
    return {**settings, "perturbation_scale": PERTURBATION_SCALE}
