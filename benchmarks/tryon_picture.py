"""Render two fabrics' settled circular skirts on the same body (docs/img/tryon.png), or with ``--dress``
the shift dress from the front and the side (docs/img/tryon_dress.png).

``python benchmarks/tryon_picture.py [--spacing 0.03] [--length 0.4] [--out docs/img/tryon.png]``
``python benchmarks/tryon_picture.py --dress [--spacing 0.03] [--length 0.5] --out docs/img/tryon_dress.png``
(matplotlib, headless)."""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.params import ClothParams  # noqa: E402
from sim.tryon.tryon import run_tryon  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--spacing", type=float, default=0.03)
    ap.add_argument("--length", type=float, default=0.40)
    ap.add_argument("--out", default="docs/img/tryon.png")
    ap.add_argument("--dress", action="store_true", help="the shift dress (c = 20 mm), front and side views")
    args = ap.parse_args()
    if args.dress:
        return dress_picture(args)
    fig = plt.figure(figsize=(10, 6))
    for k, c in enumerate((0.008, 0.035)):
        r = run_tryon(ClothParams.from_bending_length(c), garment="skirt", spacing=args.spacing,
                      length=args.length, max_steps=8000)
        m = r.metrics
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        keep = r.body.vertices[r.body.faces].mean(axis=1)[:, 2] > 0.35  # legs below the knee add nothing
        ax.plot_trisurf(*r.body.vertices.T, triangles=r.body.faces[keep], color=(0.85, 0.8, 0.75), alpha=0.35,
                        linewidth=0)
        ax.plot_trisurf(*r.positions.T, triangles=r.garment.faces, color=(0.92, 0.47, 0.16) if k == 0 else
                        (0.24, 0.47, 0.86), linewidth=0.1, edgecolor=(0.2, 0.2, 0.2, 0.3), shade=True)
        ax.set_box_aspect((1, 1, 1.1))
        lim = 0.45
        ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim), ax.set_zlim(0.45, 1.4)
        ax.view_init(elev=12, azim=-70)
        ax.set_axis_off()
        ax.set_title(f"c = {c * 1e3:.0f} mm: hem {m['hem_circumference_mm']:.0f} mm around, {m['hem_nodes']} nodes\n"
                     f"strain max {m['strain_principal_max_percent']:.1f} %, 99 % {m['strain_principal_p99_percent']:.1f} % "
                     f"(triangles), max depth in body {m['penetration_max_mm']:.1f} mm",
                     fontsize=9)
        print(c, r.result.converged, r.result.steps,
              {k2: v for k2, v in m.items() if "hem" in k2 or "strain_max" in k2 or "principal" in k2})
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)


def dress_picture(args) -> None:
    r = run_tryon(ClothParams.from_bending_length(0.02), garment="dress", spacing=args.spacing, length=args.length)
    m = r.metrics
    fig = plt.figure(figsize=(10, 6))
    for k, azim in enumerate((-90, 0)):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        keep = r.body.vertices[r.body.faces].mean(axis=1)[:, 2] > 0.35
        ax.plot_trisurf(*r.body.vertices.T, triangles=r.body.faces[keep], color=(0.85, 0.8, 0.75), alpha=0.35,
                        linewidth=0)
        ax.plot_trisurf(*r.positions.T, triangles=r.garment.faces, color=(0.24, 0.47, 0.86), linewidth=0.1,
                        edgecolor=(0.2, 0.2, 0.2, 0.3), shade=True)
        ax.set_box_aspect((1, 1, 1.25))
        ax.set_xlim(-0.4, 0.4), ax.set_ylim(-0.4, 0.4), ax.set_zlim(0.45, 1.45)
        ax.view_init(elev=10, azim=azim)
        ax.set_axis_off()
    fig.suptitle(f"shift dress, c = 20 mm, {args.spacing * 100:g} cm mesh, {r.result.steps} steps"
                 f"{'' if r.result.converged else ' (not settled)'}: hem {m['hem_circumference_mm']:.0f} mm around, "
                 f"max strain {m['strain_principal_max_percent']:.1f} % (99 %: {m['strain_principal_p99_percent']:.1f} %), "
                 f"max depth in body {m['penetration_max_mm']:.1f} mm", fontsize=9)
    print(r.result.converged, r.result.steps, r.result.cpu_seconds,
          {k2: v for k2, v in m.items() if "hem" in k2 or "principal" in k2})
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)


if __name__ == "__main__":
    main()
