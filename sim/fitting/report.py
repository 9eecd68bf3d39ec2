"""Fit the 10 real fabrics of the shared Cusick data and write the committed table and plots.

    python -m sim.fitting.report [--fabrics 1 2 ...] [--out benchmarks/results] [--seed 0] [--fits GPU_FITS.json]

Writes ``fit_fabrics.json`` (every fit JSON), ``fit_fabrics_floor.json`` (the repeatability floor of the
rms over all captures of each fabric, :mod:`sim.fitting.floor`), ``fit_fabrics.md`` (the tables) and
``fit_fabric_NN.png`` (sections of the median capture against its best simulated drape, per-level rms
against the floor, DC and node-count distributions). Fabrics not named in ``--fabrics`` keep their stored
rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

GOALS = {"dc_points": 2.0, "nodes": 1, "rms_mm": 3.0}


def fit_fabric(path: Path, seed: int = 0, extra: list[str] | None = None) -> dict:
    """Run ``workbench fit`` in this process (Warp initialised once for all fabrics)."""
    from workbench.cli import build_parser

    args = build_parser().parse_args(["fit", str(path), "--json", "-", "--seed", str(seed), *(extra or [])])
    return args._run(args)


def fabric_floor(path: Path, k_best: int = 4) -> dict:
    """The repeatability floor over ALL captures of one fabric_NN.npz, with the specimen split."""
    import numpy as np

    from sim.fitting.capture import FIT_LEVELS_Z_M
    from sim.fitting.floor import repeatability_floor
    from workbench.commands.fit import load_captures

    captures, _ = load_captures(path, FIT_LEVELS_Z_M, 0, progress=False)
    specimens = np.load(path)["sample"]
    return repeatability_floor(captures, specimens=specimens, k_best=k_best)


def plot_fabric(fit: dict, out: Path, title: str, floor: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    q = fit["quality"]
    ex = q["sections_example"]
    fig = plt.figure(figsize=(16, 4))
    ax = fig.add_subplot(1, 4, 1)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(ex["levels"])))
    deg = np.degrees(ex["phi_rad"])
    for lv, col in zip(ex["levels"], colours):
        ax.plot(deg, lv["measured_r_mm"], color=col, lw=1.2, label=f"z = {1000 * lv['z_m']:.0f} mm")
        ax.plot(deg, lv["sim_r_mm"], color=col, lw=1.0, ls="--")
    ax.set_xlabel("phi (deg)")
    ax.set_ylabel("R (mm)")
    ax.legend(fontsize=6, ncol=2)
    ax.set_title(f"{ex['capture']}: measured (solid), best simulated (dashed)\nrms {ex['rms_radial_mm']:.1f} mm",
                 fontsize=8)
    ax4 = fig.add_subplot(1, 4, 2)
    z_mm = [-1000 * lv["z_m"] for lv in ex["levels"]]
    ax4.plot(z_mm, q["rms_radial_mm_per_level"], "o-", color="tab:red", label="sim, best of the seeds")
    ax4.plot(z_mm, q["rms_radial_mm_per_level_seed_mean"], "o--", color="tab:red", label="sim, seed average")
    if floor:
        ax4.plot(z_mm, floor["pair_per_level_mm"], "s-", color="tab:blue", label="real capture vs capture")
        ax4.plot(z_mm, floor["vs_mean_per_level_mm"], "s:", color="tab:blue", label="real capture vs mean")
    ax4.axhline(GOALS["rms_mm"], color="k", lw=0.8, ls=":")
    ax4.set_xlabel("depth below pedestal top (mm)")
    ax4.set_ylabel("rms radial error (mm)")
    ax4.legend(fontsize=6)
    ax4.set_title("rms per level: simulation vs the real repeatability floor", fontsize=8)
    ax2 = fig.add_subplot(1, 4, 3)
    dc_m = q.get("dc_percent_measured_values") or []
    ax2.hist(dc_m, bins=10, color="tab:blue", alpha=0.6, label="measured captures")
    for v in q["dc_percent_sim_values"]:
        ax2.axvline(v, color="tab:red", lw=1)
    ax2.axvline(q["dc_percent_measured"], color="tab:blue", lw=2, ls=":", label="measured mean")
    ax2.set_xlabel("DC (%)")
    ax2.set_title(f"DC measured {q['dc_percent_measured']:.1f} vs sim {q['dc_percent_sim']:.1f} (red)", fontsize=9)
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 4, 4)
    nm, ns = q["nodes_counts_measured"], q["nodes_counts_sim"]
    keys = sorted({int(k) for k in [*nm, *ns]})
    tot_m, tot_s = sum(nm.values()), sum(ns.values())
    ax3.bar([k - 0.2 for k in keys], [nm.get(str(k), 0) / tot_m for k in keys], 0.4, label="measured")
    ax3.bar([k + 0.2 for k in keys], [ns.get(str(k), 0) / tot_s for k in keys], 0.4, label="simulated")
    ax3.set_xlabel("nodes")
    ax3.set_ylabel("fraction")
    ax3.legend(fontsize=7)
    ax3.set_title("node-count distribution", fontsize=9)
    p = fit["params"]
    fig.suptitle(f"{title}: c = {1000 * p['bending_length_m']:.1f} ± {1000 * (p['bending_length_sd_m'] or 0):.1f} mm "
                 f"(capture spread), ratio {p['bending_ratio']:.2f}, model {fit['model']}"
                 + (f", node stage: shear_ratio {p['shear_ratio']:g}, softening {p['softening']:g}"
                    if "shear_ratio" in p else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


def goals_met(fit: dict) -> dict:
    q = fit["quality"]
    return {"dc": abs(q["dc_percent_sim"] - q["dc_percent_measured"]) <= GOALS["dc_points"],
            "nodes": abs(q["nodes_sim"] - q["nodes_measured"]) <= GOALS["nodes"],
            "rms": q["rms_radial_mm"] <= GOALS["rms_mm"]}


def table(fits: dict) -> str:
    lines = ["| fabric | model | c (mm) ± capture SD (± SE) | ratio ± SD | axis (deg) | DC meas ± SD | DC sim | "
             "nodes meas (mode) | nodes sim (mode) | rms best seed (mm) | rms seed avg | rms floor: real best of k | "
             "mean-shape rms | goals met (DC/nodes/rms) | node stage | grid (mm) | sims | s (CPU s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, f in fits.items():
        p, q = f["params"], f["quality"]
        ok = goals_met(f)
        sd = p.get("bending_ratio_sd")
        ratio = (f"{p['bending_ratio']:.2f} ± {'n/d' if sd is None else f'{sd:.2f}'}" if f["model"] == "orthotropic"
                 else "1 (isotropic)")
        fl = q.get("rms_floor")
        floor = f"{fl['best_of_k_mm']:.1f} (k = {fl['k_best']})" if fl else "n/a"
        cpu = f" ({f['cpu_seconds']:.0f})" if "cpu_seconds" in f else ""
        lines.append(
            f"| {name} | {f['model']} | {1000 * p['bending_length_m']:.2f} ± {_mm(p['bending_length_sd_m'])} "
            f"(± {_mm(p['bending_length_se_m'])}) | {ratio} | {p['bending_axis_deg']:.0f} | "
            f"{q['dc_percent_measured']:.1f} ± {q['dc_percent_measured_sd']:.1f} | "
            f"{q['dc_percent_sim']:.1f} | {_fmt_counts(q['nodes_counts_measured'])} ({q['nodes_measured']}) | "
            f"{_fmt_counts(q['nodes_counts_sim'])} ({q['nodes_sim']}) | {q['rms_radial_mm']:.1f} | "
            f"{q.get('rms_radial_mm_seed_mean', float('nan')):.1f} | {floor} | "
            f"{q.get('rms_mean_shape_mm', float('nan')):.1f} | "
            f"{'yes' if ok['dc'] else 'NO'}/{'yes' if ok['nodes'] else 'NO'}/{'yes' if ok['rms'] else 'NO'} | "
            f"{_node_stage(f)} | {_grid(f)} | {f['simulations']} | {f['seconds']:.0f}{cpu} |")
    n = len(fits)
    met = {k: sum(goals_met(f)[k] for f in fits.values()) for k in ("dc", "nodes", "rms")}
    lines.append("")
    lines.append(f"Goals met: DC {met['dc']}/{n}, nodes {met['nodes']}/{n}, rms <= {GOALS['rms_mm']} mm {met['rms']}/{n}.")
    made = {name: f["provenance"] for name, f in fits.items() if f.get("provenance")}
    if made:
        lines.append("")
        lines.append("Provenance of the rows written in this form (the others keep their stored fits): "
                     + "; ".join(f"{name}: " + ", ".join(f"{k} {v[k]}" for k in ("commit", "device", "date", "source")
                                                         if v.get(k))
                                 for name, v in made.items()) + ".")
    return "\n".join(lines) + "\n"


def _node_stage(fit: dict) -> str:
    """What the node-count stage did (sim.fitting.node_stage): absent in fits made before it or with it off."""
    rec = fit.get("node_stage")
    if not rec:
        return "-"
    if not rec["triggered"]:
        return "not needed"
    if not rec["accepted"]:
        return f"tried {len(rec['candidates'])}, none accepted ({rec['simulations']} sims)"
    soft = f" + softening {rec['softening']:g}" if rec.get("softening") else ""
    return f"shear_ratio {rec['shear_ratio']:g}{soft} (< {rec['shear_ratio_upper_bound']:g}; {rec['simulations']} sims)"


def _grid(fit: dict) -> str:
    """Search grid -> final grid in mm (a fit made before the resolution rule searched one grid, the database's
    6 mm: ``spacing_m`` absent)."""
    res = fit.get("resolution")
    if not res:
        return "6"
    coarse, final = 1000 * res["search_spacing_m"], 1000 * res["final_spacing_m"]
    return f"{coarse:g} -> {final:g}" if res["refined"] else f"{final:g}"


def provenance(device: str) -> dict:
    """Which code made a fit: the commit (``+dirty`` with uncommitted changes), the device, the UTC date."""
    import subprocess
    from datetime import datetime, timezone

    def git(*cmd):
        try:
            return subprocess.run(["git", *cmd], capture_output=True, text=True, timeout=10,
                                  cwd=Path(__file__).resolve().parent).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    return {"commit": commit + ("+dirty" if dirty else ""), "device": device,
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


def rms_against_floor(fits: dict) -> str:
    """Per fabric the rms of the best simulation next to the same figure between REAL captures of the fabric
    (on the fit's own captures, ``quality.rms_floor``), the ratio of the two, and whether the rms goal lies
    below that real floor. The goal's metric is unchanged; this says what it can be held to."""
    lines = ["| fabric | sim: best of k seeds (mm) | real: best of k other captures (mm) | ratio sim/real | "
             "sim: seed average (mm) | real: capture vs capture (mm) | ratio sim/real | "
             f"goal {GOALS['rms_mm']:g} mm below the real capture-vs-capture rms? |",
             "|---|---|---|---|---|---|---|---|"]
    below, below_best, rows = 0, 0, 0
    lowest = None
    for name, f in fits.items():
        q = f["quality"]
        fl = q.get("rms_floor")
        if not fl:
            lines.append(f"| {name} | {q['rms_radial_mm']:.1f} | n/a | n/a | "
                         f"{q.get('rms_radial_mm_seed_mean', float('nan')):.1f} | n/a | n/a | n/a |")
            continue
        rows += 1
        is_below = GOALS["rms_mm"] < fl["pair_mm"]
        below += is_below
        below_best += GOALS["rms_mm"] < fl["best_of_k_mm"]
        if lowest is None or fl["pair_mm"] < lowest[1]:
            lowest = (name, fl["pair_mm"], fl["best_of_k_mm"])
        lines.append(f"| {name} | {q['rms_radial_mm']:.1f} | {fl['best_of_k_mm']:.1f} (k = {fl['k_best']}) | "
                     f"{q['rms_radial_mm'] / fl['best_of_k_mm']:.2f} | {q['rms_radial_mm_seed_mean']:.1f} | "
                     f"{fl['pair_mm']:.1f} | {q['rms_radial_mm_seed_mean'] / fl['pair_mm']:.2f} | "
                     f"{'yes' if is_below else 'NO'} ({fl['pair_mm'] / GOALS['rms_mm']:.1f} x the goal) |")
    lines.append("")
    if rows:
        def share(n):
            return "every fabric" if n == rows else f"{n} of {rows} fabrics"

        lines.append(f"The {GOALS['rms_mm']:g} mm goal lies below the measured real capture-to-capture rms for "
                     f"{share(below)}, and below the real best of k other captures for {share(below_best)}: "
                     f"the lowest capture-to-capture rms is {lowest[0]}'s, {lowest[1]:.1f} mm (best of k other "
                     f"captures {lowest[2]:.1f} mm). "
                     "Where that is so, a second real re-drape of the same fabric misses the goal too, so no "
                     "simulation can meet it on average unless it matches a capture better than the fabric's own "
                     "re-drapes do; a ratio sim/real near 1 is the most the metric can show.")
    return "\n".join(lines) + "\n"


def floor_table(floors: dict) -> str:
    lines = ["| fabric | captures | capture vs capture | same specimen | other specimens | best of 4 others | "
             "vs mean of the others | rigid (all harmonics rotated) | capture vs capture per level, z = -5 ... -55 mm |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, f in floors.items():
        lines.append(f"| {name} | {f['captures']} | {f['pair_mm']:.1f} | {f.get('pair_same_specimen_mm', float('nan')):.1f} | "
                     f"{f.get('pair_other_specimen_mm', float('nan')):.1f} | {f['best_of_k_mm']:.1f} | "
                     f"{f['vs_mean_mm']:.1f} | {f['pair_rigid_mm']:.1f} | "
                     f"{' / '.join(f'{v:.1f}' for v in f['pair_per_level_mm'])} |")
    return "\n".join(lines) + "\n"


def markdown(fits: dict, floors: dict) -> str:
    fits, floors = dict(sorted(fits.items())), dict(sorted(floors.items()))
    return ("# Fits of the 10 real Cusick fabrics (shared data cusick_bdp)\n\n"
            "Reproduce: `python -m sim.fitting.report` (each row is `workbench fit fabric_NN.npz`, 24 of the 48 "
            "captures; the floor table uses all 48).\n"
            f"Goals: DC within {GOALS['dc_points']} points of the fabric's mean, modal node count within "
            f"±{GOALS['nodes']}, rms radial error <= {GOALS['rms_mm']} mm.\n\n"
            "**rms best seed**: per capture the verification seed closest to it (of k = 4), after one best "
            "rotation/reflection of the node pattern (harmonics >= 3) for all levels, harmonics 1-2 in the pedestal "
            "frame; mean over captures. **rms seed avg**: the same, averaged over the seeds instead of the best. "
            "**rms floor**: the same figure with the k seeds replaced by k other REAL captures of the fabric (exact "
            "expectation over the draws): what a simulator that drapes exactly like a real re-drape would score. "
            "**mean-shape rms**: the re-drape means of the mean radius and harmonics 1-2, measured against "
            "simulated (the node pattern averages away). docs/fitting.md has the details.\n\n"
            + table(fits)
            + "\n## rms of the best simulation against the real repeatability floor (same captures as the fit)\n\n"
              "Both columns of a pair use the same definition and the fit's captures; *real* replaces the k "
              "simulated seeds by k other real captures of the fabric (`quality.rms_floor`).\n\n"
            + rms_against_floor(fits)
            + "\n## Repeatability floor: real captures against each other (rms radial error, mm)\n\n"
              "Same alignment as above; 12 specimens x 4 captures per fabric. `sim.fitting.floor`.\n\n"
            + floor_table(floors))


def _mm(value) -> str:
    return "n/d" if value is None else f"{1000 * value:.2f}"


def _fmt_counts(counts: dict) -> str:
    return " ".join(f"{k}:{v}" for k, v in sorted(counts.items(), key=lambda kv: int(kv[0])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[3] / "shared" / "data" / "cusick_bdp"))
    ap.add_argument("--fabrics", type=int, nargs="*", default=list(range(1, 11)))
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fit-args", default="", help="extra 'workbench fit' options, one string")
    ap.add_argument("--fits", default=None,
                    help="take the fits from this benchmarks/gpu/fit_timing.py JSON (e.g. run on a GPU) instead of fitting")
    args = ap.parse_args(argv)
    fits_file = json.loads(Path(args.fits).read_text()) if args.fits else {}
    done = fits_file.get("fits", {})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path, floor_path = out / "fit_fabrics.json", out / "fit_fabrics_floor.json"
    fits = json.loads(results_path.read_text()) if results_path.exists() else {}
    floors = json.loads(floor_path.read_text()) if floor_path.exists() else {}
    extra = args.fit_args.split()
    # the code that fits is the code at the start (a later edit of the tree does not change what runs)
    made_by = provenance(extra[extra.index("--device") + 1] if "--device" in extra[:-1] else "cpu")
    for n in args.fabrics:
        name = f"fabric_{n:02d}"
        t0 = time.perf_counter()
        sys.stderr.write(f"report: fitting {name}\n")
        path = Path(args.data) / f"{name}.npz"
        fit = done[name]["fit"] if name in done else fit_fabric(path, args.seed, args.fit_args.split())
        fits[name] = json.loads(json.dumps(fit, default=float))
        # say by which code and where (a --fits file records its card, not its commit)
        fits[name]["provenance"] = made_by if name not in done else {
            "device": fits_file.get("card") or fits_file.get("device"), "source": args.fits,
            "commit": fits_file.get("commit", "not recorded")}
        if name not in floors or not args.fits:  # the floor depends only on the real captures
            floors[name] = fabric_floor(path)
        plot_fabric(fit, out / f"fit_{name}.png", name, floors[name])
        results_path.write_text(json.dumps(dict(sorted(fits.items())), indent=1))
        floor_path.write_text(json.dumps(dict(sorted(floors.items())), indent=1))
        (out / "fit_fabrics.md").write_text(markdown(fits, floors))
        sys.stderr.write(f"report: {name} done in {time.perf_counter() - t0:.0f} s\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
