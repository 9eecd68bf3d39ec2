"""The fit's node-count stage: a low in-plane shear stiffness where the verified node count misses (issue 4).

The issue asks to "treat node count as a discrete label". The base fit (bending length c, and the warp/weft
ratio) matches the drape coefficient on all ten real fabrics, but on two of them the simulated modal node
count misses the measured mode by more than one (fabric 3: 16 vs 11, fabric 10: 9 vs 7), and of the
extensions tried by simulation only a lower shear stiffness moved the nodes at the measured DC, alone or with
nonlinear softening (docs/fitting.md, "Fabric 3 and fabric 10: which extension?"). It is a property of those
fabrics, not a better default: fabric 9 (matched) falls from 8 to 4-6 nodes under it. Hence a stage that runs
only where the base fit's verification misses the node count:

* trigger: |simulated mode - measured mode| > 1 after the 4-seed verification (:func:`node_count_missed`);
* candidates, mildest first (:data:`LADDER`): shear_ratio 0.1, then 0.1 with softening 0.35 (feng2022's
  upper end of real fabrics), then 0.03. A lower shear lowers the DC at a given c, so for each candidate c
  is re-searched with the fit's own objective (DC term included) by one star round of the fit's machinery
  (centre and ±h, 2 seeds each, one Warp launch, the parabola's vertex), started at c times the measured
  c shift that puts the DC back (:data:`LADDER`'s factor);
* early reject: where the median node count of the star's drapes (3 c values x 2 seeds) already misses the
  measured mode by more than one, the candidate is dropped without its verification (6 drapes instead of 10);
* verification: the vertex draped from flat with the base fit's 4 verification seeds (common random numbers:
  a paired comparison), accepted only if its modal node count is within ±1 of the measured mode, its DC within
  2 points of the measured mean, and its objective J not worse than the base's by more than 2 standard errors
  of the per-capture paired difference (:func:`judge`). The first accepted candidate ends the stage;
* budget: ``FitOptions.node_max_simulations`` drapes (default 20: two candidates fully, or one early reject
  and two full); a candidate starts only where its star and verification fit in what is left.

A drape fixes the shear stiffness only through the node count, a discrete label with a few values, so the
fitted shear ratio is known to the ladder's resolution: the record gives the nearest milder value that was
rejected (the upper bound) and says so (``identifiability``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Sequence

import numpy as np

# (shear_ratio, softening, factor on the base fit's c to start the c search at): the factors are the c shifts
# that put the DC back, measured by simulation on fabrics 3 (4 mm grid) and 10 (6 mm grid): shear 0.1 +23 / +17 %,
# shear 0.1 with softening 0.35 +31 / +29 %, shear 0.03 + 23 % (fabric 10; docs/fitting.md)
LADDER = ((0.1, 0.0, 1.20), (0.1, 0.35, 1.30), (0.03, 0.0, 1.23))
NODE_TOLERANCE = 1  # the goal: modal node count within ±1
DC_TOLERANCE_POINTS = 2.0  # the goal: DC within 2 points of the fabric's mean
J_TOLERANCE_SE = 2.0  # a rise of J by more than this many standard errors (over captures) rejects

IDENTIFIABILITY = ("a static drape fixes the in-plane shear stiffness only through the node count, a discrete "
                   "label: the shear ratio is fitted on a ladder of values (factor 3-10 apart) and known only to "
                   "its resolution; the upper bound is the nearest milder value that failed the node count")


def _mode(values: Sequence[int]) -> int:
    v, n = np.unique(np.asarray(values, dtype=int), return_counts=True)
    return int(v[np.argmax(n)])


def node_count_missed(nodes_measured_mode: int, nodes_sim_mode: int, tolerance: int = NODE_TOLERANCE) -> bool:
    """The stage's trigger: the simulated modal node count misses the measured mode by more than ``tolerance``."""
    return abs(int(nodes_sim_mode) - int(nodes_measured_mode)) > tolerance


def judge(base, candidate, nodes_measured_mode: int, dc_measured_mean: float) -> dict:
    """Accept or reject a verified candidate (:class:`sim.fitting.fit.Evaluation` of the same captures and seeds
    as ``base``): node mode within ±1 of the measured mode, DC within 2 points of the measured mean, and the
    objective not worse than the base's by more than ``J_TOLERANCE_SE`` standard errors of the per-capture paired
    difference. Returns the figures and the verdict."""
    sims = [s for s in candidate.sims if s is not None]
    if not sims:
        return {"accepted": False, "reason": "every drape failed"}
    nodes = [int(s["nodes"]) for s in sims]
    dc = float(np.mean([s["dc_percent"] for s in sims]))
    diff = np.asarray(candidate.per_capture, dtype=float) - np.asarray(base.per_capture, dtype=float)
    rise = float(diff.mean())
    se = float(diff.std(ddof=1) / math.sqrt(len(diff))) if len(diff) > 1 else 0.0
    mode = _mode(nodes)
    checks = {"nodes": not node_count_missed(nodes_measured_mode, mode),
              "dc": abs(dc - dc_measured_mean) <= DC_TOLERANCE_POINTS,
              "objective": bool(np.isfinite(rise)) and rise <= J_TOLERANCE_SE * se}
    failed = [k for k, ok in checks.items() if not ok]
    return {"nodes_sim": nodes, "nodes_sim_mode": mode, "dc_percent_sim": dc, "objective_m2": candidate.j,
            "objective_rise_m2": rise, "objective_rise_se_m2": se, "checks": checks, "accepted": not failed,
            "reason": "accepted" if not failed else "fails " + ", ".join(failed)}


def run_node_stage(ev_base, base, x_base: np.ndarray, nodes_measured_mode: int, dc_measured_mean: float,
                   final_seeds: Sequence[int]) -> tuple[dict, tuple | None, list]:
    """Run the ladder after a base fit whose verification ``base`` (at ``x_base``, by evaluator ``ev_base``)
    missed the node count. Returns (record for the fit JSON, accepted or None, the stage's evaluators), accepted
    being (x, verification Evaluation, its Evaluator, the extra ClothParams fields)."""
    from sim.fitting.fit import Evaluator, optimise_star

    opts = ev_base.options
    budget = opts.node_max_simulations
    # one star round at unchanged width, c only: the ratio and axis stay the base fit's
    star_opts = dataclasses.replace(opts, rounds=1, max_extra_rounds=0)
    n_star = 3 * star_opts.seeds_per_candidate
    used, rows, accepted, evaluators = 0, [], None, []
    for shear_ratio, softening, factor in LADDER:
        if used + n_star + len(final_seeds) > budget:
            break
        extra = {"shear_ratio": shear_ratio, **({"softening": softening} if softening else {})}
        ev = Evaluator(ev_base.captures, ev_base.levels_z_m, ev_base.meta, star_opts, axis_deg=ev_base.axis_deg,
                       spacing=ev_base.grid_spacing, max_steps=ev_base.max_steps, extra=extra, stage="node")
        evaluators.append(ev)
        x0 = np.array(x_base, dtype=float)
        x0[0] += math.log(factor)
        if opts.progress:
            sys.stderr.write(f"fit: node stage: shear_ratio {shear_ratio:g}, softening {softening:g}, "
                             f"c from {1000 * math.exp(x0[0]):.2f} mm\n")
        x = optimise_star(ev, x0, (True, False), budget=n_star)
        star_nodes = [int(s["nodes"]) for e in ev.history for s in e.sims if s is not None]
        row = {"shear_ratio": shear_ratio, "softening": softening, "start_bending_length_m": math.exp(x0[0]),
               "bending_length_m": math.exp(x[0]), "star_nodes_sim": star_nodes,
               "star_dc_percent_sim": [s["dc_percent"] for e in ev.history for s in e.sims if s is not None]}
        # the screen takes the median of the star's six node counts, not the mode: six drapes often tie between
        # two or three counts, and the mode's tie-break (the lowest count) would favour fewer nodes
        row["star_nodes_median"] = float(np.median(star_nodes)) if star_nodes else None
        if not star_nodes or abs(row["star_nodes_median"] - nodes_measured_mode) > NODE_TOLERANCE:
            # the star's drapes around the re-searched c already miss the node count: no verification
            used += ev.simulations
            rows.append({**row, "simulations": ev.simulations, "accepted": False,
                         "reason": "the star's drapes miss the node count (no verification)"})
            continue
        final = ev.evaluate([x], list(final_seeds), kind="verification")[0]
        ev.history.pop()  # verification seeds: kept out of the spread's regression, as in the base fit
        used += ev.simulations
        verdict = judge(base, final, nodes_measured_mode, dc_measured_mean)
        rows.append({**row, "simulations": ev.simulations, **verdict})
        if verdict["accepted"]:
            accepted = (x, final, ev, extra)
            break
    # what bounds the fitted shear ratio: the nearest milder ladder value (same softening) that failed, else the
    # base fit's 1 (which missed the node count); the next stronger value is not tried (the first accepted ends it)
    upper = None
    if accepted is not None:
        shear, soft = accepted[3]["shear_ratio"], accepted[3].get("softening", 0.0)
        milder = [r["shear_ratio"] for r in rows[:-1] if r["shear_ratio"] > shear and r["softening"] == soft]
        upper = min(milder) if milder else 1.0
    record = {"enabled": True, "triggered": True, "nodes_measured": int(nodes_measured_mode),
              "dc_percent_measured": float(dc_measured_mean), "budget_simulations": budget, "simulations": used,
              "ladder": [{"shear_ratio": a, "softening": b, "start_factor": f} for a, b, f in LADDER],
              "rule": ("triggered where the verified modal node count misses the measured mode by more than "
                       f"{NODE_TOLERANCE}; candidates mildest first, c re-searched by one star round "
                       f"({star_opts.seeds_per_candidate} seeds) from "
                       "c x the measured DC-restoring factor, verified with the base fit's seeds; accepted if the "
                       f"node mode is within ±{NODE_TOLERANCE}, the DC within {DC_TOLERANCE_POINTS:g} points and "
                       f"J rises by at most {J_TOLERANCE_SE:g} SE over captures"),
              "candidates": rows, "accepted": accepted is not None,
              "shear_ratio": accepted[3]["shear_ratio"] if accepted else 1.0,
              "softening": accepted[3].get("softening", 0.0) if accepted else 0.0,
              "shear_ratio_upper_bound": upper, "shear_ratio_lower_bound": None,
              "identifiability": IDENTIFIABILITY}
    return record, accepted, evaluators
