"""The smallest magnitude of each cause that discovery detects (issue 5: "state the smallest magnitude of each
effect that the method still detects").

Three sources, kept apart in the output:

* confusion-table rows and development cases (:func:`detection_limits`): per cause and stiffness bin (soft
  below :data:`sim.discovery.synthetic.SOFT_STIFF_SPLIT_M`), the magnitudes that were named, those whose own
  candidate was significant but another cause was named, and those missed; the weakest named and the
  strongest missed;
* development cases at chosen magnitudes (:func:`dev_truth`, run through
  :func:`sim.discovery.confusion.run_truth`, generator seeds other than the committed tables');
* for ``off_centre``, whose decision is model-free (the placement read off each mesh, an F test and a
  held-out gain, :func:`sim.discovery.select.placement_candidate`): the detection probability as a function
  of the offset (:func:`offset_detection_probability`), by Monte Carlo of that same decision on placements
  drawn as the generator lays them, with the read-off's gain and noise calibrated on the committed tables
  (:func:`calibrate_placement_readoff`: every table case's true per-capture placements are reproduced from
  its seeds, no simulation, and compared with the mean the method read off the meshes).

And a diagnosis of the profile family (:func:`diagnose_profile`): with ``--run ... --keep DIR`` the curves
and captures a case handed to the profile family are recorded (:func:`record_profile_inputs`; the pipeline
returns only their summary), and ``--diagnose`` re-runs the family's held-out comparison on them without
simulating, with the committed rules and with each noise term removed, next to the truth's own signal
beyond a bending-length shift (:func:`profile_signal`). It diagnoses; it does not change the method.

Run: ``python -m sim.discovery.detectability OUT.json OUT.md --tables T.json ... [--dev DEV.json ...]``,
``python -m sim.discovery.detectability --run CAUSE:MAGNITUDE:C_MM:SEED ... --dev-out DEV.json [--keep DIR]``
(one heavy job: 6 captures + discovery, 30-45 s CPU per case) and ``python -m sim.discovery.detectability OUT.json OUT.md --diagnose DIR/*.pkl``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

# how strong a magnitude is, larger = stronger (shear_ratio 1 and softening 0 are no effect)
STRENGTH = {"bending_anisotropy": lambda m: math.log(m), "off_centre": lambda m: m,
            "bias_shear_softness": lambda m: 1.0 - m, "nonlinear_bending": lambda m: m}
UNITS = {"bending_anisotropy": "ratio", "off_centre": "mm", "bias_shear_softness": "shear_ratio",
         "nonlinear_bending": "softening"}


def stiffness_bin(bending_length_m: float) -> str:
    from sim.discovery.synthetic import SOFT_STIFF_SPLIT_M

    return "stiff" if bending_length_m >= SOFT_STIFF_SPLIT_M else "soft"


def _outcome(row: dict) -> str:
    """'named' (verdict = truth), 'significant' (the truth's own candidate significant, another cause named)
    or 'missed'."""
    cause = row["truth"]["cause"]
    if row["verdict"] == cause:
        return "named"
    own = [c for c in row.get("candidates", []) if c["cause"] == cause]
    return "significant" if own and own[0]["significant"] else "missed"


def detection_limits(rows: Sequence[dict]) -> dict:
    """Per cause and stiffness bin: every case as (magnitude, c mm, outcome, source), the weakest named, the
    weakest with its own candidate significant, and the strongest missed (``None`` where there is none)."""
    from sim.discovery.confusion import magnitude

    out: dict = {}
    for r in rows:
        cause = r["truth"]["cause"]
        if cause not in STRENGTH:
            continue
        cell = out.setdefault(cause, {}).setdefault(stiffness_bin(r["truth"]["bending_length_m"]), {"cases": []})
        cell["cases"].append({"magnitude": magnitude(r["truth"]), "c_mm": 1000 * r["truth"]["bending_length_m"],
                              "outcome": _outcome(r), "source": r.get("source", "?"),
                              "signature_p": next((c["signature_p"] for c in r.get("candidates", [])
                                                   if c["cause"] == cause), None)})
    for cause, bins in out.items():
        key = STRENGTH[cause]
        for cell in bins.values():
            cases = sorted(cell["cases"], key=lambda x: key(x["magnitude"]))
            cell["cases"] = cases
            named = [x["magnitude"] for x in cases if x["outcome"] == "named"]
            sig = [x["magnitude"] for x in cases if x["outcome"] != "missed"]
            missed = [x["magnitude"] for x in cases if x["outcome"] == "missed"]
            cell["weakest_named"] = min(named, key=key) if named else None
            cell["weakest_significant"] = min(sig, key=key) if sig else None
            cell["strongest_missed"] = max(missed, key=key) if missed else None
            # missed cases stronger than the weakest detection: the limit is a band, not a line
            cell["overlap"] = bool(named and missed and key(max(missed, key=key)) > key(min(named, key=key)))
    return out


def false_causes(rows: Sequence[dict]) -> dict:
    """The ``none`` cases per stiffness bin: how many, and those where a cause was named (with its signature p)."""
    out: dict = {}
    for r in rows:
        if r["truth"]["cause"] != "none":
            continue
        cell = out.setdefault(stiffness_bin(r["truth"]["bending_length_m"]), {"cases": 0, "named": []})
        cell["cases"] += 1
        if r["verdict"] != "none":
            p = next((c["signature_p"] for c in r.get("candidates", []) if c["cause"] == r["verdict"]), None)
            cell["named"].append({"verdict": r["verdict"], "c_mm": 1000 * r["truth"]["bending_length_m"],
                                  "signature_p": p, "source": r.get("source", "?")})
    return out


def true_placements(seed: int, index: int, n_captures: int, generator_design: str = "v1") -> np.ndarray:
    """(M,) complex, m: every capture's true placement (systematic offset + re-laying jitter) of case ``index``
    of the confusion table of generator ``seed`` and ``generator_design``, reproduced from its seeds without
    simulating."""
    from scanner_io.meshio import SampleMeta
    from sim.discovery.confusion import case_truth
    from sim.discovery.synthetic import capture_params

    _, truth, sample_seed = case_truth(index, seed, generator_design=generator_design)
    params = capture_params(truth, n_captures, np.random.default_rng(sample_seed),
                            SampleMeta(warp_angle_deg=truth.warp_angle_deg))
    return np.array([complex(p.offset_x, p.offset_y) for p in params])


def calibrate_placement_readoff(tables: Sequence[dict]) -> dict:
    """How well the mean placement read off the meshes follows the true mean placement, per stiffness bin:
    ``gain`` b (least squares, read-off mean ~ b x true mean), ``residual_sd_mm`` per axis of the mean, and
    ``per_capture_sd_mm`` = residual sd x sqrt(M) (the per-capture read-off noise if independent). Every row
    of every table (all causes: each case has the re-laying jitter) is used."""
    from sim.discovery.confusion import case_truth, table_design

    pairs: dict = {}
    for table in tables:
        seed, m = int(table["meta"]["seed"]), int(table["meta"]["captures"])
        gen = table_design(table["meta"])
        for r in table["rows"]:
            cand = [c for c in r.get("candidates", []) if c["cause"] == "off_centre"]
            if not cand or not r.get("evaluated", True):
                continue
            _, truth, _ = case_truth(r["case"], seed, generator_design=gen)
            if abs(truth.bending_length_m - r["truth"]["bending_length_m"]) > 1e-12 or truth.cause != r["truth"]["cause"]:
                raise ValueError(f"table of seed {seed}, case {r['case']}: the generator does not reproduce its truth "
                                 "(another generator version or seed); its placements cannot be reproduced")
            truth_w = true_placements(seed, r["case"], m, gen).mean()
            read = complex(cand[0]["params"]["dx_mm"], cand[0]["params"]["dy_mm"]) / 1000
            pairs.setdefault(stiffness_bin(r["truth"]["bending_length_m"]), []).append((truth_w, read, m))
    out = {}
    for b, p in sorted(pairs.items()):
        t = np.array([x[0] for x in p])
        y = np.array([x[1] for x in p])
        gain = float(np.real(np.vdot(t, y)) / np.real(np.vdot(t, t)))
        res = y - gain * t
        sd = math.sqrt(float(np.sum(np.abs(res) ** 2)) / (2 * len(res) - 1))
        out[b] = {"cases": len(p), "gain": gain, "residual_sd_mm": 1000 * sd,
                  "per_capture_sd_mm": 1000 * sd * math.sqrt(p[0][2]),
                  "largest_error_mm": 1000 * float(np.max(np.abs(res)))}
    return out


def offset_detection_probability(offsets_m: Sequence[float], n_captures: int = 6, jitter_sd_m: float | None = None,
                                 readoff_gain: float = 1.0, readoff_sd_m: float = 0.0, n_draws: int = 2000,
                                 seed: int = 0, alpha: float | None = None) -> list[float]:
    """P(``off_centre`` significant) at each offset, by Monte Carlo of the method's own decision
    (:func:`sim.discovery.select.placement_candidate`: F test at ``alpha``, default the locked family's
    Bonferroni level, and penalised held-out gain >= MIN_GAIN) on per-capture placements
    ``gain x (d + jitter) + read-off noise``, jitter and noise isotropic normal per axis."""
    from sim.discovery.select import ALPHA, placement_candidate
    from sim.discovery.synthetic import PLACEMENT_JITTER_M

    jitter_sd_m = PLACEMENT_JITTER_M if jitter_sd_m is None else jitter_sd_m
    alpha = ALPHA / 2 if alpha is None else alpha  # the two locked candidates, as select() tests them
    rng = np.random.default_rng(seed)
    c = np.zeros((n_captures, 1, 2), dtype=complex)  # the harmonics do not enter the decision
    e_base = np.zeros(n_captures)
    out = []
    for d in offsets_m:
        hits = 0
        for _ in range(n_draws):
            jit = rng.normal(0, jitter_sd_m, (n_captures, 2)) @ np.array([1, 1j])
            noise = rng.normal(0, readoff_sd_m, (n_captures, 2)) @ np.array([1, 1j]) if readoff_sd_m > 0 else 0
            w = readoff_gain * (d + jit) + noise
            hits += placement_candidate(w, c, None, e_base, alpha)["significant"]
        out.append(hits / n_draws)
    return out


def crossing(xs: Sequence[float], ps: Sequence[float], level: float) -> float | None:
    """The x where the increasing curve ``ps`` first reaches ``level`` (linear interpolation), None if never."""
    for k in range(len(xs)):
        if ps[k] >= level:
            if k == 0:
                return float(xs[0])
            x0, x1, p0, p1 = xs[k - 1], xs[k], ps[k - 1], ps[k]
            return float(x0 + (level - p0) * (x1 - x0) / (p1 - p0))
    return None


def dev_truth(cause: str, magnitude: float, bending_length_m: float, seed: int, warp_angle_deg: float = 0.0):
    """A development case's truth at a chosen magnitude (the axis or direction drawn from ``seed``, as the
    generator draws them): ratio for anisotropy, offset mm, shear_ratio, softening."""
    from sim.discovery.catalogue import CAUSES
    from sim.discovery.synthetic import Truth

    rng = np.random.default_rng([seed, 7])
    if cause == "bending_anisotropy":
        params = {"ratio": float(magnitude), "axis_deg": float((warp_angle_deg + rng.normal(0, 10.0)) % 180.0)}
    elif cause == "off_centre":
        a = rng.uniform(0, 2 * math.pi)
        params = {"dx_mm": magnitude * math.cos(a), "dy_mm": magnitude * math.sin(a)}
    elif cause == "bias_shear_softness":
        params = {"shear_ratio": float(magnitude)}
    elif cause == "nonlinear_bending":
        params = {"softening": float(magnitude)}
    elif cause == "none":
        params = {}
    else:
        raise ValueError(f"unknown cause {cause!r}")
    if cause in CAUSES:
        CAUSES[cause].check(params)
    seeds = [int(x) for x in rng.integers(0, 2**31 - 1, size=8)]
    return Truth(cause, params, float(bending_length_m), float(warp_angle_deg), seeds)


class RecordReturns:
    """Context manager that wraps the function ``name`` of ``module`` and keeps every value it returns
    (``returned``), so that a discovery run's inputs can be diagnosed afterwards without simulating again
    (:func:`profile_signal`). The pipeline imports the wrapped functions at call time, so the wrapper is seen."""

    def __init__(self, module, name: str):
        self.module, self.name, self.returned = module, name, []

    def _record(self, args: tuple, kwargs: dict, value) -> None:
        self.returned.append(value)

    def __enter__(self):
        self._orig = getattr(self.module, self.name)

        def recording(*args, **kwargs):
            value = self._orig(*args, **kwargs)
            self._record(args, kwargs, value)
            return value

        setattr(self.module, self.name, recording)
        return self

    def __exit__(self, *exc):
        setattr(self.module, self.name, self._orig)
        return False


def record_profile_inputs() -> RecordReturns:
    """What the profile family is handed: the simulated :class:`sim.discovery.profile.ProfileCurves`."""
    from sim.discovery import profile

    return RecordReturns(profile, "build_curves")


def record_captures() -> RecordReturns:
    """The capture dicts a run hands to discovery (``placement.measure_placed_capture``'s results)."""
    from sim.discovery import placement

    return RecordReturns(placement, "measure_placed_capture")


def profile_signal(curves, features: np.ndarray, fold_sets: Sequence[np.ndarray], cause: str, magnitude: float) -> dict:
    """Is a profile cause's signal there at all, before any rule? The simulated change of ``cause`` at
    ``magnitude`` (m: softening, or 1 - shear_ratio), minus its best fit by a bending-length shift (which the
    null absorbs), in the units' noise (the per-feature weights the profile test uses), and the ``ideal_z``
    of a projection test that knew the direction and had no model error: |residual change| / sd of one
    unit's projection x sqrt(units). An upper bound on the held-out test's z, which fits the direction
    without the held-out unit and adds the curves' interpolation error to its variance."""
    from sim.discovery.profile import feature_weights, predict

    n_units = len(fold_sets)
    twin_of_unit = curves.twins(n_units)
    g0 = curves.base_ln_c
    ref = predict(curves, {"g": g0, "m": 0.0}, None, twin_of_unit) if curves.paired else None
    w = feature_weights(features, fold_sets, curves.interpolation_error(), ref)
    d = curves.change(cause, magnitude, g0).mean(axis=0) * w  # (F,) in noise units
    h = 0.02
    dg = (curves.base(g0 + h).mean(axis=0) - curves.base(g0 - h).mean(axis=0)) / (2 * h) * w
    resid = d - dg * float(d @ dg) / float(dg @ dg)  # what no bending length can mimic
    units = np.array([features[f].mean(axis=0) for f in fold_sets])
    r_units = (units - ref) * w if ref is not None else (units - units.mean(axis=0)) * w
    u = resid / np.linalg.norm(resid) if np.linalg.norm(resid) > 0 else resid
    sd_proj = float(np.std(r_units @ u, ddof=1)) if np.linalg.norm(u) > 0 else float("nan")
    return {"change_noise_units": float(np.linalg.norm(d)), "change_beyond_bending_length": float(np.linalg.norm(resid)),
            "unit_projection_sd": sd_proj,
            "ideal_z": float(np.linalg.norm(resid) / sd_proj * math.sqrt(n_units)) if sd_proj > 0 else float("nan"),
            "change_mm": (1000 * curves.change(cause, magnitude, g0).mean(axis=0)).round(3).tolist(),
            "noise_mm": (1000 / w).round(3).tolist()}


def mean_radius_only(curves):
    """The profile curves of a run made with ``profile.USE_FREE_RMS`` (features: L mean radii, then L free-
    harmonic rms) cut to the mean radii, as the mean-radius method would have simulated them (same drapes)."""
    from sim.discovery.profile import mean_radius_curves

    return mean_radius_curves(curves, curves.x_c.shape[2] // 2)


def _profile_variant(captures, curves, fold_sets) -> dict:
    from sim.discovery.profile import profile_candidates
    from sim.discovery.select import ALPHA, MIN_GAIN

    _, cands = profile_candidates(captures, curves, fold_sets, MIN_GAIN, ALPHA / 2)
    return {c["cause"]: {k: c.get(k) for k in ("params", "gain_penalised", "signature_p", "signature_z", "significant",
                                                "nameable")} for c in cands}


def diagnose_free_rms(record: dict) -> dict:
    """Item 1 of docs/discovery.md's list on one ``--keep --free-rms`` record: the profile family with the
    free-harmonic rms per level added to the features (``profile.USE_FREE_RMS``) against the committed mean-
    radius features, on the same simulated drapes (the curves cut to the mean radii). No simulation."""
    from unittest import mock

    from sim.discovery import profile
    from sim.discovery.select import folds

    truth, curves, captures = record["truth"], record["curves"], record["captures"]
    n_levels = len(captures[0]["levels"])
    if curves.x_c.shape[2] != 2 * n_levels:
        raise ValueError(f"{record.get('spec')}: curves have {curves.x_c.shape[2]} features, not 2 x {n_levels}: "
                         "record it with --run --keep --free-rms")
    fold_sets = folds(len(captures), None)
    out = {"truth": truth, "verdict": record.get("verdict"), "variants": {}}
    with mock.patch.object(profile, "USE_FREE_RMS", False):
        out["variants"]["mean radius (committed)"] = _profile_variant(captures, mean_radius_only(curves), fold_sets)
    with mock.patch.object(profile, "USE_FREE_RMS", True):
        out["variants"]["mean radius + free rms"] = _profile_variant(captures, curves, fold_sets)
    return out


def free_rms_markdown(diagnoses: dict) -> str:
    variants = list(next(iter(diagnoses.values()))["variants"]) if diagnoses else []
    lines = ["| case | truth | c mm | verdict (run with free rms) | " + " | ".join(
             f"{v}: significant (p)" for v in variants) + " | " + " | ".join(f"{v}: truth's fit, p" for v in variants)
             + " |", "|---|---|---|---|" + "---|" * (2 * len(variants))]
    for name, d in diagnoses.items():
        t = d["truth"]
        sig = [", ".join(f"{c} {x['signature_p']:.0e}" for c, x in d["variants"][v].items() if x["significant"]) or "-"
               for v in variants]
        own = [(f"{_params_text(d['variants'][v][t['cause']]['params'])}, {d['variants'][v][t['cause']]['signature_p']:.1e}"
                if t["cause"] in d["variants"][v] else "") for v in variants]
        lines.append(f"| {name} | {t['cause']} {_params_text(t['params'])} | {1000 * t['bending_length_m']:.0f} | "
                     f"{d.get('verdict') or '?'} | " + " | ".join(sig) + " | " + " | ".join(own) + " |")
    return "\n".join(lines) + "\n"


def diagnose_misfit(record: dict) -> dict:
    """The base-misfit rule (:func:`sim.discovery.profile.base_misfit_test`) on one ``--keep`` record: is the
    base model off the captures' mean radius by more than their scatter? Recorded curves of either feature
    set (the test reads the mean radius only). No simulation."""
    from sim.discovery.profile import base_misfit_test
    from sim.discovery.select import ALPHA, MIN_GAIN, folds

    captures = record["captures"]
    mt = base_misfit_test(captures, record["curves"], folds(len(captures), None), MIN_GAIN, ALPHA / 2)
    return {"truth": record["truth"], "verdict": record.get("verdict"), "misfit_test": mt,
            "verdict_with_rule": "unexplained" if record.get("verdict") == "none" and mt["significant"]
            else record.get("verdict")}


def misfit_markdown(diagnoses: dict) -> str:
    lines = ["| case | truth | c mm | recorded verdict | base misfit held out, mm rms | noise, mm rms | penalised gain "
             "| p | significant | verdict with the rule |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in diagnoses.items():
        t, mt = d["truth"], d["misfit_test"]
        lines.append(f"| {name} | {t['cause']} {_params_text(t['params'])} | {1000 * t['bending_length_m']:.0f} | "
                     f"{d.get('verdict') or '?'} | {mt['held_out_rms_mm']:.2f} | {mt['noise_rms_mm']:.2f} | "
                     f"{mt['gain_penalised']:+.2f} | {mt['p_value']:.1e} | {'yes' if mt['significant'] else 'no'} | "
                     f"{d['verdict_with_rule']} |")
    return "\n".join(lines) + "\n"


def diagnose_profile(record: dict) -> dict:
    """Which rule drops a profile cause? ``record``: what ``--keep`` pickled for one case (truth, curves,
    captures). Re-runs the profile family's held-out comparison on the recorded curves (no simulation) with
    the committed rules and with each noise term removed in turn (the per-feature floor, the curves'
    interpolation error), and measures the truth's signal beyond a bending-length shift
    (:func:`profile_signal`). Diagnosis only: the committed method is not changed by it."""
    from contextlib import nullcontext
    from unittest import mock

    from sim.discovery import profile
    from sim.discovery.profile import profile_candidates, profile_features
    from sim.discovery.select import ALPHA, MIN_GAIN, folds

    truth, curves, captures = record["truth"], record["curves"], record["captures"]
    fold_sets = folds(len(captures), None)
    out = {"truth": truth, "verdict": record.get("verdict"), "variants": {}}
    if truth["cause"] in ("bias_shear_softness", "nonlinear_bending"):
        m = 1.0 - truth["params"]["shear_ratio"] if truth["cause"] == "bias_shear_softness" else truth["params"]["softening"]
        free_rms = curves.x_c.shape[2] == 2 * len(captures[0]["levels"])  # the features the curves hold
        out["signal"] = profile_signal(curves, profile_features(captures, free_rms=free_rms), fold_sets,
                                       truth["cause"], m)
    variants = {"committed": {}, "no feature floor": {"FEATURE_FLOOR_M": 0.0}}
    for name, patch in variants.items():
        with mock.patch.multiple(profile, **patch) if patch else nullcontext():
            null, cands = profile_candidates(captures, curves, fold_sets, MIN_GAIN, ALPHA / 2)
        out["variants"][name] = {c["cause"]: {k: c.get(k) for k in ("params", "gain_penalised", "signature_p",
                                                                 "signature_z", "significant", "nameable")} for c in cands}
    with mock.patch.object(type(curves), "interpolation_error", lambda self: np.zeros(self.x_c.shape[2])):
        null, cands = profile_candidates(captures, curves, fold_sets, MIN_GAIN, ALPHA / 2)
    out["variants"]["no interpolation error"] = {c["cause"]: {k: c[k] for k in ("params", "gain_penalised",
                                                  "signature_p", "signature_z", "significant")} for c in cands}
    out["rule"] = {"min_gain": MIN_GAIN, "alpha": ALPHA / 2}
    return out


def diagnosis_markdown(diagnoses: dict) -> str:
    """One row per diagnosed case: the truth, the signal a bending length cannot mimic, and the profile test
    with the committed rules and with each noise term removed; which rule drops the cause."""
    lines = ["| case | truth | c mm | change beyond c (noise units) | ideal z | committed: fit, pen. gain, p (z) | "
             "no floor: p | no interp. error: p | dropped by | verdict |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in diagnoses.items():
        t = d["truth"]
        if t["cause"] not in ("bias_shear_softness", "nonlinear_bending"):
            continue
        c = d["variants"]["committed"][t["cause"]]
        rule = d["rule"]
        why = [w for w, bad in (("gain", c["gain_penalised"] < rule["min_gain"]),
                                ("projection test", c["signature_p"] >= rule["alpha"])) if bad]
        sig = d.get("signal", {})
        lines.append(f"| {name} | {t['cause']} {_params_text(t['params'])} | {1000 * t['bending_length_m']:.0f} | "
                     f"{sig.get('change_beyond_bending_length', float('nan')):.1f} of "
                     f"{sig.get('change_noise_units', float('nan')):.1f} | {sig.get('ideal_z', float('nan')):.1f} | "
                     f"{_params_text(c['params'])}, {c['gain_penalised']:.2f}, {c['signature_p']:.1e} "
                     f"({c['signature_z']:.1f}) | {d['variants']['no feature floor'][t['cause']]['signature_p']:.1e} | "
                     f"{d['variants']['no interpolation error'][t['cause']]['signature_p']:.1e} | "
                     f"{', '.join(why) or '- (significant)'} | {d.get('verdict') or '?'} |")
    variants = list(next(iter(diagnoses.values()))["variants"]) if diagnoses else []
    lines += ["", "Profile causes significant under each variant (a profile cause on a case whose truth is another "
              "cause or none is a false alarm):", "",
              "| case | truth | verdict | " + " | ".join(variants) + " |", "|---|---|---|" + "---|" * len(variants)]
    for name, d in diagnoses.items():
        cells = [", ".join(f"{c} {x['signature_p']:.0e}" for c, x in d["variants"][v].items() if x["significant"])
                 or "-" for v in variants]
        lines.append(f"| {name} | {d['truth']['cause']} | {d.get('verdict') or '?'} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _params_text(p: dict) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in p.items())


def markdown(result: dict) -> str:
    lines = ["# Smallest detectable magnitude per cause", "",
             "Generated by `python -m sim.discovery.detectability` from " + ", ".join(result["sources"]) + ".",
             "Outcome per case: **named** (the verdict), *sig* (its own candidate significant, another cause named), "
             "missed. Soft: c < 20 mm.", "",
             "| cause | fabric | weakest named | weakest significant | strongest missed | cases (magnitude @ c mm: outcome, "
             "signature p, source) |", "|---|---|---|---|---|---|"]
    fmt = {"named": "**named**", "significant": "*sig*", "missed": "missed"}
    for cause in ("bending_anisotropy", "off_centre", "bias_shear_softness", "nonlinear_bending"):
        for b in ("soft", "stiff"):
            cell = result["limits"].get(cause, {}).get(b)
            if not cell:
                continue
            cases = "; ".join(f"{x['magnitude']:.2f} @ {x['c_mm']:.0f}: {fmt[x['outcome']]}"
                              + (f", p {x['signature_p']:.0e}" if x["signature_p"] is not None else "")
                              + f", {x['source']}" for x in cell["cases"])
            num = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
            lines.append(f"| {cause} ({UNITS[cause]}) | {b} | {num(cell['weakest_named'])} | "
                         f"{num(cell['weakest_significant'])} | {num(cell['strongest_missed'])} | {cases} |")
    nc = result.get("none_cases")
    if nc:
        lines += ["", "## Causes named on `none` cases", "", "| fabric | none cases | cause named (c mm, signature p, source) |",
                  "|---|---|---|"]
        for b in ("soft", "stiff"):
            if b in nc:
                named = "; ".join(f"{x['verdict']} ({x['c_mm']:.0f}, p {x['signature_p']:.1e}, {x['source']})"
                                  for x in nc[b]["named"]) or "-"
                lines.append(f"| {b} | {nc[b]['cases']} | {named} |")
    pr = result.get("offset_power")
    if pr:
        lines += ["", "## off_centre: detection probability of the model-free placement test", "",
                  f"Monte Carlo ({pr['n_draws']} draws per point) of `select.placement_candidate` on {pr['captures']} "
                  f"captures laid at offset d with {1000 * pr['jitter_sd_m']:.1f} mm re-laying jitter per axis, read "
                  "off with the gain and noise calibrated on the rows of " + ", ".join(result["calibration_sources"])
                  + " (true placements reproduced from the seeds, compared with the mean read off the meshes):",
                  "", "| fabric | read-off gain | read-off sd per capture mm (cases) | d at P = 0.5 mm | d at P = 0.9 mm | "
                  "P at d mm |", "|---|---|---|---|---|---|"]
        for b, v in pr["bins"].items():
            pts = ", ".join(f"{1000 * d:.1f}: {p:.2f}" for d, p in zip(pr["offsets_m"], v["probability"]))
            lines.append(f"| {b} | {v['calibration']['gain']:.3f} | {v['calibration']['per_capture_sd_mm']:.2f} "
                         f"({v['calibration']['cases']}) | {_mm(v['d50_m'])} | {_mm(v['d90_m'])} | {pts} |")
    return "\n".join(lines) + "\n"


def _mm(x):
    return "-" if x is None else f"{1000 * x:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_out", nargs="?")
    ap.add_argument("md_out", nargs="?")
    ap.add_argument("--tables", nargs="*", default=[], metavar="CONFUSION_JSON",
                    help="confusion tables whose rows count (and calibrate the placement read-off)")
    ap.add_argument("--dev", nargs="*", default=[], metavar="DEV_JSON", help="development-case rows (--dev-out files)")
    ap.add_argument("--calibrate", nargs="*", metavar="CONFUSION_JSON",
                    help="tables that calibrate the placement read-off (default: --tables); the read-off is model-free, "
                         "so tables of an older selection code with the same generator and simulator count here")
    ap.add_argument("--run", nargs="*", metavar="CAUSE:MAGNITUDE:C_MM:SEED",
                    help="simulate and discover these development cases (one at a time) and append them to --dev-out")
    ap.add_argument("--dev-out", metavar="DEV_JSON")
    ap.add_argument("--keep", metavar="DIR", help="with --run: pickle each case's profile curves and captures here")
    ap.add_argument("--diagnose", nargs="*", metavar="PKL", help="diagnose the profile family on --keep records "
                                                                  "(JSON to stdout) and stop")
    ap.add_argument("--free-rms", action="store_true",
                    help="with --run: discover with profile.USE_FREE_RMS on (the default since the eighth session; "
                         "its curves carry both feature sets); with --diagnose: compare the profile family with and "
                         "without the free-harmonic rms")
    ap.add_argument("--misfit", action="store_true",
                    help="with --diagnose: the base-misfit rule (profile.base_misfit_test) on the records")
    ap.add_argument("--captures", type=int, default=6)
    ap.add_argument("--draws", type=int, default=2000, help="Monte Carlo draws per offset")
    args = ap.parse_args(argv)
    from scanner_io.atomic import atomic_write_text
    from scanner_io.errors import InputError

    if args.diagnose:
        import pickle

        diagnose = diagnose_misfit if args.misfit else diagnose_free_rms if args.free_rms else diagnose_profile
        out = {Path(f).stem: diagnose(pickle.loads(Path(f).read_bytes())) for f in args.diagnose}
        if args.json_out and args.md_out and args.misfit:
            atomic_write_text(Path(args.json_out), json.dumps(out, indent=1, default=str))
            atomic_write_text(Path(args.md_out), "# The base-misfit rule on recorded development cases (no simulation)"
                              "\n\nGenerated by `python -m sim.discovery.detectability OUT.json OUT.md --misfit "
                              "--diagnose KEEP/*.pkl`.\n\n" + misfit_markdown(out))
        elif args.json_out and args.md_out:
            atomic_write_text(Path(args.json_out), json.dumps(out, indent=1, default=str))
            atomic_write_text(Path(args.md_out), (
                "# Profile causes with the free-harmonic rms (development cases)\n\n" + free_rms_markdown(out)
                if args.free_rms else "# Profile causes: which rule drops them (development cases)\n\n"
                + diagnosis_markdown(out)))
        else:
            sys.stdout.write(json.dumps(out, indent=1, default=str) + "\n")
        return 0
    if args.run:
        if not args.dev_out:
            ap.error("--run needs --dev-out")
        from sim.discovery.confusion import run_truth

        path = Path(args.dev_out)
        for spec in args.run:
            try:
                cause, mag, c_mm, seed = spec.split(":")
                truth = dev_truth(cause, float(mag), float(c_mm) / 1000, int(seed))
            except (ValueError, InputError) as exc:  # a bad spec or a magnitude outside the cause's range
                ap.error(f"--run {spec}: {exc}")
            t_cpu = time.process_time()
            from unittest import mock

            from sim.discovery import profile
            from sim.discovery.aniso_null import LockedRecorder

            # LockedRecorder: the locked family's inputs too, so its anisotropy test can be re-run (aniso_null)
            with record_profile_inputs() as rec, record_captures() as caps, LockedRecorder() as locked, \
                    mock.patch.object(profile, "USE_FREE_RMS", bool(args.free_rms) or profile.USE_FREE_RMS):
                row = run_truth(truth, int(seed) * 7919 + 1, int(seed), args.captures)
            row["free_rms"] = bool(args.free_rms) or profile.USE_FREE_RMS
            row.update({"case": f"dev {spec}", "source": f"dev seed {seed}", "cpu_seconds": time.process_time() - t_cpu})
            # re-read before writing: another run may have added rows meanwhile (one case = one row, by name)
            rows = [r for r in (json.loads(path.read_text())["rows"] if path.exists() else []) if r["case"] != row["case"]]
            rows.append(row)
            sys.stderr.write(f"detectability: {spec} -> {row['verdict']} {row['params']}\n")
            atomic_write_text(path, json.dumps({"rows": rows}, indent=1, default=str))
            if args.keep and rec.returned:
                import pickle

                Path(args.keep).mkdir(parents=True, exist_ok=True)
                (Path(args.keep) / (spec.replace(":", "_") + ".pkl")).write_bytes(
                    pickle.dumps({"spec": spec, "truth": truth.to_dict(), "verdict": row["verdict"], "curves": rec.returned[-1],
                                  "captures": caps.returned, "locked": locked.record()}))
        return 0
    if not (args.json_out and args.md_out):
        ap.error("give OUT.json OUT.md (or --run ... --dev-out)")
    tables = [json.loads(Path(f).read_text()) for f in args.tables]
    rows = []
    for f, t in zip(args.tables, tables):
        rows += [{**r, "source": f"seed {t['meta']['seed']}"} for r in t["rows"] if r.get("evaluated", True)]
    for f in args.dev:
        rows += json.loads(Path(f).read_text())["rows"]
    result = {"sources": [f"table seed {t['meta']['seed']}" for t in tables] + [Path(f).name for f in args.dev],
              "limits": detection_limits(rows), "none_cases": false_causes(rows)}
    cal_tables = [json.loads(Path(f).read_text()) for f in args.calibrate] if args.calibrate else tables
    if cal_tables:
        from sim.discovery.synthetic import PLACEMENT_JITTER_M

        cal = calibrate_placement_readoff(cal_tables)
        result["calibration_sources"] = [f"table seed {t['meta']['seed']}" for t in cal_tables]
        offsets = [x / 1000 for x in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)]
        bins = {}
        for b, cb in cal.items():
            p = offset_detection_probability(offsets, args.captures, PLACEMENT_JITTER_M, cb["gain"], cb["per_capture_sd_mm"] / 1000,
                                             n_draws=args.draws)
            bins[b] = {"calibration": cb, "probability": p, "d50_m": crossing(offsets, p, 0.5),
                       "d90_m": crossing(offsets, p, 0.9)}
        result["offset_power"] = {"captures": args.captures, "jitter_sd_m": PLACEMENT_JITTER_M, "n_draws": args.draws,
                                  "offsets_m": offsets, "bins": bins}
    atomic_write_text(Path(args.json_out), json.dumps(result, indent=1, default=str))
    atomic_write_text(Path(args.md_out), markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
