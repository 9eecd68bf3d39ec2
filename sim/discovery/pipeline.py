"""Discovery of one fabric from its captures: residuals, locking, responses, held-out selection.

:func:`discover_captures` returns the DESIGN §5 ``discover`` dict (plus the evidence behind it). Steps:

1. phase locking of harmonics 1-4 across the captures (measurement only);
2. the base model: the isotropic linear model at a bending length from a given fit (``workbench fit``), a
   given value, or the expert database's start point (no iterative fit: stated in the output);
3. one Warp batch of base and cause-response drapes (response curves over magnitudes) (:mod:`sim.discovery.response`);
4. the residual spectrum of the measured captures against the base drapes;
5. leave-one-capture-out selection (:mod:`sim.discovery.select`); where the captures carry their placement
   offsets measured on the meshes (``placement_offset_m``, :mod:`sim.discovery.placement`), ``off_centre``
   is judged on those, model-free.

"""

from __future__ import annotations

import math
import time
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.discovery.catalogue import CAUSES
from sim.discovery.placement import capture_offsets
from sim.discovery.repeatability import locking_table
from sim.discovery.residuals import largest_residuals, residual_spectrum, spectrum_json
from sim.discovery.response import SimSettings, measure_responses, refine_bending_length
from sim.discovery.select import MIN_GAIN, anisotropy_model, offset_model, select

DEFAULT_BENDING_LENGTH_M = 0.02
# an anisotropy verdict's ratio re-fitted on twins at the units' placements (sim.discovery.anisotropy_twins);
# off: the ratio of the centred response curve, as up to the seed-2032 table
TWIN_RATIO = True


def base_bending_length(captures: Sequence[dict], levels_z_m: Sequence[float]) -> tuple[float, str]:
    """Bending length of the base model from the expert database's isotropic start point, or a default."""
    try:
        from sim.fitting.expert_db import DEFAULT_DATABASE, ExpertDatabase, model_mismatch
        from sim.fitting.start import group_sets, start_point

        for attempt in range(20):  # another process reading the same SQLite file may hold a lock briefly
            try:
                with ExpertDatabase(DEFAULT_DATABASE) as db:
                    db_meta = db.meta()
                    db_levels = db_meta.get("levels_z_m")
                    rows = db.drapes()
                break
            except InputError as exc:
                if "locked" not in str(exc) or attempt == 19:
                    raise
                time.sleep(0.5)
        if db_levels is None or len(db_levels) != len(levels_z_m) or \
                max(abs(a - b) for a, b in zip(db_levels, levels_z_m)) > 1e-6:
            return DEFAULT_BENDING_LENGTH_M, "default 20 mm (the captures' levels differ from the expert database's)"
        x = start_point(group_sets(rows), list(captures), "surrogate", fit_ratio=False)
        c = float(np.clip(math.exp(x[0]), 0.005, 0.08))
        note = model_mismatch(db_meta)  # the start only: the refinement simulates with this code's model
        return c, "expert-database start point (isotropic surrogate lookup, no iterative fit)" + (
            f"; warning: {note}" if note else "")
    except (OSError, ImportError) as exc:  # a missing database is not the user's input error
        return DEFAULT_BENDING_LENGTH_M, f"default 20 mm (expert database unavailable: {exc})"


def capture_groups(captures: Sequence[dict]) -> list | None:
    """Specimen labels (``specimen`` in every capture dict) when they group the captures (some specimen
    re-draped more than once, at least 3 specimens); else None: every capture is its own unit."""
    labels = [c.get("specimen") for c in captures]
    if any(x is None for x in labels):
        return None
    distinct = set(labels)
    return labels if 3 <= len(distinct) < len(labels) else None


def twin_placements(captures: Sequence[dict], groups: list | None) -> np.ndarray | None:
    """(units,) complex: the mean measured placement offset of each held-out unit (capture, or specimen),
    where its profile-family twin is laid; None when the captures carry no placements (sections only)."""
    from sim.discovery.select import folds

    w = capture_offsets(captures)
    if w is None:
        return None
    return np.array([w[f].mean() for f in folds(len(captures), groups)])


def twin_c2(captures: Sequence[dict], groups: list | None, twin_caps: list | None, placements: np.ndarray,
            offset_model) -> np.ndarray | None:
    """(M, L) complex: the 2nd harmonic each capture's placement alone makes, from the isotropic twin of
    its held-out unit (draped at the unit's measured offset, base bending length); where a twin failed, the
    offset response at the capture's offset."""
    from sim.discovery.select import folds, locked_coefficients

    if twin_caps is None:
        return None
    m = len(captures)
    out = np.empty((m, len(captures[0]["levels"])), dtype=complex)
    for u, f in enumerate(folds(m, groups)):
        if twin_caps[u] is not None:
            out[f] = locked_coefficients([twin_caps[u]])[0, :, 1]
        else:
            for j in f:
                out[j] = offset_model.predict({"w": complex(placements[j]).conjugate()})[:, 1]
    return out


def _add_note(verdict: dict, note: str) -> None:
    """Append ``note`` to the verdict's note (joined by "; "), or make it the note."""
    verdict["note"] = f"{verdict['note']}; {note}" if verdict.get("note") else note


def discover_captures(captures: Sequence[dict], meta, bending_length_m: float | None = None,
                      base_source: str | None = None, seeds: Sequence[int] = (0, 1, 2),
                      settings: SimSettings | None = None) -> dict:
    """The discover result for capture dicts measured at common levels (see the module notes)."""
    from sim.fitting.capture import same_levels

    t0 = time.perf_counter()
    settings = settings or SimSettings()
    if len(captures) < 3:
        raise InputError(f"discovery needs at least 3 captures (re-drapes) of the fabric to tell a repeatable "
                         f"pattern from noise; got {len(captures)}")
    levels = same_levels(captures)
    warp = float(getattr(meta, "warp_angle_deg", 0.0) or 0.0)
    locking = locking_table(captures, warp, harmonics=(1, 2, 3, 4))
    refinement = {"refined": False, "reason": "bending length given"}
    groups = capture_groups(captures)
    twins = twin_placements(captures, groups)
    if bending_length_m is None:
        start, base_source = base_bending_length(captures, levels)
        bending_length_m, refinement = refine_bending_length(captures, start, meta, levels, list(seeds), settings,
                                                             placements=twins)
        if refinement["refined"]:
            base_source += f", refined by simulation to the mean radius per level (x {refinement['factor']:.2f})"
    # the profile causes' references (and, where no refinement drapes exist, bending lengths around the base)
    import dataclasses

    from sim.discovery.profile import PROFILE_CAUSES, build_curves, profile_candidates, reference_changes, \
        reference_magnitudes
    from sim.discovery.response import at_placements, base_params

    from sim.discovery.profile import PROFILE_G_STEPS

    # the profile family's drapes: with placements, one twin per held-out unit at its measured placement
    # (the base bending length too: the locked family's base drapes stay centred, as its responses are paired
    # with them), else centred with every seed
    g_steps = sorted({d for c in PROFILE_CAUSES for d in PROFILE_G_STEPS[c]} | ({0.0} if twins is not None else set()))
    profile_params = [(f"c/{dg}", base_params(bending_length_m * math.exp(dg), meta))
                      for dg in g_steps if dg != 0.0 or twins is not None]
    for cause in PROFILE_CAUSES:
        for dg in PROFILE_G_STEPS[cause]:
            c_ref = base_params(bending_length_m * math.exp(dg), meta)
            profile_params += [(f"{cause}/{dg}/{k}", dataclasses.replace(c_ref, **ch).validate())
                               for k, ch in enumerate(reference_changes(cause))]
    if not refinement.get("_groups"):
        profile_params += [(f"c/{math.log(f)}", base_params(bending_length_m * f, meta)) for f in (0.8,)]
    if twins is not None:
        resp = measure_responses(bending_length_m, meta, levels, list(seeds), settings,
                                 extra_sets=[(label, at_placements(p, twins)) for label, p in profile_params])
    else:
        resp = measure_responses(bending_length_m, meta, levels, list(seeds), settings, extra=profile_params)
    c_groups = list(refinement.pop("_groups", None) or []) + \
        [(bending_length_m * math.exp(float(label[2:])), caps) for label, caps in resp.extra.items()
         if label.startswith("c/")]
    if twins is None:
        c_groups.append((bending_length_m, resp.base_all))
    curves = build_curves(c_groups, bending_length_m, resp.base_all,
                          {cause: [(dg, float(m), resp.extra[f"{cause}/{dg}/{k}"]) for dg in PROFILE_G_STEPS[cause]
                                   for k, m in enumerate(reference_magnitudes(cause))] for cause in PROFILE_CAUSES},
                          paired=twins is not None)
    spectrum = residual_spectrum(captures, resp.base_captures, warp, order=min(settings.order, 20))
    models = [anisotropy_model(resp.aniso_t, resp.aniso_p2),
              offset_model(resp.offset_d, resp.offset_p1, resp.offset_p2)]
    placements = capture_offsets(captures)
    placement_c2 = None
    # the twins are drapes of the base model: where its bending length stopped at the refinement's bound the
    # base does not fit the fabric, and the twins' own 2nd harmonic is no measure of the placement's (real
    # fabric 03: base at its bound, mean-radius misfit 7.2 mm, no locked 2nd harmonic, named anisotropy 14.9
    # from the twins' c_2 alone); the offset response's correction is used there instead
    base_at_bound = bool(refinement.get("at_limit"))
    if twins is not None and not base_at_bound:
        placement_c2 = twin_c2(captures, groups, resp.extra.get("c/0.0"), placements, models[1])
    sel = select(captures, models, placements, groups,
                 profile=lambda fold_sets, alpha: profile_candidates(captures, curves, fold_sets, MIN_GAIN, alpha),
                 placement_c2=placement_c2)
    simulations = resp.simulations + int(refinement.get("simulations", 0))
    verdict = sel.verdict
    if base_at_bound:
        verdict["base_at_bound"] = True
        if verdict["cause"] not in ("none", "off_centre"):  # off_centre is judged model-free
            _add_note(verdict, "the base bending length stopped at its refinement bound: the base model does not fit "
                               "the fabric's mean radius, so a model-based cause is a rough estimate")
    ratio_twins = None
    if verdict["cause"] == "bending_anisotropy" and TWIN_RATIO and twins is not None:
        from sim.discovery.anisotropy_twins import reestimate_ratio

        # the centred response curve reads the ratio low (the captures' placements weaken their 2nd harmonic):
        # the ratio fitted again on twins laid at the units' placements (docs/discovery.md "The anisotropy
        # ratio's bias"); the verdict and the axis stay the selection's
        ratio_twins = reestimate_ratio(sel, captures, groups, twins, bending_length_m, meta, levels, list(seeds),
                                       settings)
        simulations += ratio_twins["simulations"]
        if ratio_twins["ratio"] is not None:
            # copies: the candidate keeps the selection's (centred-curve) estimate
            verdict["params"] = {**verdict["params"], "ratio": ratio_twins["ratio"]}
            verdict["params_se"] = {**verdict.get("params_se", {}), "ratio": ratio_twins["ratio_se"]}
        verdict["ratio_estimate"] = ratio_twins
    if verdict["cause"] == "bending_anisotropy":
        verdict["params"]["axis_from_declared_warp_deg"] = (verdict["params"]["axis_deg"] - warp + 90.0) % 180.0 - 90.0
    candidates = []
    largest_ratio = float(np.exp(np.max(resp.aniso_t)))
    for x in sel.candidates:
        x = {k: v for k, v in x.items() if k != "_full"}
        if x["cause"] == "bending_anisotropy":
            # past the largest simulated reference the response curve is extrapolated linearly: say so
            x["extrapolated"] = bool(x["params"].get("ratio", 1.0) > largest_ratio)
        candidates.append(x)
    if ratio_twins is not None and ratio_twins["ratio"] is not None:
        if ratio_twins["extrapolated"]:
            _add_note(verdict, f"ratio beyond the largest twin reference ({max(ratio_twins['reference_ratios']):.3g}): "
                               "the response is extrapolated there, so the ratio is a rough estimate")
    elif verdict["cause"] == "bending_anisotropy" and verdict["params"]["ratio"] > largest_ratio:
        _add_note(verdict, f"ratio beyond the largest simulated reference ({largest_ratio:g}): the response curve is "
                           "extrapolated there, so the ratio is a rough estimate (the axis is not affected)")
    not_evaluated = [{"cause": c.name, "reason": c.not_evaluated_reason} for c in CAUSES.values() if not c.evaluated]
    baseline = {**sel.baseline, "model": "isotropic linear (bending length only)",
                "bending_length_m": bending_length_m, "bending_length_source": base_source,
                "bending_length_refinement": refinement,
                "largest_residuals": largest_residuals(spectrum)}
    return {"baseline": baseline, "candidates": candidates, "verdict": verdict, "not_evaluated": not_evaluated,
            "repeatable_residual": sel.repeatable, "selection_rule": sel.rule, "locking": locking,
            "residual_spectrum": spectrum_json(spectrum), "responses": {**resp.to_dict(), "profile": curves.to_dict()},
            "levels_z_m": levels, "warp_angle_deg": warp, "captures": len(captures),
            "_base_captures": resp.base_captures, "simulations": simulations, "seconds": time.perf_counter() - t0}
