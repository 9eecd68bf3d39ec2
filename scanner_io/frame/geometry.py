"""Where the frame is: the mapping between GRBL machine coordinates and the pedestal frame.

The frame carries the lasers and the cameras up and down the pedestal axis (GRBL's Z axis; X and Y are
unused). GRBL homes towards +Z (the top limit switch) and then, with the default settings, reports machine
positions in ``[-$132, 0]`` mm: 0 at the switch, negative going down. The rig description tells where that
is in the pedestal frame (DESIGN §3: pedestal top at z = 0, z up, metres):

    z_pedestal_m = z_home_m + mpos_z_mm / 1000

``z_home_m`` is the height of the laser plane above the pedestal top when the frame sits at machine Z = 0,
and ``travel_m`` the usable travel below it. GRBL reports positions with three decimals (1 µm), so every
confirmed height is quantised to that grid; the in-process virtual frame applies the same quantisation,
which is why a scan over serial reproduces a scan without it bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

from scanner_io.errors import InputError


@dataclass(frozen=True)
class FrameGeometry:
    z_home_m: float = 0.05       # laser plane 50 mm above the pedestal top at the home switch
    travel_m: float = 0.30       # GRBL $132
    max_rate_mm_min: float = 600.0  # GRBL $112: the rapid (G0) rate of the Z axis
    accel_mm_s2: float = 50.0       # GRBL $122

    @property
    def z_min_m(self) -> float:
        return self.z_home_m - self.travel_m

    @property
    def z_max_m(self) -> float:
        return self.z_home_m

    def to_machine_mm(self, z_m: float) -> float:
        """Machine Z (mm, rounded to GRBL's 1 µm) of pedestal-frame height ``z_m``."""
        return round((float(z_m) - self.z_home_m) * 1000.0, 3)

    def to_pedestal_m(self, mpos_z_mm: float) -> float:
        # Round to 1 nm so that -4.000 mm reads back as the float nearest -0.004, not -0.003999999999999997.
        return round(self.z_home_m + float(mpos_z_mm) / 1000.0, 9)

    def quantise(self, z_m: float) -> float:
        """The height the frame will confirm after a move to ``z_m``."""
        return self.to_pedestal_m(float(f"{self.to_machine_mm(z_m):.3f}"))

    def check_levels(self, levels_z_m, travel_m: float | None = None) -> None:
        """Raise InputError if a level lies outside the frame's travel (soft limits)."""
        travel = self.travel_m if travel_m is None else min(self.travel_m, travel_m)
        lo, hi = self.z_home_m - travel, self.z_home_m
        bad = [z for z in levels_z_m if not (lo - 1e-9 <= z <= hi + 1e-9)]
        if bad:
            raise InputError(
                f"level(s) {', '.join(f'{z * 1000:.1f} mm' for z in bad)} outside the frame's travel "
                f"[{lo * 1000:.1f}, {hi * 1000:.1f}] mm (pedestal frame); choose levels inside it or fix the "
                f"rig's frame settings (z_home_m, travel_m)")

    @classmethod
    def from_rig(cls, rig) -> "FrameGeometry":
        """The frame geometry of a rig description (``scanner_io.rig.RigDescription`` or its dict).

        The home switch sits at the top of ``frame.travel_z_m`` = [lo, hi], so ``z_home_m = hi`` and
        ``travel_m = hi - lo``, unless ``frame.machine_zero_z_m`` names machine Z = 0 explicitly.
        Optional ``frame.max_rate_mm_min`` and ``frame.accel_mm_s2`` describe the Z drive.
        """
        raw = getattr(rig, "raw", rig if isinstance(rig, dict) else {})
        spec = dict(raw.get("frame", {})) if isinstance(raw, dict) else {}
        travel = getattr(rig, "travel_z", None) or spec.get("travel_z_m")
        d = cls()
        if travel is None:
            return d
        lo, hi = (float(v) for v in travel)
        z_home = float(spec.get("machine_zero_z_m", hi))
        return cls(z_home_m=z_home, travel_m=z_home - lo,
                   max_rate_mm_min=float(spec.get("max_rate_mm_min", d.max_rate_mm_min)),
                   accel_mm_s2=float(spec.get("accel_mm_s2", d.accel_mm_s2)))

    def emulator_settings(self) -> dict:
        """GRBL settings ($112, $122, $132) for an emulated frame with this geometry."""
        return {112: float(self.max_rate_mm_min), 122: float(self.accel_mm_s2),
                132: round(self.travel_m * 1000.0, 3)}
