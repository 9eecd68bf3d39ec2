"""Discovery of one fabric from its captures: residuals, locking, responses, held-out selection, refinement.

:func:`discover_captures` returns the DESIGN §5 ``discover`` dict (plus the evidence behind it). Steps:

1. phase locking of harmonics 1-4 across the captures (measurement only);
2. the base model: the isotropic linear model at a bending length from a given fit (``workbench fit``), a
   given value, or the expert database's start point (no iterative fit: stated in the output);
3. one Warp batch of base and cause-response drapes (:mod:`sim.discovery.response`);
4. the residual spectrum of the measured captures against the base drapes;
5. leave-one-capture-out selection (:mod:`sim.discovery.select`);
6. the named cause's parameters refined by one secant step through a simulation at the fitted values.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.discovery.catalogue import CAUSES
from sim.discovery.repeatability import locking_table
from sim.discovery.residuals import harmonic_stack, largest_residuals, residual_spectrum, spectrum_json
from sim.discovery.response import (SimSettings, _paired_mean, base_params, measure_responses, secant_scale,
                                    simulate_captures)
from sim.discovery.select import anisotropy_model, offset_model, select

DEFAULT_BENDING_LENGTH_M = 0.02


def base_bending_length(captures: Sequence[dict], levels_z_m: Sequence[float]) -> tuple[float, str]:
    """Bending length of the base model from the expert database's isotropic start point, or a default."""
    try:
        from sim.fitting.expert_db import DEFAULT_DATABASE, ExpertDatabase
        from sim.fitting.start import group_sets, start_point

        with ExpertDatabase(DEFAULT_DATABASE) as db:
            db_levels = db.meta().get("levels_z_m")
            rows = db.drapes()
        if db_levels is None or len(db_levels) != len(levels_z_m) or \
                max(abs(a - b) for a, b in zip(db_levels, levels_z_m)) > 1e-6:
            return DEFAULT_BENDING_LENGTH_M, "default 20 mm (the captures' levels differ from the expert database's)"
        x = start_point(group_sets(rows), list(captures), "surrogate", fit_ratio=False)
        c = float(np.clip(math.exp(x[0]), 0.005, 0.08))
        return c, "expert-database start point (isotropic surrogate lookup, no iterative fit)"
    except (OSError, ImportError) as exc:  # a missing database is not the user's input error
        return DEFAULT_BENDING_LENGTH_M, f"default 20 mm (expert database unavailable: {exc})"


def _refine(name: str, full: dict, captures, resp, meta, settings) -> tuple[dict, float]:
    """One secant step of the named cause's magnitude through a simulation at the fitted parameters."""
    import dataclasses

    base = base_params(resp.bending_length_m, meta)
    c = harmonic_stack(captures, 2)[1]
    if name == "bending_anisotropy":
        u = full["u"]
        if abs(u) < 1e-6:
            return {}, 1.0
        p = CAUSES[name].cloth_params(base, {"ratio": min(math.exp(abs(u)), 10.0), "axis_deg": full["axis_deg"]})
        sims = simulate_captures([p] * len(resp.seeds), resp.seeds, resp.levels_z_m, meta, settings)
        scale = secant_scale(c[:, :, 1].mean(axis=0), resp.g2 * u, _paired_mean(sims, resp.base_captures_all, 2))
        u2 = u * scale
        return {"ratio": math.exp(abs(u2)), "axis_deg": (-math.degrees(np.angle(u2)) / 2.0) % 180.0}, scale
    if name == "off_centre":
        w = full["w"]
        if abs(w) < 1e-6:
            return {}, 1.0
        p = dataclasses.replace(base, offset_x=w.real, offset_y=-w.imag).validate()
        sims = simulate_captures([p] * len(resp.seeds), resp.seeds, resp.levels_z_m, meta, settings)
        scale = secant_scale(c[:, :, 0].mean(axis=0), resp.g1 * w, _paired_mean(sims, resp.base_captures_all, 1))
        w2 = w * scale
        return {"dx_mm": 1000 * w2.real, "dy_mm": -1000 * w2.imag}, scale
    return {}, 1.0


def discover_captures(captures: Sequence[dict], meta, bending_length_m: float | None = None,
                      base_source: str | None = None, seeds: Sequence[int] = (0, 1, 2),
                      settings: SimSettings | None = None, refine: bool = True) -> dict:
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
    if bending_length_m is None:
        bending_length_m, base_source = base_bending_length(captures, levels)
    resp = measure_responses(bending_length_m, meta, levels, list(seeds), settings)
    spectrum = residual_spectrum(captures, resp.base_captures, warp, order=min(settings.order, 20))
    models = [anisotropy_model(resp.g2), offset_model(resp.g1, resp.h2)]
    sel = select(captures, models)
    simulations = resp.simulations
    verdict = sel.verdict
    if refine and verdict["cause"] in ("bending_anisotropy", "off_centre"):
        cand = next(x for x in sel.candidates if x["cause"] == verdict["cause"])
        refined, scale = _refine(verdict["cause"], cand["_full"], captures, resp, meta, settings)
        simulations += len(resp.seeds)
        if refined:
            verdict = {**verdict, "params_linear": verdict["params"], "params": refined, "secant_scale": scale}
            cand["params_linear"], cand["params"] = cand["params"], refined
    if verdict["cause"] == "bending_anisotropy":
        verdict["params"]["axis_from_declared_warp_deg"] = (verdict["params"]["axis_deg"] - warp + 90.0) % 180.0 - 90.0
    candidates = []
    for x in sel.candidates:
        x = {k: v for k, v in x.items() if k != "_full"}
        candidates.append(x)
    not_evaluated = [{"cause": c.name, "reason": c.not_evaluated_reason} for c in CAUSES.values() if not c.evaluated]
    baseline = {**sel.baseline, "model": "isotropic linear (bending length only)",
                "bending_length_m": bending_length_m, "bending_length_source": base_source,
                "largest_residuals": largest_residuals(spectrum)}
    return {"baseline": baseline, "candidates": candidates, "verdict": verdict, "not_evaluated": not_evaluated,
            "repeatable_residual": sel.repeatable, "selection_rule": sel.rule, "locking": locking,
            "residual_spectrum": spectrum_json(spectrum), "responses": resp.to_dict(),
            "levels_z_m": levels, "warp_angle_deg": warp, "captures": len(captures),
            "simulations": simulations, "seconds": time.perf_counter() - t0}
