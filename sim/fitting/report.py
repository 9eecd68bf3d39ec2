"""Fit the 10 real fabrics of the shared Cusick data and write the committed table and plots.

    python -m sim.fitting.report [--fabrics 1 2 ...] [--out benchmarks/results] [--seed 0]

Writes ``fit_fabrics.json`` (every fit JSON), ``fit_fabrics.md`` (the table) and ``fit_fabric_NN.png``
(sections of the median capture against its best simulated drape, DC and node-count distributions).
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


def plot_fabric(fit: dict, out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    q = fit["quality"]
    ex = q["sections_example"]
    fig = plt.figure(figsize=(12, 4))
    ax = fig.add_subplot(1, 3, 1)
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
    ax2 = fig.add_subplot(1, 3, 2)
    dc_m = q.get("dc_percent_measured_values") or []
    ax2.hist(dc_m, bins=10, color="tab:blue", alpha=0.6, label="measured captures")
    for v in q["dc_percent_sim_values"]:
        ax2.axvline(v, color="tab:red", lw=1)
    ax2.axvline(q["dc_percent_measured"], color="tab:blue", lw=2, ls=":", label="measured mean")
    ax2.set_xlabel("DC (%)")
    ax2.set_title(f"DC measured {q['dc_percent_measured']:.1f} vs sim {q['dc_percent_sim']:.1f} (red)", fontsize=9)
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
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
                 f"(capture spread), ratio {p['bending_ratio']:.2f}, model {fit['model']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


def table(fits: dict) -> str:
    lines = ["| fabric | model | c (mm) ± capture SD (± SE) | ratio ± SD | axis (deg) | rms (mm) | DC meas ± SD | "
             "DC sim | nodes meas (mode) | nodes sim (mode) | goals met (DC/nodes/rms) | sims | s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, f in fits.items():
        p, q = f["params"], f["quality"]
        dc_ok = abs(q["dc_percent_sim"] - q["dc_percent_measured"]) <= GOALS["dc_points"]
        n_ok = abs(q["nodes_sim"] - q["nodes_measured"]) <= GOALS["nodes"]
        r_ok = q["rms_radial_mm"] <= GOALS["rms_mm"]
        ratio = (f"{p['bending_ratio']:.2f} ± {p.get('bending_ratio_sd') or 0:.2f}" if f["model"] == "orthotropic"
                 else "1 (isotropic)")
        lines.append(
            f"| {name} | {f['model']} | {1000 * p['bending_length_m']:.2f} ± {1000 * (p['bending_length_sd_m'] or 0):.2f} "
            f"(± {_mm(p['bending_length_se_m'])}) | {ratio} | {p['bending_axis_deg']:.0f} | "
            f"{q['rms_radial_mm']:.1f} | {q['dc_percent_measured']:.1f} ± {q['dc_percent_measured_sd']:.1f} | "
            f"{q['dc_percent_sim']:.1f} | {_fmt_counts(q['nodes_counts_measured'])} ({q['nodes_measured']}) | "
            f"{_fmt_counts(q['nodes_counts_sim'])} ({q['nodes_sim']}) | "
            f"{'yes' if dc_ok else 'NO'}/{'yes' if n_ok else 'NO'}/{'yes' if r_ok else 'NO'} | "
            f"{f['simulations']} | {f['seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def _mm(value) -> str:
    return "n/a" if value is None else f"{1000 * value:.2f}"


def _fmt_counts(counts: dict) -> str:
    return " ".join(f"{k}:{v}" for k, v in sorted(counts.items(), key=lambda kv: int(kv[0])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[3] / "shared" / "data" / "cusick_bdp"))
    ap.add_argument("--fabrics", type=int, nargs="*", default=list(range(1, 11)))
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fit-args", default="", help="extra 'workbench fit' options, one string")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "fit_fabrics.json"
    fits = json.loads(results_path.read_text()) if results_path.exists() else {}
    for n in args.fabrics:
        name = f"fabric_{n:02d}"
        t0 = time.perf_counter()
        sys.stderr.write(f"report: fitting {name}\n")
        fit = fit_fabric(Path(args.data) / f"{name}.npz", args.seed, args.fit_args.split())
        fits[name] = json.loads(json.dumps(fit, default=float))
        plot_fabric(fit, out / f"fit_{name}.png", name)
        results_path.write_text(json.dumps(dict(sorted(fits.items())), indent=1))
        (out / "fit_fabrics.md").write_text(
            "# Fits of the 10 real Cusick fabrics (shared data cusick_bdp)\n\n"
            "Reproduce: `python -m sim.fitting.report` (each row is `workbench fit fabric_NN.npz`).\n"
            f"Goals: DC within {GOALS['dc_points']} points of the fabric's mean, modal node count within "
            f"±{GOALS['nodes']}, rms radial error <= {GOALS['rms_mm']} mm.\n\n" + table(dict(sorted(fits.items()))))
        sys.stderr.write(f"report: {name} done in {time.perf_counter() - t0:.0f} s\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
