"""Measuring a drape: one capture (mesh or sections) and a sample set (DESIGN §5 ``measure`` JSON).

Public API::

    from scanner_io.measure import measure_mesh, measure_sections, measure_sample_set, analyse_mesh,
                                   analyse_sections, summarise

``measure_mesh(mesh, meta)`` and ``measure_sections(z_levels, sections, meta)`` return one capture's JSON
dict; ``analyse_*`` return a :class:`CaptureAnalysis` holding the same numbers plus the sections, Fourier
series and surface (for plots and other modules). Pipeline of one capture:

1. sections at the levels (mesh: sliced with the hem curtain, so all are closed; scanner: as measured);
2. the Fourier order: ``order`` if given, else ``3 x nodes`` counted on a preliminary order-24 fit of the
   lowest level (:func:`scanner_io.fourier.choose_order`);
3. one regularised Fourier fit per level; the surface through them and the pedestal rim (R = pedestal
   radius at z = 0);
4. DC from the surface's outline (:func:`surface_outline`: at each angle the surface at the level whose
   measured section reaches farthest) and, for a mesh, DC from the mesh's own
   projected shadow; nodes (prominence-filtered peaks) on the outline; drape height; drape distance
   ratio; area check.

For sections that stop above the hem (a scanner whose lowest laser level is above the hem), the surface
is continued below the lowest level by the inextensible-meridian rule (:func:`_extend_meridians`: a
radial thread keeps its length R_sample - R_pedestal), and the shadow is the outline of that continuation
(``hem_extrapolated_to_z_m`` says how far it went).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from scanner_io.errors import InputError
from scanner_io.fourier import (DEFAULT_SMOOTHING, FourierSeries, choose_order, fit_fourier, fit_fourier_many,
                               fit_fourier_uniform, fit_residual, sample_uniform)
from scanner_io.meshio import SampleMeta, SampleSet, check_drape_mesh
from scanner_io.metrics import (drape_coefficient, drape_distance_ratio, find_nodes, polar_area,
                                shadow_area_mesh)
from scanner_io.sections import DEFAULT_BINS, TWO_PI, Section, choose_levels, hem_edges, slice_levels
from scanner_io.surface import DrapeSurface, build_surface

DEFAULT_LEVELS = 10
PRELIMINARY_ORDER = 24
SURFACE_PHI = 360  # angles per level curve for the Bezier surface (1 deg)
ENVELOPE_PHI = 720
AREA_TOLERANCE = 0.05  # |area / flat sample area - 1| of a plausible drape


@dataclass
class CaptureAnalysis:
    """Everything measured on one capture. ``to_dict()`` gives the capture's JSON (DESIGN §5)."""

    name: str
    meta: SampleMeta
    sections: list[Section]
    series: list[FourierSeries]
    residuals_m: list[float]
    order: int
    surface: DrapeSurface
    envelope_phi: np.ndarray
    envelope_r: np.ndarray
    nodes: list
    dc_surface: float
    dc_mesh: float | None = None
    drape_height_m: float | None = None
    mesh_area_m2: float | None = None
    surface_area_m2: float | None = None
    hem_top_z_m: float | None = None
    hem_extrapolated_to_z_m: float | None = None
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def dc_percent(self) -> float:
        """The reported DC: the mesh's projected shadow when there is a mesh, else the surface's outline."""
        return self.dc_mesh if self.dc_mesh is not None else self.dc_surface

    def to_dict(self) -> dict:
        meta = self.meta
        shadow = polar_area(self.envelope_r)
        mean_r = float(self.envelope_r.mean())
        levels = []
        for sec, ser, res in zip(self.sections, self.series, self.residuals_m):
            levels.append({"z_m": sec.z, "a": ser.a.tolist(), "b": ser.b.tolist(),
                           "coverage": round(sec.coverage, 4), "closed": sec.closed,
                           "rms_residual_mm": 1000 * res,
                           "spectrum_mm": (1000 * ser.amplitude()).tolist(),
                           "phase_rad": ser.phase().tolist()})
        out = {
            "name": self.name,
            "dc_percent": self.dc_percent,
            "dc_percent_surface": self.dc_surface,
            "dc_percent_mesh": self.dc_mesh,
            "nodes": len(self.nodes),
            "drape_height_mm": None if self.drape_height_m is None else 1000 * self.drape_height_m,
            "shadow_area_mm2": 1e6 * shadow,
            "mean_shadow_radius_mm": 1000 * mean_r,
            "drape_distance_ratio_percent": drape_distance_ratio(mean_r, meta.sample_radius_m, meta.pedestal_radius_m),
            "order": self.order,
            "node_detail": [n.to_dict() for n in self.nodes],
            "mean_node_amplitude_mm": float(np.mean([n.amplitude_m for n in self.nodes]) * 1000) if self.nodes else 0.0,
            "mean_node_wavelength_mm": float(np.mean([n.wavelength_m for n in self.nodes]) * 1000) if self.nodes else None,
            "mean_node_severity": float(np.mean([n.severity for n in self.nodes])) if self.nodes else 0.0,
            "area_ratio_surface": None if self.surface_area_m2 is None else self.surface_area_m2 / meta.sample_area_m2,
            "area_ratio_mesh": None if self.mesh_area_m2 is None else self.mesh_area_m2 / meta.sample_area_m2,
            "hem_top_z_m": self.hem_top_z_m,
            "hem_extrapolated_to_z_m": self.hem_extrapolated_to_z_m,
            "levels": levels,
            "seconds": self.seconds,
        }
        ratio = out["area_ratio_mesh"] if out["area_ratio_mesh"] is not None else out["area_ratio_surface"]
        # a drape keeps its area to a few %: outside 5 % the mesh (or the sections) miss or add cloth
        out["area_check_ok"] = None if ratio is None else bool(abs(ratio - 1.0) <= AREA_TOLERANCE)
        if self.dc_mesh is not None:
            out["dc_agreement_points"] = self.dc_surface - self.dc_mesh
        out.update(self.extra)
        return out


def _fit_levels(sections: list[Section], order: int | None, smoothing: float):
    """Fit every level; with ``order=None`` pick it by the node rule on the lowest usable level."""
    usable = [s for s in sections if len(s.phi) >= 3]
    if not usable:
        raise InputError("no level has section points to fit")
    n_min = min(len(s.phi) for s in usable)
    if order is None:
        probe = min(usable, key=lambda s: s.z)  # the lowest level: the outline of the hem zone
        pre_order = min(PRELIMINARY_ORDER, max(1, (len(probe.phi) - 1) // 2))
        if len(probe.phi) == ENVELOPE_PHI and probe.closed:
            pre = fit_fourier_uniform(probe.r, pre_order, smoothing=smoothing)[0]
        else:
            pre = fit_fourier(probe.phi, probe.r, pre_order, smoothing=smoothing)
        nodes = find_nodes(sample_uniform(pre, ENVELOPE_PHI))
        order = choose_order(len(nodes), n_min)
    elif order < 0:
        raise InputError(f"--order must be >= 0, got {order}")
    series: list = [None] * len(sections)
    # sections on the same polar grid (closed mesh sections) are fitted in one solve
    groups: dict = {}
    for k, s in enumerate(sections):
        if len(s.phi) < 3:
            raise InputError(f"level z = {s.z:.4f} m has fewer than 3 section points; drop it or lower --levels")
        groups.setdefault((len(s.phi), s.phi.tobytes()), []).append(k)
    residuals: list = [None] * len(sections)
    for members in groups.values():
        phi = sections[members[0]].phi
        rs = np.vstack([sections[k].r for k in members])
        n = len(phi)
        if order < n / 2 and np.allclose(phi, (np.arange(n) + 0.5) * 2 * np.pi / n, rtol=0, atol=1e-12):
            fits = fit_fourier_uniform(rs, order, smoothing=smoothing)  # closed bin-grid sections: FFT
            for k, ser, r in zip(members, fits, rs):
                series[k] = ser
                residuals[k] = float(np.sqrt(np.mean((r - sample_uniform(ser, n)) ** 2)))
            continue
        fits = fit_fourier_many(phi, rs, order, smoothing=smoothing)
        for k, ser in zip(members, fits):
            series[k] = ser
            residuals[k] = fit_residual(ser, sections[k].phi, sections[k].r)
    return order, series, residuals


def _on_grid(section: Section) -> np.ndarray:
    """A section's outer profile on the 720-ray grid (NaN where it has no crossing)."""
    if len(section.phi) == ENVELOPE_PHI and np.allclose(section.phi, _grid(ENVELOPE_PHI), rtol=0, atol=1e-12):
        return section.r
    return binned_profile(section.phi, section.r)


def _grid(n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) * 2 * np.pi / n


def _surface_with_rim(z_levels, series: list[FourierSeries], meta: SampleMeta) -> DrapeSurface:
    """Bezier surface through the pedestal rim (z = 0, R = pedestal radius) and the fitted level curves."""
    z = np.asarray(z_levels, dtype=float)
    order = np.argsort(-z)
    rows = [np.full(SURFACE_PHI, meta.pedestal_radius_m)] + [sample_uniform(series[i], SURFACE_PHI, 0.0) for i in order]
    zs = np.concatenate([[0.0], z[order]])
    if np.any(np.diff(zs) >= 0):
        raise InputError("levels must be distinct heights below the pedestal top (z < 0)")
    return build_surface(zs, np.vstack(rows))


def binned_profile(phi: np.ndarray, r: np.ndarray, bins: int = ENVELOPE_PHI) -> np.ndarray:
    """The outer profile of measured polar points on the ray grid phi_k = (k + 1/2) 2 pi / bins: the
    larger of the largest r in each bin and the linear interpolation between neighbouring points; NaN
    inside gaps (spacings more than 4 x the median spacing) and where there are no points."""
    phi = np.mod(np.asarray(phi, dtype=float), 2 * np.pi)
    r = np.asarray(r, dtype=float)
    out = np.full(bins, -np.inf)
    if len(phi) == 0:
        return np.full(bins, np.nan)
    k = np.floor(phi / (2 * np.pi) * bins).astype(int) % bins
    np.maximum.at(out, k, r)
    if len(phi) >= 3:
        order = np.argsort(phi)
        ps, rs = phi[order], r[order]
        ps = np.concatenate([ps[-1:] - 2 * np.pi, ps, ps[:1] + 2 * np.pi])
        rs = np.concatenate([rs[-1:], rs, rs[:1]])
        grid = (np.arange(bins) + 0.5) * 2 * np.pi / bins
        j = np.clip(np.searchsorted(ps, grid), 1, len(ps) - 1)
        step = ps[j] - ps[j - 1]
        t = np.where(step > 0, (grid - ps[j - 1]) / np.where(step > 0, step, 1.0), 0.0)
        interp = rs[j - 1] + t * (rs[j] - rs[j - 1])
        ok = step <= 4 * np.median(np.diff(ps))
        out = np.where(ok, np.maximum(out, interp), out)
    out[~np.isfinite(out)] = np.nan
    return out


def surface_outline(surface: DrapeSurface, raw: np.ndarray, extra_rows: int = 0) -> np.ndarray:
    """The outline of the reconstructed surface seen from above, on the 720-ray grid.

    At each angle the outline is the surface at the level whose *measured* section reaches farthest
    (``raw`` (L, 720): the levels' outer profiles, top to bottom, NaN where unmeasured; among equal radii,
    as where the hem curtain closes several levels, the lowest level). Taking the max of the fitted level
    curves instead would add up the fits' ripples wherever levels nearly coincide (+0.45 DC points on
    average with 10 evenly spaced levels). Angles no level measured take the max over the level curves.
    ``extra_rows``: rows of the surface below the measured levels (the hem continuation); they enter the
    outline by a max, being derived, not measured. The surface's first row is the pedestal rim.
    """
    values = surface.level_values(raw.shape[1])  # (1 + L + extra, 720)
    measured = values[1:1 + len(raw)]
    filled = np.where(np.isfinite(raw), raw, -np.inf)
    best = np.max(filled, axis=0)
    # the lowest level within 0.1 um of the farthest one
    near = filled >= best[None, :] - 1e-7
    idx = len(raw) - 1 - np.argmax(near[::-1], axis=0)
    outline = measured[idx, np.arange(raw.shape[1])]
    unmeasured = ~np.isfinite(best)
    outline[unmeasured] = measured[:, unmeasured].max(axis=0)
    if extra_rows:
        outline = np.maximum(outline, values[1 + len(raw):].max(axis=0))
    return outline


def analyse_mesh(mesh, meta: SampleMeta | None = None, levels=DEFAULT_LEVELS, order: int | None = None,
                 bins: int = DEFAULT_BINS, smoothing: float = DEFAULT_SMOOTHING, shadow: str = "raster",
                 name: str = "mesh", check: bool = True) -> CaptureAnalysis:
    """Measure one drape mesh (trimesh, pedestal frame, metres). ``levels``: a count (the level rule of
    :func:`scanner_io.sections.choose_levels`) or explicit heights (m, < 0); explicit levels below the
    drape's lowest point cut the hem curtain, i.e. they are the outline of the hem (fixed absolute levels
    for comparing drapes of different depths, Eq. 9)."""
    t0 = time.perf_counter()
    meta = meta or SampleMeta()
    if check:
        check_drape_mesh(mesh, meta, name=name)
    vertices = np.asarray(mesh.vertices, dtype=float)
    hem = hem_edges(mesh)
    hem_top = float(vertices[np.unique(hem), 2].max()) if len(hem) else None
    if np.ndim(levels) == 0:
        z_levels = choose_levels(float(vertices[:, 2].min()), int(levels))
    else:
        z_levels = np.asarray(levels, dtype=float)
    if np.any(z_levels >= 0):
        raise InputError("levels must lie below the pedestal top (z < 0, metres)")
    sections = slice_levels(mesh, z_levels, bins=bins, curtain=True, hem=hem)
    empty = [s.z for s in sections if len(s.phi) == 0]
    if empty:
        raise InputError(f"level z = {empty[0]:.4f} m is below the drape (lowest point "
                         f"{float(mesh.vertices[:, 2].min()):.4f} m); choose levels inside the drape")
    chosen, series, residuals = _fit_levels(sections, order, smoothing)
    surface = _surface_with_rim(z_levels, series, meta)
    order_z = np.argsort(-z_levels)
    raw = np.vstack([_on_grid(sections[i]) for i in order_z])
    env_phi, env_r = _grid(ENVELOPE_PHI), surface_outline(surface, raw)
    dc_surface = drape_coefficient(polar_area(env_r), meta.sample_diameter_m, meta.pedestal_diameter_m)
    dc_mesh = drape_coefficient(shadow_area_mesh(mesh, method=shadow, pedestal_radius_m=meta.pedestal_radius_m),
                                meta.sample_diameter_m, meta.pedestal_diameter_m)
    tri = vertices[np.asarray(mesh.faces)]
    mesh_area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    analysis = CaptureAnalysis(
        name=name, meta=meta, sections=sections, series=series, residuals_m=residuals, order=chosen,
        surface=surface, envelope_phi=env_phi, envelope_r=env_r, nodes=find_nodes(env_r),
        dc_surface=dc_surface, dc_mesh=dc_mesh, drape_height_m=float(-vertices[:, 2].min()),
        mesh_area_m2=mesh_area, hem_top_z_m=hem_top)
    analysis.seconds = time.perf_counter() - t0
    return analysis


def measure_mesh(mesh, meta: SampleMeta | None = None, **options) -> dict:
    """One capture's ``measure`` JSON (DESIGN §5) from a drape mesh; options as :func:`analyse_mesh`."""
    return analyse_mesh(mesh, meta, **options).to_dict()


def _as_sections(z_levels, sections) -> list[Section]:
    if z_levels is None:
        z_levels = [getattr(s, "z", None) for s in sections]
    z_levels = list(z_levels)
    if len(z_levels) != len(sections):
        raise InputError(f"{len(z_levels)} levels but {len(sections)} sections")
    out = []
    for z, s in zip(z_levels, sections):
        if z is None or not math.isfinite(float(z)) or float(z) >= 0:
            raise InputError(f"level heights must be finite and below the pedestal top (z < 0 m), got {z}")
        if isinstance(s, Section):
            out.append(Section.from_polar(float(z), s.phi, s.r) if s.segments is None else s)
        else:
            phi, r = s
            out.append(Section.from_polar(float(z), phi, r))
    return out


def analyse_sections(z_levels, sections, meta: SampleMeta | None = None, order: int | None = None,
                     smoothing: float = DEFAULT_SMOOTHING, name: str = "sections",
                     extrapolate_hem: bool = True, curtain: np.ndarray | None = None) -> CaptureAnalysis:
    """Measure a drape known only by its sections (the scanner). ``sections``: one ``(phi, r)`` pair of
    arrays (rad, m) or :class:`Section` per level; ``z_levels`` their heights (m, < 0; None to take
    ``Section.z``). The shadow is the outline of the surface, continued below the lowest level to the
    hem by the inextensible-meridian rule when the levels stop above it (see the module notes).
    ``curtain``: (levels, bins) bool, in the order of ``z_levels``, the angles phi_k = (k + 1/2) 2 pi / bins
    of each level that the hem's curtain closed (the scanner's open arcs below the hem); the surface's
    area then leaves the curtain out (:func:`cloth_area`)."""
    t0 = time.perf_counter()
    meta = meta or SampleMeta()
    secs = _as_sections(z_levels, sections)
    top_down = np.argsort([-s.z for s in secs], kind="stable")  # the order of secs after the sort below
    if curtain is not None:
        curtain = np.asarray(curtain, dtype=bool)
        if curtain.ndim != 2 or len(curtain) != len(secs):
            raise InputError(f"curtain mask: need one row per level ({len(secs)}), got shape {curtain.shape}")
    r_all = np.concatenate([s.r for s in secs])
    if r_all.max() > 1.5 * meta.sample_radius_m:
        raise InputError(f"section radii reach {r_all.max():.4g}, beyond the sample radius {meta.sample_radius_m} m: "
                         f"give radii in metres")
    secs.sort(key=lambda s: -s.z)
    z_levels = np.array([s.z for s in secs])
    chosen, series, residuals = _fit_levels(secs, order, smoothing)
    surface = _surface_with_rim(z_levels, series, meta)
    hem_z, height = None, -float(z_levels.min())
    extended = _extend_meridians(surface, meta) if extrapolate_hem else None
    if extended is not None:
        surface, hem_z, lowest = extended
        height = -lowest
    if curtain is None:
        area = surface.area()
    else:
        area = cloth_area(surface, z_levels, curtain[top_down])
    raw = np.vstack([binned_profile(sec.phi, sec.r) for sec in secs])  # secs are sorted top to bottom
    env_phi, env_r = _grid(ENVELOPE_PHI), surface_outline(surface, raw, extra_rows=int(extended is not None))
    dc = drape_coefficient(polar_area(env_r), meta.sample_diameter_m, meta.pedestal_diameter_m)
    analysis = CaptureAnalysis(
        name=name, meta=meta, sections=secs, series=series, residuals_m=residuals, order=chosen,
        surface=surface, envelope_phi=env_phi, envelope_r=env_r, nodes=find_nodes(env_r), dc_surface=dc,
        drape_height_m=height, surface_area_m2=area, hem_extrapolated_to_z_m=hem_z)
    analysis.seconds = time.perf_counter() - t0
    return analysis


def cloth_area(surface: DrapeSurface, z_levels: np.ndarray, curtain: np.ndarray, n_phi: int = 720,
               samples_per_cell: int = 8) -> float:
    """The surface's area (m^2) without the hem's curtain: the scanner closes a level's open arcs below the hem
    with a vertical wall hanging from it (``merge.curtain_profiles``), which the surface passes through but which
    is not cloth. ``z_levels`` (L,) top down and ``curtain`` (L, bins) bool at phi_k = (k + 1/2) 2 pi / bins say
    which angles of each measured level are curtain; between two levels the curtain's share is interpolated
    linearly in z (the hem lies somewhere between a cloth angle and the curtain angle below it), above the first
    measured level (the rim, the flat top) there is none, and below the last it is the last level's. The demo
    scan's six levels, 0-82 % curtain at the bottom three, counted about 7 % of the sample's area as cloth."""
    z_levels = np.asarray(z_levels, dtype=float)
    curtain = np.asarray(curtain, dtype=float)
    mesh = surface.to_trimesh(n_phi, samples_per_cell, top_disc=True)
    centres = mesh.triangles_center
    phi = np.mod(np.arctan2(centres[:, 1], centres[:, 0]), TWO_PI)
    k = np.minimum((phi / (TWO_PI / curtain.shape[1])).astype(int), curtain.shape[1] - 1)
    # the share of curtain at each face: 0 above the first measured level, linear between levels, flat below
    zs = np.concatenate([[0.0], z_levels])
    share_rows = np.vstack([np.zeros((1, curtain.shape[1])), curtain])
    z = np.clip(centres[:, 2], zs[-1], 0.0)
    j = np.clip(np.searchsorted(-zs, -z, side="right") - 1, 0, len(zs) - 2)
    t = np.where(zs[j + 1] < zs[j], (zs[j] - z) / (zs[j] - zs[j + 1]), 0.0)
    share = (1.0 - t) * share_rows[j, k] + t * share_rows[j + 1, k]
    return float(np.sum(mesh.area_faces * (1.0 - share)))


def _extend_meridians(surface: DrapeSurface, meta: SampleMeta) -> tuple[DrapeSurface, float, float] | None:
    """Continue the surface below its lowest level by the inextensible-meridian rule.

    A radial thread of the sample runs from the pedestal rim to the hem and keeps its length
    (R_sample - R_pedestal) when it drapes. Per angle, the meridian through the rim and the level
    curves is continued straight along its last segment until it has that length; its end is the hem.
    The extended surface gets one more row at the mean hem height holding the hem radii. Returns the
    surface, the mean and the lowest hem height, or None when every meridian is already long enough.
    """
    z = surface.z
    phi = np.arange(surface.n_phi) * 2 * np.pi / surface.n_phi
    rows = surface(phi[None, :], z[:, None])
    seg = np.hypot(np.diff(rows, axis=0), np.diff(z)[:, None])
    remaining = (meta.sample_radius_m - meta.pedestal_radius_m) - seg.sum(axis=0)
    if np.all(remaining <= 1e-6):
        return None
    remaining = np.maximum(remaining, 0.0)
    dr, dz = rows[-1] - rows[-2], z[-1] - z[-2]
    length = np.hypot(dr, dz)
    hem_r = rows[-1] + remaining * dr / length
    hem_z = z[-1] + remaining * dz / length
    z_row = float(hem_z.mean())
    if z_row >= z[-1] - 1e-6:
        z_row = z[-1] - 1e-6
    return build_surface(np.concatenate([z, [z_row]]), np.vstack([rows, hem_r])), z_row, float(hem_z.min())


def measure_sections(z_levels, sections, meta: SampleMeta | None = None, **options) -> dict:
    """One capture's ``measure`` JSON from sections alone; options as :func:`analyse_sections`."""
    return analyse_sections(z_levels, sections, meta, **options).to_dict()


def summarise(captures: list[dict]) -> dict:
    """Repeatability over the captures of a sample set: DC mean and SD (sample SD, ddof = 1), node-count
    distribution, DC by node count, and the mesh-vs-surface DC agreement where both exist."""
    dc = np.array([c["dc_percent"] for c in captures], dtype=float)
    nodes = [int(c["nodes"]) for c in captures]
    counts: dict[str, int] = {}
    for n in sorted(set(nodes)):
        counts[str(n)] = nodes.count(n)
    by_nodes = {}
    for n in sorted(set(nodes)):
        vals = dc[[k for k, m in enumerate(nodes) if m == n]]
        by_nodes[str(n)] = {"captures": int(len(vals)), "dc_percent_mean": float(vals.mean()),
                            "dc_percent_sd": float(vals.std(ddof=1)) if len(vals) > 1 else None}
    out = {"captures": len(captures), "dc_percent_mean": float(dc.mean()),
           "dc_percent_sd": float(dc.std(ddof=1)) if len(dc) > 1 else 0.0,
           "nodes_counts": counts, "nodes_mean": float(np.mean(nodes)), "dc_by_nodes": by_nodes}
    checked = [c["area_check_ok"] for c in captures if c.get("area_check_ok") is not None]
    if checked:
        out["area_check_failed"] = int(sum(1 for ok in checked if not ok))
    agree = [c["dc_agreement_points"] for c in captures if c.get("dc_agreement_points") is not None]
    if agree:
        agree = np.abs(np.array(agree))
        out["dc_agreement"] = {"captures": int(len(agree)), "max_abs_points": float(agree.max()),
                               "mean_abs_points": float(agree.mean()),
                               "fraction_within_0p5": float(np.mean(agree <= 0.5))}
    return out


def measure_sample_set(sample_set: SampleSet, progress: bool = False, **options) -> dict:
    """The ``measure`` JSON of a whole sample set: ``{"captures": [...], "summary": {...}, "meta": ...}``.

    Captures with a mesh go through :func:`analyse_mesh`; captures with sections only (scan folders)
    through :func:`analyse_sections`. ``progress`` prints one line per capture to stderr.
    """
    if not sample_set.captures:
        raise InputError(f"{sample_set.source or 'sample set'}: no captures to measure")
    results = []
    t0 = time.perf_counter()
    for k, cap in enumerate(sample_set.captures):
        if cap.mesh is not None:
            res = measure_mesh(cap.mesh, sample_set.meta, name=cap.name, check=False, **options)
        elif cap.sections is not None:
            sec_opts = {k2: v for k2, v in options.items() if k2 in ("order", "smoothing")}
            res = measure_sections(None, cap.sections, sample_set.meta, name=cap.name, **sec_opts)
        else:
            raise InputError(f"capture {cap.name} has neither a mesh nor sections")
        results.append(res)
        if progress:
            sys.stderr.write(f"[{k + 1}/{len(sample_set.captures)}] {cap.name}: DC {res['dc_percent']:.1f} %, "
                             f"{res['nodes']} nodes ({time.perf_counter() - t0:.1f} s)\n")
    return {"source": sample_set.source, "meta": sample_set.meta.to_dict(), "captures": results,
            "summary": summarise(results)}
