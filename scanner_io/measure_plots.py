"""Report plots of ``workbench measure --report DIR``: per capture, the sections over their Fourier fits,
the outline with its nodes, and the harmonic spectrum per level; per sample set, DC and node counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scanner_io.atomic import atomic_write


def _figure(*args, **kwargs):
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt, plt.subplots(*args, **kwargs)


def _save(fig, plt, path: Path) -> Path:
    def write(tmp: Path):
        fig.savefig(tmp, format="png", dpi=90)
    from scanner_io.surface import readable
    try:
        return readable(atomic_write(path, write))
    finally:
        plt.close(fig)


def plot_capture(analysis, path: str | Path) -> Path:
    """Three panels: R(phi) of every level (points) with its Fourier fit (line); the top view of the
    outline with the counted nodes; the amplitude per harmonic of every level (log scale)."""
    plt, (fig, axes) = _figure(1, 3, figsize=(16, 5))
    ax, top, spec = axes
    cmap = plt.get_cmap("viridis")
    grid = np.linspace(0, 2 * np.pi, 721)
    n = len(analysis.sections)
    for k, (sec, ser) in enumerate(zip(analysis.sections, analysis.series)):
        colour = cmap(k / max(1, n - 1))
        ax.plot(np.degrees(sec.phi), 1000 * sec.r, ".", ms=1.5, color=colour)
        ax.plot(np.degrees(grid), 1000 * ser(grid), "-", lw=0.8, color=colour, label=f"z = {1000 * sec.z:.1f} mm")
        amp = 1000 * ser.amplitude()
        spec.semilogy(np.arange(1, len(amp)), np.maximum(amp[1:], 1e-4), "-o", ms=2, lw=0.8, color=colour)
    ax.set_xlabel("phi (deg)")
    ax.set_ylabel("R (mm)")
    ax.set_title(f"{analysis.name}: sections (dots) and Fourier fits, order {analysis.order}", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    phi, r = analysis.envelope_phi, analysis.envelope_r
    top.plot(1000 * r * np.cos(phi), 1000 * r * np.sin(phi), "-", color="k", lw=1, label="outline (surface)")
    meta = analysis.meta
    for rad, style in ((meta.pedestal_radius_m, ":"), (meta.sample_radius_m, "--")):
        top.plot(1000 * rad * np.cos(grid), 1000 * rad * np.sin(grid), style, color="grey", lw=0.8)
    for node in analysis.nodes:
        top.plot(1000 * node.r_peak_m * np.cos(node.phi), 1000 * node.r_peak_m * np.sin(node.phi), "rv", ms=6)
    dc = analysis.dc_percent
    extra = "" if analysis.dc_mesh is None else f" (surface {analysis.dc_surface:.2f} %)"
    top.set_title(f"DC {dc:.2f} %{extra}, {len(analysis.nodes)} nodes", fontsize=9)
    top.set_aspect("equal")
    top.set_xlabel("x (mm)")
    top.set_ylabel("y (mm)")
    spec.set_xlabel("harmonic i")
    spec.set_ylabel("amplitude sqrt(a_i^2 + b_i^2) (mm)")
    spec.set_title("spectrum per level (colour = level, top to bottom)", fontsize=9)
    fig.tight_layout()
    return _save(fig, plt, Path(path))


def plot_summary(captures: list[dict], path: str | Path) -> Path:
    """DC per capture (coloured by node count) and the node-count histogram of a sample set."""
    plt, (fig, (left, right)) = _figure(1, 2, figsize=(11, 4))
    dc = np.array([c["dc_percent"] for c in captures])
    nodes = np.array([c["nodes"] for c in captures])
    sc = left.scatter(np.arange(len(dc)), dc, c=nodes, cmap="viridis", s=18)
    fig.colorbar(sc, ax=left, label="nodes")
    left.axhline(dc.mean(), color="k", lw=0.8)
    left.set_xlabel("capture")
    left.set_ylabel("DC (%)")
    left.set_title(f"DC {dc.mean():.1f} +- {dc.std(ddof=1) if len(dc) > 1 else 0:.1f} %", fontsize=9)
    values, counts = np.unique(nodes, return_counts=True)
    right.bar(values, counts)
    right.set_xlabel("nodes")
    right.set_ylabel("captures")
    fig.tight_layout()
    return _save(fig, plt, Path(path))
