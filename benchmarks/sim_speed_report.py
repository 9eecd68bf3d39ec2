"""Tables from sim_speed_study.py runs: where the steps go (profile) and each stopping rule / time-step
choice against the shipped default (same drapes). Markdown on stdout.

    PYTHONPATH=. python benchmarks/sim_speed_report.py BASE.json [OTHER.json ...] [--ms-per-step 0.14]

BASE is the run with the shipped time step; its "1mm/s" rule is the shipped default. Every (run, rule)
pair is compared with it drape by drape: DC change, node-count change, steps; CPU-s = steps x ms-per-step.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np


def load(path):
    with open(path) as fh:
        return json.load(fh)


def key(d):
    return round(d["c"], 4), d["seed"]


def tail_rate(series, dt, hi=1e-2, lo=1e-3):
    """Decay rate (1/s) of the window speed between ``hi`` and ``lo`` (least squares on log speed),
    counted from the last time the speed rose above ``hi``."""
    s = np.array(series)
    steps, speed = s[:, 0], s[:, 1]
    above = np.flatnonzero(speed > hi)
    start = above[-1] + 1 if len(above) else 0
    sel = np.arange(start, len(speed))
    sel = sel[(speed[sel] <= hi) & (speed[sel] >= lo)]
    if len(sel) < 3:
        return math.nan
    slope = np.polyfit(steps[sel] * dt, np.log(speed[sel]), 1)[0]
    return -slope


def profile(run):
    print("\n### Where the steps go (shipped time step)\n")
    print("| c (cm) | seed | steps to 10 / 5 / 2 / 1 mm/s | to 0.1 mm/s | nodes (path proxy, every 1000 steps: last change at step) | DC at 10 / 5 / 1 / 0.1 mm/s | tail decay rate (1/s) |")
    print("|---|---|---|---|---|---|---|")
    for d in sorted(run["drapes"], key=lambda d: (d["c"], d["seed"])):
        r = d["rules"]
        st = " / ".join(str(r[k]["steps"]) if k in r else "-" for k in ("10mm/s", "5mm/s", "2mm/s", "1mm/s"))
        dcs = " / ".join(f"{r[k]['dc']:.2f}" if k in r else "-" for k in ("10mm/s", "5mm/s", "1mm/s"))
        path = d["path"]
        nodes = [n for _, _, n in path]
        last = 0
        for i in range(1, len(nodes)):
            if nodes[i] != nodes[i - 1]:
                last = path[i][0]
        seq = []
        for n in nodes:
            if not seq or seq[-1] != n:
                seq.append(n)
        print(f"| {d['c'] * 100:.1f} | {d['seed']} | {st} | {d['reference']['steps']} | "
              f"{'→'.join(map(str, seq))} (last change {last}) | {dcs} / {d['reference']['dc']:.2f} | "
              f"{tail_rate(d['series'], d['dt']):.2f} |")


def compare(base, runs, ms_per_step):
    bd = {key(d): d for d in base["drapes"]}
    cs = sorted({k[0] for k in bd})
    print("\n### Each rule against the shipped default (1 mm/s, Gershgorin dt), same drapes\n")
    print("| run | rule | same nodes | mean steps (c = " + " / ".join(f"{c * 100:g}" for c in cs)
          + ") | max steps | mean DC change per c (points) | max abs DC change | drapes over 2 CPU-s at "
          f"{ms_per_step} ms/step | DC vs 0.1 mm/s reference: max abs (points) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, run in runs:
        rd = {key(d): d for d in run["drapes"]}
        rules = sorted({r for d in run["drapes"] for r in d["rules"]}, key=lambda s: float(s[:-4]))
        for rule in rules:
            same, n, dcd, steps, maxsteps, over, vsref = 0, 0, {c: [] for c in cs}, {c: [] for c in cs}, 0, 0, []
            for k, b in bd.items():
                d = rd.get(k)
                if d is None or rule not in d["rules"] or "1mm/s" not in b["rules"]:
                    continue
                n += 1
                x, y = d["rules"][rule], b["rules"]["1mm/s"]
                same += x["nodes"] == y["nodes"]
                dcd[k[0]].append(x["dc"] - y["dc"])
                steps[k[0]].append(x["steps"])
                maxsteps = max(maxsteps, x["steps"])
                over += x["steps"] * ms_per_step * 1e-3 > 2.0
                vsref.append(abs(x["dc"] - d["reference"]["dc"]))
            if n == 0:
                continue
            allabs = max(abs(v) for c in cs for v in dcd[c])
            print(f"| {name} | {rule} | {same}/{n} | " + " / ".join(f"{np.mean(steps[c]):.0f}" for c in cs)
                  + f" | {maxsteps} | " + " / ".join(f"{np.mean(dcd[c]):+.3f}" for c in cs)
                  + f" | {allabs:.3f} | {over} | {max(vsref):.3f} |")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--ms-per-step", type=float, default=0.14)
    args = ap.parse_args(argv)
    runs = [(p.rsplit("/", 1)[-1].replace(".json", ""), load(p)) for p in args.runs]
    profile(runs[0][1])
    compare(runs[0][1], runs, args.ms_per_step)


if __name__ == "__main__":
    main()
