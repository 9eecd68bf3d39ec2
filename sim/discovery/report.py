"""The discover report: plots (matplotlib, Agg) and one HTML page beside them.

Pictures: measured against simulated sections of the median capture (the base drape rotated onto it,
harmonics 1-2 kept in place), the residual spectrum (rms amplitude per harmonic, measured and simulated,
and the locked residuals per level), the per-capture 1st and 2nd harmonics in the complex plane (a locked
pattern is a cluster away from 0, noise a cloud around it), and the held-out errors of the candidates.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from scanner_io.atomic import atomic_write_text
from sim.discovery.residuals import harmonic_stack, to_material_frame


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _evaluate(level: dict, phi: np.ndarray) -> np.ndarray:
    a, b = np.asarray(level["a"]), np.asarray(level["b"])
    k = np.arange(1, len(a))
    return a[0] / 2 + np.cos(np.outer(phi, k)) @ a[1:] + np.sin(np.outer(phi, k)) @ b[1:]


def plot_sections(path: Path, captures: Sequence[dict], base: Sequence[dict]) -> Path:
    from sim.fitting.objective import rms_radial_error, rotate_levels, rotation_aligned_difference

    plt = _plt()
    rms = []
    aligned = []
    for c in captures:
        best = min(base, key=lambda s: rotation_aligned_difference(c["levels"], s["levels"]).difference)
        al = rotation_aligned_difference(c["levels"], best["levels"])
        aligned.append(rotate_levels(best["levels"], al.rotation_rad, al.reflected))
        rms.append(rms_radial_error(c["levels"], aligned[-1]))
    k = int(np.argsort(rms)[len(rms) // 2])
    phi = np.linspace(0, 2 * np.pi, 361)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (m, s) in enumerate(zip(captures[k]["levels"], aligned[k])):
        color = plt.cm.viridis(i / max(len(aligned[k]) - 1, 1))
        ax.plot(np.degrees(phi), 1000 * _evaluate(m, phi), color=color, label=f"z = {1000 * m['z_m']:.0f} mm")
        ax.plot(np.degrees(phi), 1000 * _evaluate(s, phi), color=color, ls="--")
    ax.set(xlabel="phi (deg, pedestal frame)", ylabel="R (mm)",
           title=f"{captures[k].get('name', 'capture')}: measured (solid) vs base simulation (dashed), "
                 f"rms {1000 * rms[k]:.1f} mm")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_spectrum(path: Path, spectrum: dict) -> Path:
    plt = _plt()
    m = np.asarray(spectrum["measured_rms_amplitude_mm"])  # (L, n)
    s = np.asarray(spectrum["simulated_rms_amplitude_mm"])
    locked = np.asarray(spectrum["locked_residual_mm"])
    k = np.arange(1, m.shape[1] + 1)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.bar(k - 0.2, m.mean(axis=0), 0.4, label="measured")
    a1.bar(k + 0.2, s.mean(axis=0), 0.4, label="base simulation")
    a1.set(xlabel="harmonic k", ylabel="rms amplitude over captures, mean over levels (mm)", title="spectrum")
    a1.legend()
    z = 1000 * np.asarray(spectrum["levels_z_m"])
    for kk in spectrum["locked_harmonics"]:
        a2.plot(z, locked[:, kk - 1], "o-", label=f"k = {kk} (re-drape mean, locked)")
    a2.plot(z, np.abs(spectrum["mean_radius_residual_mm"]), "s-", label="mean radius")
    a2.set(xlabel="level z (mm)", ylabel="|measured - simulated| (mm)", title="residuals per level")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_locked(path: Path, captures: Sequence[dict], warp_angle_deg: float) -> Path:
    plt = _plt()
    _, c = harmonic_stack(captures, 2)
    mat = to_material_frame(c, math.radians(warp_angle_deg))
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    for ax, data, title in ((axes[0], c[:, :, 0].sum(axis=1), "k = 1, pedestal frame"),
                            (axes[1], mat[:, :, 1].sum(axis=1), "k = 2, material frame (warp = +x)")):
        ax.scatter(1000 * data.real, 1000 * data.imag, s=14, label="captures (level sum)")
        mean = data.mean()
        ax.scatter([1000 * mean.real], [1000 * mean.imag], marker="x", s=80, c="r", label="mean")
        lim = 1000 * max(np.abs(data).max(), 1e-4) * 1.1
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal", xlabel="Re c (mm)", ylabel="Im c (mm)", title=title)
        ax.axhline(0, lw=0.5, c="k")
        ax.axvline(0, lw=0.5, c="k")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_candidates(path: Path, result: dict) -> Path:
    plt = _plt()
    names = ["base"] + [c["cause"] for c in result["candidates"]] + ["repeatable (noise floor)"]
    values = [result["baseline"]["rms_radial_mm"]] + [c.get("rms_radial_mm", float("nan")) for c in result["candidates"]] + \
             [result["repeatable_residual"]["rms_radial_mm"]]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(range(len(names)), values, color=["grey"] + ["C0" if c["significant"] else "C1"
                                                        for c in result["candidates"]] + ["k"])
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set(ylabel="held-out rms of harmonics 1-2 (mm)", title=f"verdict: {result['verdict']['cause']}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _table(rows: list[dict], keys: Sequence[str]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, dict):
            return ", ".join(f"{k} {fmt(x)}" for k, x in v.items())
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
    body = "".join("<tr>" + "".join(f"<td>{fmt(r.get(k, ''))}</td>" for k in keys) + "</tr>" for r in rows)
    return f"<table border=1 cellpadding=3><tr>{head}</tr>{body}</table>"


def write_report(folder: Path, result: dict, captures: Sequence[dict], base_captures: Sequence[dict]) -> Path:
    """Write the plots and index.html into ``folder``; returns the page's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    plot_sections(folder / "sections.png", captures, base_captures)
    plot_spectrum(folder / "spectrum.png", result["residual_spectrum"])
    plot_locked(folder / "locked_harmonics.png", captures, result["warp_angle_deg"])
    plot_candidates(folder / "candidates.png", result)
    v = result["verdict"]
    b = result["baseline"]
    locking = [{"harmonic": k, **{x: t[x] for x in ("reference", "rayleigh_rbar", "rayleigh_p", "hotelling_p",
                                                      "mean_direction_deg", "locked")},
                "mean_amplitude_mm": 1000 * t["mean_amplitude_m"]} for k, t in result["locking"].items()]
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>Discovery report</title></head><body>
<h1>Model-discrepancy discovery</h1>
<p>Input: {html.escape(str(result.get('input', {}).get('path', '')))}, {result['captures']} captures,
levels {', '.join(f'{1000 * z:.0f}' for z in result['levels_z_m'])} mm, declared warp {result['warp_angle_deg']:.1f} deg.</p>
<h2>Verdict: {html.escape(v['cause'])}</h2>
<p>Parameters: {html.escape(json.dumps(v.get('params', {})))}; standard errors (jackknife over captures):
{html.escape(json.dumps(v.get('params_se', {})))}; held-out gain {v['gain']:.3f}.
Also significant: {html.escape(', '.join(v.get('also_significant', [])) or 'none')}. {html.escape(v.get('note', ''))}</p>
<h2>What the base simulation gets wrong</h2>
<p>Base: {html.escape(b['model'])}, bending length {1000 * b['bending_length_m']:.1f} mm
({html.escape(str(b['bending_length_source']))}). Held-out rms of harmonics 1-2: {b['rms_radial_mm']:.2f} mm;
capture-to-capture noise floor {b['noise_rms_radial_mm']:.2f} mm.</p>
{_table(b['largest_residuals'], ['z_m', 'harmonic', 'locked', 'measured_mm', 'simulated_mm', 'residual_mm', 'phase_deg'])}
<p><img src="sections.png"><br><img src="spectrum.png"></p>
<h2>Repeatability across captures</h2>
{_table(locking, ['harmonic', 'reference', 'rayleigh_rbar', 'rayleigh_p', 'hotelling_p', 'mean_direction_deg', 'mean_amplitude_mm', 'locked'])}
<p><img src="locked_harmonics.png"></p>
<h2>Candidates ({html.escape(b.get('compared', 'held out'))})</h2>
<p>off_centre with method "placement" is judged on the placement offsets read off the meshes (its gain is on
those); causes are ranked by the held-out locked-harmonic error they remove (held_out_reduction_mm2).
nonlinear_bending and bias_shear_softness (method "profile") move no locked harmonic: they are fitted jointly
with the bending length on the mean radius and the node-harmonic rms per level, their gain and held-out
error (in noise units) are against the bending length alone, and one is named only when no locked cause is.</p>
{_table(result['candidates'], ['cause', 'method', 'params', 'params_se', 'rms_radial_mm', 'held_out_error', 'gain', 'gain_penalised', 'held_out_reduction_mm2', 'signature_p', 'significant'])}
{"<p>Not evaluated: " + html.escape('; '.join(f"{x['cause']}: {x['reason']}" for x in result['not_evaluated'])) + "</p>" if result['not_evaluated'] else ""}
<p><img src="candidates.png"></p>
</body></html>
"""
    out = folder / "index.html"
    atomic_write_text(out, page)
    return out
