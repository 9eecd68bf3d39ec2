"""Perfect-scanner study of level plans (docs/imaging.md, benchmarks/results/imaging_accuracy.md notes).

Exact mesh slices (no imaging) of 30 cusick_bdp captures (fabrics 1-10, captures 0, 20, 40) go through the
scan's own merge, hem curtain and geometry core (scanner_io.merge.curtain_profiles, measure.analyse_sections),
for several level plans; DC error against the mesh's own shadow. Results: imaging_levelplan_study.json
(plan -> DC error per capture, points). Run: PYTHONPATH=. python benchmarks/results/imaging_levelplan_study.py
(about 25 CPU-minutes). Plans: rig = the rig's 10 levels; preN = N levels evenly from -3 mm to the lowest
2-mm pre-pass height that still hits fabric; rig+band5 = what levelplan.refine_levels does (rig levels down
to the hem bottom, one below, 5 across the band); up4+band6 = 4 levels above the band, 6 across it.
Hem extrapolation: merge.hem_increments (the pipeline's 'measured' mode). This version runs the two plans
that matter through the same steps as process_scan (curtain, gap fill and resampling for fine bins,
analyse_sections): rig (10 levels, 720 bins) and pre20 (20 levels evenly to the hem bottom, 2880 bins);
the other plans in the JSON (720 bins, envelope DC) came from its first version (git history, 922fc4a).
"""
import json
import numpy as np
from workbench.bench.scan import load_capture
from scanner_io.sections import slice_levels
from scanner_io.merge import MergedSection, curtain_profiles, angular_coverage
from scanner_io.measure import analyse_sections
from scanner_io.metrics import drape_coefficient, shadow_area_mesh
from scanner_io.meshio import SampleMeta

RIG = np.array([-0.003, -0.00933, -0.01567, -0.022, -0.02833, -0.03467, -0.041, -0.04733, -0.05367, -0.06])

def points(sec, step=1e-4):
    if sec.segments is None or len(sec.segments) == 0:
        return np.zeros((0, 2))
    a, b = sec.segments[:, 0, :2], sec.segments[:, 1, :2]
    L = np.linalg.norm(b - a, axis=1)
    n = np.maximum(1, np.ceil(L / step).astype(int))
    out = [a]
    for k in range(1, n.max()):
        sel = n > k
        t = (k / n[sel])[:, None]
        out.append(a[sel] + t * (b[sel] - a[sel]))
    return np.vstack(out)

def merged_at(mesh, zs):
    secs = slice_levels(mesh, zs, curtain=False)
    out = []
    for z, s in zip(zs, secs):
        xy = points(s)
        phi = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2*np.pi) if len(xy) else np.zeros(0)
        out.append(MergedSection(float(z), xy, np.zeros(len(xy), int), angular_coverage(phi)))
    return out

def dc_from(merged, meta, mode="measured"):
    below = sorted(merged, key=lambda m: -m.z)
    lit = [i for i, m in enumerate(below) if len(m.xy) > 0]
    usable = below[: lit[-1] + 2]
    phi_c, r_c, filled = curtain_profiles(usable, hem_extrapolation=mode)
    sections = [(phi_c[np.isfinite(rr)], rr[np.isfinite(rr)]) for rr in r_c]
    a = analyse_sections([m.z for m in usable], sections, meta)
    return a.dc_surface, len(a.nodes)

from scanner_io.merge import resample_profiles


def dc_pipeline(merged, bins):
    below = sorted(merged, key=lambda m: -m.z)
    lit = [i for i, m in enumerate(below) if len(m.xy) > 0]
    usable = below[: lit[-1] + 2]
    phi_c, r_c, filled = curtain_profiles(usable, bins=bins, hem_extrapolation="measured", max_gap_bins=3 if bins > 720 else 0)
    if bins > 720:
        phi_c, r_c, filled = resample_profiles(r_c, filled, bins // 720)
    sections = [(phi_c[np.isfinite(rr)], rr[np.isfinite(rr)]) for rr in r_c]
    a = analyse_sections([m.z for m in usable], sections, SampleMeta())
    return a.dc_surface, len(a.nodes)

if __name__ == "__main__":
    meta = SampleMeta()
    res = {}
    for f in range(1, 11):
        for c in (0, 20, 40):
            mesh = load_capture(f, c)
            dcm = drape_coefficient(shadow_area_mesh(mesh, pedestal_radius_m=meta.pedestal_radius_m))
            grid = -np.arange(0.003, 0.080, 0.002)
            cov = np.array([m.coverage for m in merged_at(mesh, grid)])
            z_low = grid[cov > 0].min()
            row = {}
            for name, zs, bins in (("pre20/2880", np.linspace(-0.003, z_low, 20), 2880), ("rig/720", RIG, 720)):
                try:
                    row[name] = dc_pipeline(merged_at(mesh, zs), bins)[0] - dcm
                except Exception as exc:
                    row[name] = float("nan"); print("err", f, c, name, exc)
            res[f"{f}_{c}"] = {"dcm": dcm, "z_low": float(z_low), "err": row}
            print(f, c, {k: round(v, 2) for k, v in row.items()}, flush=True)
            json.dump(res, open("imaging_levelplan_study_2880.json", "w"), indent=1)
    for n in ("pre20/2880", "rig/720"):
        e = np.array([v["err"][n] for v in res.values()])
        print(n, "within 0.5:", int((abs(e) <= 0.5).sum()), "/", len(e), "max %.2f rms %.2f mean %+.2f" % (np.nanmax(abs(e)), np.sqrt(np.nanmean(e**2)), np.nanmean(e)))
