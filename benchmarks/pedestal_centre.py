"""Where the pedestal axis lies in the real Cusick meshes' frame (docs/discovery.md, "What a later session should
do", item 6): every capture of the 10 fabrics is cut just below the pedestal top (z = -1, -2, -3 mm), where the
fabric lies over the pedestal's rounded edge, and a circle is fitted to each cut (algebraic least squares). A
fabric in contact with the edge follows the pedestal whatever its own placement, so the -1 mm circle's centre is the
pedestal axis in the mesh frame; deeper cuts start to leave the edge between the folds and drift with the drape.

    PYTHONPATH=. python benchmarks/pedestal_centre.py benchmarks/results/pedestal_centre.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import trimesh

from scanner_io.sections import slice_mesh

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cusick_bdp"
LEVELS_M = (-0.001, -0.002, -0.003)


def circle_fit(xy: np.ndarray) -> tuple[float, float, float, float]:
    """Centre, radius and rms radial residual of the least-squares (Kasa) circle through points (n, 2)."""
    x, y = xy[:, 0], xy[:, 1]
    (cx, cy, k), *_ = np.linalg.lstsq(np.c_[2 * x, 2 * y, np.ones_like(x)], x**2 + y**2, rcond=None)
    radius = float(np.sqrt(k + cx**2 + cy**2))
    residual = np.hypot(x - cx, y - cy) - radius
    return float(cx), float(cy), radius, float(np.sqrt(np.mean(residual**2)))


def capture_circles(vertices: np.ndarray, faces: np.ndarray) -> list[dict]:
    mesh = trimesh.Trimesh(vertices.astype(float), faces, process=False)
    rows = []
    for z in LEVELS_M:
        s = slice_mesh(mesh, z)
        ok = np.isfinite(s.r)
        cx, cy, radius, rms = circle_fit(np.c_[s.r[ok] * np.cos(s.phi[ok]), s.r[ok] * np.sin(s.phi[ok])])
        rows.append({"z_m": z, "cx_mm": cx * 1e3, "cy_mm": cy * 1e3, "radius_mm": radius * 1e3, "rms_mm": rms * 1e3})
    return rows


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = {"what": __doc__.split("\n\n")[0], "levels_z_m": list(LEVELS_M), "fabrics": {}}
    for n in range(1, 11):
        with np.load(DATA / f"fabric_{n:02d}.npz") as d:
            v, f, vs, fs = d["vertices"], d["faces"], d["v_start"], d["f_start"]
            caps = [capture_circles(v[vs[k]:vs[k + 1]], f[fs[k]:fs[k + 1]]) for k in range(len(vs) - 1)]
        summary = []
        for i, z in enumerate(LEVELS_M):
            a = np.array([[c[i]["cx_mm"], c[i]["cy_mm"], c[i]["radius_mm"], c[i]["rms_mm"]] for c in caps])
            summary.append({"z_m": z, "cx_mm_mean": a[:, 0].mean(), "cx_mm_sd": a[:, 0].std(ddof=1),
                            "cy_mm_mean": a[:, 1].mean(), "cy_mm_sd": a[:, 1].std(ddof=1),
                            "radius_mm_mean": a[:, 2].mean(), "rms_mm_mean": a[:, 3].mean(), "captures": len(a)})
        out["fabrics"][f"fabric_{n:02d}"] = {"summary": summary, "captures": caps}
        s = summary[0]
        print(f"fabric_{n:02d} z = -1 mm: centre ({s['cx_mm_mean']:+.2f} ± {s['cx_mm_sd']:.2f}, "
              f"{s['cy_mm_mean']:+.2f} ± {s['cy_mm_sd']:.2f}) mm, R {s['radius_mm_mean']:.2f} mm", flush=True)
    Path(argv[0]).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
