"""A parametric mannequin from four body measurements: a smooth closed triangle mesh used as the collision
body of the try-on.

The body is a stack of horizontal ellipses (width along x, depth along y, z up, feet at z = 0). Each control
level sits at a fixed fraction of the height and has a circumference that is a fixed multiple of one of the
measurements, and a depth/width aspect ratio; both are interpolated between levels with a monotone cubic
(Fritsch–Carlson), so the surface is C1 and never overshoots a measurement. The legs are one lower body
(enough for skirts). The fractions are rounded values of standard adult female proportions (waist at ~62 %
of the height, hip at ~52 %, bust at ~72 %); they are a plausible shape, not an anthropometric model.

Only numpy is needed (the GPU benchmark machine may have nothing else).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


class BodyError(ValueError):
    """Body measurements that make no body. Converted to InputError at the CLI."""


@dataclasses.dataclass(frozen=True)
class BodyMeasurements:
    """Height and the three girths, metres. Defaults: a typical EU size 38 woman."""

    height: float = 1.68
    bust: float = 0.90
    waist: float = 0.70
    hip: float = 0.96

    def validate(self) -> "BodyMeasurements":
        for name in ("height", "bust", "waist", "hip"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise BodyError(f"body {name} must be a positive number of metres, got {value!r}")
        if not 1.0 <= self.height <= 2.3:
            raise BodyError(f"body height {self.height} m is outside 1.0-2.3 m (give metres, not cm)")
        for name in ("bust", "waist", "hip"):
            ratio = getattr(self, name) / self.height
            if not 0.25 <= ratio <= 1.0:
                raise BodyError(f"body {name} {getattr(self, name)} m is implausible for height {self.height} m "
                                "(girths are circumferences in metres)")
        if self.waist > 1.1 * min(self.hip, self.bust):
            raise BodyError("the waist must not be much wider than hip and bust (a skirt hangs from the waist)")
        return self

    @classmethod
    def parse(cls, text: str) -> "BodyMeasurements":
        """``height=1.68,bust=0.9,waist=0.7,hip=0.96`` (metres; missing keys keep their defaults)."""
        values = {}
        for item in filter(None, (s.strip() for s in text.split(","))):
            key, sep, value = item.partition("=")
            key = key.strip()
            if not sep or key not in {f.name for f in dataclasses.fields(cls)}:
                raise BodyError(f"body measurement '{item}': use height=M,bust=M,waist=M,hip=M (metres)")
            if key in values:
                raise BodyError(f"body measurement '{key}' is given twice")
            try:
                values[key] = float(value)
            except ValueError:
                raise BodyError(f"body measurement '{item}': {value!r} is not a number") from None
        return cls(**values).validate()


# (height fraction, girth factor, which girth, depth/width aspect). Below the hip the two legs are one body.
_LEVELS = (
    (0.040, 0.42, "hip", 0.50),  # ankles
    (0.190, 0.58, "hip", 0.50),  # calves
    (0.285, 0.66, "hip", 0.55),  # knees
    (0.400, 0.86, "hip", 0.62),  # thighs
    (0.470, 0.97, "hip", 0.68),  # crotch
    (0.520, 1.00, "hip", 0.72),  # hip
    (0.570, 0.93, "hip", 0.74),  # high hip
    (0.620, 1.00, "waist", 0.75),  # waist
    (0.680, 0.92, "bust", 0.72),  # under bust
    (0.720, 1.00, "bust", 0.68),  # bust
    (0.760, 0.98, "bust", 0.62),  # armpits
    (0.810, 1.02, "bust", 0.50),  # shoulders (arms folded into the torso)
    (0.830, 0.60, "bust", 0.60),  # shoulder top
)
WAIST_FRACTION = 0.620
HIP_FRACTION = 0.520
ARMPIT_FRACTION = 0.760
SHOULDER_FRACTION = 0.810  # the widest level of the shoulders (a dress's shoulder points lie inside it)
SHOULDER_TOP_FRACTION = 0.830  # the top of the torso: a flat cap (no neck; a dress's neckline lies on it)


def ellipse_semi_axes(circumference: float, aspect: float) -> tuple[float, float]:
    """Semi-axes (a, b = aspect·a) of the ellipse with the given perimeter (Ramanujan's second formula,
    relative error < 1e-5 for aspects above 0.3)."""
    h = ((1 - aspect) / (1 + aspect)) ** 2
    a = circumference / (math.pi * (1 + aspect) * (1 + 3 * h / (10 + math.sqrt(4 - 3 * h))))
    return a, aspect * a


def _pchip(xk: np.ndarray, yk: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Monotone piecewise-cubic Hermite interpolation (Fritsch–Carlson): C1, no overshoot."""
    h = np.diff(xk)
    delta = np.diff(yk) / h
    d = np.zeros_like(yk)
    for k in range(1, len(xk) - 1):
        if delta[k - 1] * delta[k] > 0:
            w1, w2 = 2 * h[k] + h[k - 1], h[k] + 2 * h[k - 1]
            d[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k])
    d[0], d[-1] = delta[0], delta[-1]
    k = np.clip(np.searchsorted(xk, x) - 1, 0, len(xk) - 2)
    t = (x - xk[k]) / h[k]
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    return h00 * yk[k] + h10 * h[k] * d[k] + h01 * yk[k + 1] + h11 * h[k] * d[k + 1]


@dataclasses.dataclass
class Body:
    """A closed, outward-oriented triangle mesh (metres, z up, feet at z = 0) and its measurements."""

    measurements: BodyMeasurements
    vertices: np.ndarray  # (n, 3)
    faces: np.ndarray  # (f, 3) int
    waist_z: float
    hip_z: float

    def section(self, z: float) -> tuple[float, float]:
        """Semi-axes (a along x, b along y) of the body's cross-section at height z."""
        return _section(self.measurements, np.array([z]))[0][0], _section(self.measurements, np.array([z]))[1][0]

    def waist_point(self, theta: np.ndarray) -> np.ndarray:
        """Points of the waist ellipse at the same fraction of its perimeter as angle ``theta`` of a circle
        (so a waistband of circumference = the waist measurement sewn at equal spacing lies on it)."""
        a, b = self.section(self.waist_z)
        fine = np.linspace(0.0, 2 * np.pi, 4097)
        pts = np.stack([a * np.cos(fine), b * np.sin(fine)], axis=1)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        target = np.mod(theta, 2 * np.pi) / (2 * np.pi) * s[-1]
        t = np.interp(target, s, fine)
        return np.stack([a * np.cos(t), b * np.sin(t), np.full_like(t, self.waist_z)], axis=1)

    def top_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the body's upper surface above each point (x, y): the highest level whose
        cross-section contains it (the shoulder line a dress hangs from); NaN where none does."""
        z = np.linspace(ARMPIT_FRACTION * self.measurements.height, _LEVELS[-1][0] * self.measurements.height,
                        1201)
        a, b = _section(self.measurements, z)
        inside = (np.asarray(x)[..., None] / a) ** 2 + (np.asarray(y)[..., None] / b) ** 2 <= 1.0
        top = np.where(inside, z, -np.inf).max(axis=-1)
        return np.where(np.isfinite(top), top, np.nan)

    def half_depth(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """|y| of the body's surface at (x, z) on its front (and back), 0 where x is outside the section."""
        a, b = _section(self.measurements, np.atleast_1d(np.asarray(z, dtype=float)).ravel())
        a, b = a.reshape(np.shape(z)), b.reshape(np.shape(z))
        return b * np.sqrt(np.clip(1.0 - (np.asarray(x) / a) ** 2, 0.0, None))

    def trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def _section(m: BodyMeasurements, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fractions = np.array([lv[0] for lv in _LEVELS])
    girths = np.array([lv[1] * getattr(m, lv[2]) for lv in _LEVELS])
    aspects = np.array([lv[3] for lv in _LEVELS])
    f = np.clip(z / m.height, fractions[0], fractions[-1])
    girth = _pchip(fractions, girths, f)
    aspect = _pchip(fractions, aspects, f)
    axes = np.array([ellipse_semi_axes(g, q) for g, q in zip(girth, aspect)])
    return axes[:, 0], axes[:, 1]


def make_body(measurements: BodyMeasurements | None = None, ring_spacing: float = 0.01,
              n_around: int = 64) -> Body:
    """The mannequin mesh: elliptical rings every ``ring_spacing`` metres from ankle to shoulder, closed by a
    fan at each end."""
    m = (measurements or BodyMeasurements()).validate()
    z0, z1 = _LEVELS[0][0] * m.height, _LEVELS[-1][0] * m.height
    n_rings = max(4, int(math.ceil((z1 - z0) / ring_spacing)) + 1)
    # rings denser where the girth changes, by always keeping the control levels as rings
    z = np.unique(np.concatenate([np.linspace(z0, z1, n_rings), np.array([lv[0] for lv in _LEVELS]) * m.height]))
    a, b = _section(m, z)
    theta = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    ring = np.stack([a[:, None] * np.cos(theta), b[:, None] * np.sin(theta),
                     np.broadcast_to(z[:, None], (len(z), n_around))], axis=2).reshape(-1, 3)
    bottom, top = len(ring), len(ring) + 1
    vertices = np.vstack([ring, [[0.0, 0.0, z[0]], [0.0, 0.0, z[-1]]]])
    k = np.arange(len(z) - 1)[:, None] * n_around
    i = np.arange(n_around)[None, :]
    i1 = (i + 1) % n_around
    # counter-clockwise seen from outside: (k,i) -> (k,i+1) -> (k+1,i+1), normal = tangent x up = outward
    quads_a = np.stack([k + i, k + i1, k + n_around + i1], axis=2).reshape(-1, 3)
    quads_b = np.stack([k + i, k + n_around + i1, k + n_around + i], axis=2).reshape(-1, 3)
    last = (len(z) - 1) * n_around
    cap_bottom = np.stack([np.full(n_around, bottom), i1[0], i[0]], axis=1)
    cap_top = np.stack([np.full(n_around, top), last + i[0], last + i1[0]], axis=1)
    faces = np.vstack([quads_a, quads_b, cap_bottom, cap_top]).astype(np.int64)
    return Body(measurements=m, vertices=vertices, faces=faces, waist_z=WAIST_FRACTION * m.height,
                hip_z=HIP_FRACTION * m.height)
