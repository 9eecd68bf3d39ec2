"""Where to put the laser levels: a coarse pre-pass that finds the hem band, then levels refined there.

Why: below the hem's highest point a level is an open arc, and the shadow's outline at an angle is the
hem there, which lies between the last level that still reaches that angle and the next one. The merge
extrapolates the flare over that gap (``scanner_io.merge.curtain_profiles``), but with the rig's fixed
levels 6.3 mm apart the gap costs up to 0.7 DC points on real cusick_bdp drapes, more where the lowest
level sits far above the hem's lowest point. A real scanner can look first:

1. **Pre-pass** (:func:`prepass`): the frame steps down from the top level in coarse steps (2 mm) and at
   each height fires the laser once; the cameras' stripe points, mapped into the plane, give the angular
   coverage. It stops after two heights in a row that see no fabric. Low-resolution frames are enough:
   the pre-pass only needs to know whether, and over which angles, the laser still hits fabric.
2. **Hem band** (:class:`PrePass`): ``hem_low_z`` is the lowest height where the laser still hits fabric
   (the hem's lowest point lies less than a step below it); ``full_z`` is the lowest height whose coverage
   is still complete (the hem's highest point is below it, give or take a step).
3. **Levels** (:func:`levels_to_hem`, the ``hem`` plan): 20 levels evenly from the top planned level down
   to ``hem_low_z``, to be processed with the hem curtain on 0.125-degree bins
   (``process_scan(curtain_bins=2880)``): DC within 0.5 points on 30 of 30 real drapes with exact slices
   and on 5 of 5 scanned ones (benchmarks/results/imaging_accuracy.md). :func:`refine_levels` (the
   ``hem_band`` plan: the planned levels plus ``extra`` across the band) did not help and is kept for
   comparison.

On the virtual rig, :func:`virtual_prepass` runs the pre-pass with the VirtualRig's own frames at a tenth
of the resolution (600 x 400 px), mapped by the design calibration (:func:`design_calibration`); a real
scanner maps with its calibration.json, which exists before the levels are scanned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

PREPASS_STEP_M = 0.002
FULL_COVERAGE = 0.98  # a height whose coverage reaches this is above the hem band (1-degree bins)
EXTRA_LEVELS = 5
MIN_LEVEL_GAP_M = 5e-4  # an extra level closer than this to a planned one adds nothing


@dataclass
class PrePass:
    """Coverage (0..1) at each pre-pass height (m, from the top down) and the hem band it implies."""

    heights_z: np.ndarray
    coverage: np.ndarray
    seconds: dict = field(default_factory=dict)

    @property
    def hem_low_z(self) -> float | None:
        """The lowest height where the laser still hits fabric (None: it never did)."""
        lit = self.heights_z[self.coverage > 0]
        return float(lit.min()) if len(lit) else None

    @property
    def full_z(self) -> float:
        """The lowest height above the hem's lowest point whose coverage is complete (the hem band's top);
        the first height if none is."""
        low = self.hem_low_z
        full = self.heights_z[(self.coverage >= FULL_COVERAGE) & (self.heights_z >= (low if low is not None else -np.inf))]
        return float(full.min()) if len(full) else float(self.heights_z[0])

    def to_dict(self) -> dict:
        return {"heights_z_m": [float(z) for z in self.heights_z], "coverage": [float(c) for c in self.coverage],
                "hem_low_z_m": self.hem_low_z, "full_coverage_z_m": self.full_z, "step_m": PREPASS_STEP_M,
                "seconds": self.seconds}


def prepass(coverage_at: Callable[[float], float], z_start: float, z_limit: float,
            step: float = PREPASS_STEP_M) -> PrePass:
    """Step the frame down from ``z_start`` to ``z_limit`` (m) by ``step``; ``coverage_at(z)`` measures the
    angular coverage there. Stops after two consecutive heights that see no fabric, once some was seen."""
    heights, cover = [], []
    z, dark, seen = float(z_start), 0, False
    while z >= z_limit - 1e-9:
        c = float(coverage_at(z))
        heights.append(z)
        cover.append(c)
        seen |= c > 0
        dark = dark + 1 if (seen and c == 0) else 0
        if dark >= 2:
            break
        z -= step
    return PrePass(np.array(heights), np.array(cover))


def refine_levels(levels_z, pre: PrePass, extra: int = EXTRA_LEVELS) -> np.ndarray:
    """The planned ``levels_z`` refined by the pre-pass (see the module notes); heights from the top down.

    Without fabric in the pre-pass (nothing hangs below the pedestal top), the plan is returned as is.
    """
    planned = np.sort(np.asarray(levels_z, float))[::-1]
    low = pre.hem_low_z
    if low is None:
        return planned
    above = planned[planned >= low]
    below = planned[planned < low][:1]  # the first empty level: it closes the hem's curtain
    band = np.linspace(pre.full_z, low, int(extra)) if extra > 1 else np.array([low] if extra == 1 else [])
    keep = [z for z in band if np.all(np.abs(above - z) >= MIN_LEVEL_GAP_M)]
    return np.sort(np.r_[above, keep, below])[::-1]


HEM_PLAN_LEVELS = 20


def levels_to_hem(levels_z, pre: PrePass, n: int = HEM_PLAN_LEVELS) -> np.ndarray:
    """``n`` levels evenly spaced from the highest planned level down to the hem's lowest point as the
    pre-pass found it (the geometry core's rule for a mesh, ``sections.choose_levels``, with the hem
    found by the scanner). With levels this dense and the hem curtain on fine angular bins
    (``process_scan(curtain_bins=2880)``) the hem extrapolation converges on real drapes; with 10 levels
    or 0.5-degree bins it does not (benchmarks/results/imaging_accuracy.md). Without fabric in the
    pre-pass the plan is returned as is."""
    planned = np.sort(np.asarray(levels_z, float))[::-1]
    low = pre.hem_low_z
    if low is None:
        return planned
    return np.linspace(planned[0], low, int(n))


def design_calibration(cam):
    """A :class:`~scanner_io.calibration.CameraCalibration` from the rig description's own camera model
    (intrinsics, distortion, pose): what the virtual rig was designed to be. Good to well under a degree
    of angle about the axis, which is all the pre-pass needs."""
    import cv2

    from scanner_io.calibration import CameraCalibration

    grid = np.array([[x, y] for x in (-0.2, 0.0, 0.2) for y in (-0.2, 0.0, 0.2)])
    pix = cam.project(np.c_[grid, np.zeros(len(grid))], 0.0, distort=False)
    H, _ = cv2.findHomography(grid, pix)
    return CameraCalibration(serial=cam.serial, method="design", K=cam.K, dist=np.asarray(cam.dist, float), H=H,
                             undistort=True, corners_px=np.zeros((4, 2)))


def coverage_from_frames(frames, calibs, camera_azimuth: dict, r_max: float, z: float = 0.0) -> float:
    """Angular coverage of one height from its frames ``[(camera, laser-on, laser-off), ...]``."""
    from scanner_io.merge import merge_views
    from scanner_io.stripes import FrameProblem, stripe_points

    views = []
    for c, on, off in frames:
        try:
            sp = stripe_points(on, off)
        except FrameProblem:
            continue
        views.append((calibs[c].image_to_plane(sp.uv), c))
    return merge_views(views, camera_azimuth, z=z, r_max=r_max).coverage


PREVIEW_WIDTH_PX = 600


def virtual_prepass(mesh, rig, seed: int = 0, width_px: int = PREVIEW_WIDTH_PX, step: float = PREPASS_STEP_M) -> PrePass:
    """The pre-pass on the virtual rig: laser-on and laser-off frames of every camera at a preview
    resolution ``width_px`` wide (600 x 400 px for the rig's 6000 x 4000: a tenth per side, as a camera's
    binned live view), stripe points, design calibration, merged coverage."""
    import time

    from scanner_io.render import VirtualRig

    t0, c0 = time.perf_counter(), time.process_time()
    low = rig.scaled(width_px / rig.cameras[0].resolution[0])
    vr = VirtualRig(low, mesh, seed=seed + 7919)  # its own noise, not the scan's
    calibs = {cam.index: design_calibration(cam) for cam in low.cameras}
    azimuth = {cam.index: float(np.arctan2(cam.position[1], cam.position[0])) for cam in low.cameras}
    r_max = 0.5 * rig.sample_diameter_m + 0.01

    def coverage_at(z):
        frames = [(cam.index, vr.render_level(cam.index, z, True), vr.render_level(cam.index, z, False))
                  for cam in low.cameras]
        return coverage_from_frames(frames, calibs, azimuth, r_max, z)

    top = float(np.max(rig.levels_z))
    pre = prepass(coverage_at, top, float(rig.travel_z[0]), step)
    pre.seconds = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}
    return pre
