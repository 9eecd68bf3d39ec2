"""Session 12: what the isotropic-mode floor (select.ISO_MODE_FLOOR) costs on weak anisotropy at soft c.

Runs development cases (``CAUSE:MAGNITUDE:C_MM:SEED``, the specs of ``python -m sim.discovery.detectability --run``,
same truth and sample seeds) and records, per case, the anisotropy candidate's F-test p, penalised gain and mode ratio,
the units' projections ``z`` and the isotropic twins' projections ``t`` on the anisotropy response (what a different
floor rule needs, so that it can be re-evaluated without simulating again), the verdict with the current default, and
the verdict that the same selection gives with the floor off (select run a second time on the same inputs, which is
cheap: the profile family's curves are precomputed; only the pipeline's twin re-estimate of a named ratio is skipped).

    PYTHONPATH=. python benchmarks/discover_floor_soft.py OUT.json bending_anisotropy:1.30:14:3100 ...

Rows are appended to OUT.json (one row per spec, re-running a spec replaces its row).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from unittest import mock

import numpy as np

import sim.discovery.pipeline as P
import sim.discovery.select as S
from sim.discovery.confusion import run_truth
from sim.discovery.detectability import dev_truth

seen: dict = {}
_select = S.select


def _projections(sel, models, placement_c2):
    """The units' and the twins' projections on the anisotropy response at the fitted magnitude (as
    select.isotropic_mode_ratio forms them; one unit per capture here, no specimen groups)."""
    aniso = next(m for m in models if m.name == "bending_anisotropy")
    cand = next(c for c in sel.candidates if c["cause"] == "bending_anisotropy")
    z = np.array([aniso.project(cj, cand["_full"]) for cj in sel.material])
    t = None
    if placement_c2 is not None:
        twins = np.zeros_like(sel.material)
        twins[:, :, 1] = placement_c2
        t = np.array([aniso.project(cj, cand["_full"]) for cj in twins])
    return z, t


def recording_select(captures, models, placements=None, groups=None, profile=None, placement_c2=None):
    sel = _select(captures, models, placements=placements, groups=groups, profile=profile, placement_c2=placement_c2)
    with mock.patch.object(S, "ISO_MODE_FLOOR", 0):
        off = _select(captures, models, placements=placements, groups=groups, profile=profile,
                      placement_c2=placement_c2)
    z, t = _projections(sel, models, placement_c2)
    seen.update(z=z, t=t, verdict_no_floor=off.verdict["cause"], params_no_floor=off.verdict.get("params", {}))
    return sel


def _cplx(a):
    return None if a is None else [[float(v.real), float(v.imag)] for v in a]


def run_spec(spec: str) -> dict:
    cause, mag, c_mm, seed = spec.split(":")
    truth = dev_truth(cause, float(mag), float(c_mm) / 1000, int(seed))
    c0 = time.process_time()
    with mock.patch.object(S, "select", recording_select), mock.patch.object(P, "select", recording_select):
        row = run_truth(truth, int(seed) * 7919 + 1, int(seed), 6)  # the seeds of detectability --run
    a = next(c for c in row["candidates_detail"] if c["cause"] == "bending_anisotropy")
    z, t = seen["z"], seen["t"]
    passes_f_and_gain = bool(a["gain_penalised"] >= S.MIN_GAIN and a["signature_p"] < S.ALPHA / 2)
    return {"case": spec, "truth": row["truth"], "c_mm": float(c_mm), "ratio_true": float(mag),
            "verdict": row["verdict"], "params": row["params"],
            "verdict_no_floor": seen["verdict_no_floor"], "params_no_floor": seen["params_no_floor"],
            "aniso_p": a["signature_p"], "aniso_gain_penalised": a["gain_penalised"],
            "aniso_passes_f_and_gain": passes_f_and_gain, "isotropic_mode_ratio": a["isotropic_mode_ratio"],
            "floor": S.ISO_MODE_FLOOR,
            "removed_by_floor_alone": bool(passes_f_and_gain and row["verdict"] != "bending_anisotropy"
                                           and seen["verdict_no_floor"] == "bending_anisotropy"),
            "z": _cplx(z), "t": _cplx(t), "base_refinement": row["base_refinement"],
            "candidates_detail": row["candidates_detail"], "cpu_seconds": time.process_time() - c0}


def main(out: str, specs: list[str]) -> None:
    from scanner_io.atomic import atomic_write_text

    path = Path(out)
    for spec in specs:
        rec = run_spec(spec)
        import os

        rec["load_average"] = "%.1f" % os.getloadavg()[0]
        rows = [r for r in (json.loads(path.read_text())["rows"] if path.exists() else []) if r["case"] != spec]
        rows.append(rec)
        atomic_write_text(path, json.dumps({"rows": rows}, indent=1, default=str))
        print(json.dumps({k: rec[k] for k in ("case", "verdict", "verdict_no_floor", "aniso_p", "aniso_gain_penalised",
                                              "isotropic_mode_ratio", "removed_by_floor_alone", "cpu_seconds")}),
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
