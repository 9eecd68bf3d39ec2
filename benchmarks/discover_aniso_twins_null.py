"""Session 11 diagnostic: on the anisotropy false alarms of the 40 fresh `none` cases (seed 2035) and on weak true
anisotropy cases (seed 2034), how large is the captures' mean projection on the anisotropy response against the
isotropic twins' own projections (one twin per capture, draped at its measured placement)? If the false alarms'
mean is of the twins' size, the twins measure the null's mode amplitude (docs/discovery.md, "How often a `none`
case gets a cause").

    PYTHONPATH=. python benchmarks/discover_aniso_twins_null.py OUT.jsonl SEED:INDEX ...
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import sim.discovery.select as S
from sim.discovery.confusion import run_case

seen = {}
_select = S.select


def recording_select(captures, models, placements=None, groups=None, profile=None, placement_c2=None):
    sel = _select(captures, models, placements=placements, groups=groups, profile=profile, placement_c2=placement_c2)
    aniso = next(m for m in models if m.name == "bending_anisotropy")
    cand = next(c for c in sel.candidates if c["cause"] == "bending_anisotropy")
    cm = sel.material
    z = np.array([aniso.project(cj, cand["_full"]) for cj in cm])
    seen.update(z=z, t=None)
    if placement_c2 is not None:
        ct = np.zeros_like(cm)
        ct[:, :, 1] = placement_c2
        seen["t"] = np.array([aniso.project(cj, cand["_full"]) for cj in ct])
    return sel


S.select = recording_select
import sim.discovery.pipeline as P  # noqa: E402  (the pipeline imports select by name)

P.select = recording_select


def main(out: str, cases: list[str]) -> None:
    for spec in cases:
        seed, index = (int(x) for x in spec.split(":"))
        c0 = time.process_time()
        row = run_case(index, seed, 6)
        z, t = seen["z"], seen["t"]
        rec = {"seed": seed, "case": index, "truth": row["truth"]["cause"], "truth_params": row["truth"]["params"],
               "c_mm": 1000 * row["truth"]["bending_length_m"], "verdict": row["verdict"],
               "aniso_p": next(c["signature_p"] for c in row["candidates"] if c["cause"] == "bending_anisotropy"),
               "z": [[float(v.real), float(v.imag)] for v in z],
               "abs_mean_z": float(abs(z.mean())), "rms_z_about_mean": float(np.sqrt(np.mean(abs(z - z.mean()) ** 2))),
               "t": None if t is None else [[float(v.real), float(v.imag)] for v in t],
               "abs_mean_t": None if t is None else float(abs(t.mean())),
               "rms_t": None if t is None else float(np.sqrt(np.mean(abs(t) ** 2))),
               "cpu_s": time.process_time() - c0}
        with open(out, "a") as f:
            f.write(json.dumps(rec) + "\n")
        print(json.dumps({k: rec[k] for k in ("seed", "case", "truth", "c_mm", "verdict", "aniso_p", "abs_mean_z",
                                              "rms_z_about_mean", "abs_mean_t", "rms_t")}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
