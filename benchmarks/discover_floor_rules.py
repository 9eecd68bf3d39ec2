"""Session 12: alternatives to the fixed isotropic-mode floor (select.ISO_MODE_FLOOR = 1.5), re-evaluated exactly on
stored candidates (no simulation): where a rule only changes whether `bending_anisotropy` passes its floor, the row's
new verdict follows from the stored F test, gain and mode ratio (and, for rules that read the twins' projections,
from the recorded projections).

Sets:
* soft development cases of benchmarks/discover_floor_soft.py (projections z and t recorded);
* the null cases whose anisotropy passes the F test and the gain: seed 2035's (projections in
  discover_aniso_twins_null.jsonl), seeds 2036 and 2037 (mode ratio only: fixed-floor rules there are exact, and
  a rule whose floor never drops below 1 rejects every null whose ratio is below 1);
* true anisotropy cases of committed tables (mode ratio only).

Rules (each a function of the units' projections z and the twins' t, or of the ratio alone):
* ``fixed F``: ratio >= F (0: the floor off);
* ``se K``: ratio >= 1 + K * (relative standard error of the twins' rms, delta method on |t|^2): the floor scales with
  the twins' own sampling error instead of assuming the ~30 % of a 6-twin rms;
* ``max``: |mean z| >= max |t_j| (the units' mean exceeds every isotropic twin's projection);
* ``two-sample K``: |mean z - mean t| >= K * its standard error (sqrt(var z / n + var t / m)): the captures against
  their twins as two samples, so that a lattice mode both lean towards cancels (lead, session 12);
* ``1.50 unless p<0.001``: the floor waived below an F-test p that no none case has reached (empirical).

    PYTHONPATH=. python benchmarks/discover_floor_rules.py OUT.json DEV.json [TABLE.json ...]
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from sim.discovery.select import ALPHA, MIN_GAIN

RESULTS = Path(__file__).resolve().parent / "results"


def _c(pairs) -> np.ndarray:
    return np.array([complex(a, b) for a, b in pairs])


def se_rel(t: np.ndarray) -> float:
    """Relative standard error of rms(t) from the spread of |t|^2 (delta method: se(rms)/rms = se(mean |t|^2) /
    (2 mean |t|^2))."""
    a2 = np.abs(t) ** 2
    return float(a2.std(ddof=1) / (2 * a2.mean() * math.sqrt(len(a2))))


def two_sample(z: np.ndarray, t: np.ndarray) -> float:
    """|mean z - mean t| over its standard error, the complex variances taken about each sample's mean."""
    var = lambda x: float(np.sum(np.abs(x - x.mean()) ** 2) / (len(x) - 1))  # noqa: E731
    return float(abs(z.mean() - t.mean()) / math.sqrt(var(z) / len(z) + var(t) / len(t)))


def rules() -> dict:
    """name -> (needs projections, rule(ratio, z, t, F-test p) -> passes)."""
    out = {f"fixed {f:.2f}": (False, (lambda f: lambda r, z, t, p: r >= f)(f)) for f in (0.0, 1.0, 1.2, 1.3, 1.4, 1.5)}
    for k in (1.5, 2.0, 2.5, 3.0):
        out[f"se {k:.1f}"] = (True, (lambda k: lambda r, z, t, p: r >= 1.0 + k * se_rel(t))(k))
    out["max"] = (True, lambda r, z, t, p: abs(z.mean()) >= np.abs(t).max())
    for k in (2.0, 2.5, 3.0, 3.3):
        out[f"two-sample {k:.1f}"] = (True, (lambda k: lambda r, z, t, p: two_sample(z, t) >= k)(k))
    # empirical, not principled: the 1.5 floor waived where the F test's p lies below every none case's seen so far
    # (120 none cases of seeds 2035-2037: smallest p 0.0017); a same-way-locking null can in principle reach any p
    out["1.50 unless p<0.001"] = (False, lambda r, z, t, p: r >= 1.5 or p < 0.001)
    return out


def passes_f_and_gain(cand: dict) -> bool:
    return cand["gain_penalised"] >= MIN_GAIN and cand["signature_p"] < ALPHA / 2


def aniso(row: dict) -> dict:
    return next(c for c in row["candidates_detail"] if c["cause"] == "bending_anisotropy")


def null_cases() -> list[dict]:
    """The `none` cases whose anisotropy passes the F test and the gain, with their ratio (and z, t where recorded)."""
    recorded = {(r["seed"], r["case"]): r for r in map(json.loads, open(RESULTS / "discover_aniso_twins_null.jsonl"))}
    out = []
    for seed in (2035, 2036, 2037):
        for row in json.load(open(RESULTS / f"discover_none_{seed}.json"))["rows"]:
            a = aniso(row)
            if not passes_f_and_gain(a):
                continue
            rec = recorded.get((seed, row["case"]))
            z = _c(rec["z"]) if rec else None
            t = _c(rec["t"]) if rec else None
            ratio = a["isotropic_mode_ratio"] if a.get("isotropic_mode_ratio") is not None else (
                abs(z.mean()) / math.sqrt(np.mean(np.abs(t) ** 2)))
            out.append({"set": f"none {seed}", "case": row["case"], "c_mm": 1000 * row["truth"]["bending_length_m"],
                        "p": a["signature_p"], "ratio": ratio, "z": z, "t": t})
    return out


def dev_cases(path: str) -> list[dict]:
    out = []
    for r in json.load(open(path))["rows"]:
        out.append({"set": "soft dev", "case": r["case"], "c_mm": r["c_mm"], "ratio_true": r["ratio_true"],
                    "p": r["aniso_p"], "passes_f_and_gain": r["aniso_passes_f_and_gain"],
                    "ratio": r["isotropic_mode_ratio"], "z": _c(r["z"]), "t": _c(r["t"]),
                    "named_no_floor": r["verdict_no_floor"] == "bending_anisotropy"})
    return out


def table_cases(paths: list[str]) -> list[dict]:
    out = []
    for path in paths:
        d = json.load(open(path))
        for r in d["rows"]:
            if r["truth"]["cause"] != "bending_anisotropy":
                continue
            a = aniso(r)
            out.append({"set": f"table {d['meta']['seed']}", "case": r["case"],
                        "c_mm": 1000 * r["truth"]["bending_length_m"], "ratio_true": r["truth"]["params"]["ratio"],
                        "p": a["signature_p"], "passes_f_and_gain": passes_f_and_gain(a),
                        "ratio": a.get("isotropic_mode_ratio"), "verdict": r["verdict"]})
    return out


def evaluate(nulls, devs, tables) -> dict:
    res = {}
    for name, (needs_zt, rule) in rules().items():
        def judge(x):
            if x["ratio"] is None:
                return None
            if needs_zt and x.get("t") is None:
                # a floor >= 1 rejects every case below 1; otherwise the rule cannot be read off this case
                return False if x["ratio"] < 1.0 else None
            return bool(rule(x["ratio"], x.get("z"), x.get("t"), x["p"]))

        null_named = [judge(x) for x in nulls]
        dev_named = [x["passes_f_and_gain"] and judge(x) for x in devs]
        tab = [x for x in tables if x["passes_f_and_gain"]]
        tab_named = [judge(x) for x in tab]
        res[name] = {
            "nulls_named": sum(bool(v) for v in null_named), "nulls_unknown": sum(v is None for v in null_named),
            "nulls": len(nulls),
            "dev_named": sum(bool(v) for v in dev_named), "dev": len(devs),
            "dev_named_cases": [x["case"] for x, v in zip(devs, dev_named) if v],
            "tables_named": sum(bool(v) for v in tab_named), "tables_unknown": sum(v is None for v in tab_named),
            "tables_passing_f": len(tab),
        }
    return res


def _strip(x: dict) -> dict:
    return {k: (v if not isinstance(v, np.ndarray) else None) for k, v in x.items() if k not in ("z", "t")} | (
        {"se_rel": se_rel(x["t"]), "max_t_over_rms": float(np.abs(x["t"]).max() / math.sqrt(np.mean(np.abs(x["t"]) ** 2)))}
        if x.get("t") is not None else {})


def main(out: str, dev: str, tables: list[str]) -> None:
    nulls, devs, tabs = null_cases(), dev_cases(dev), table_cases(tables)
    result = {"rules": evaluate(nulls, devs, tabs), "nulls": [_strip(x) for x in nulls],
              "dev": [_strip(x) for x in devs], "tables": [_strip(x) for x in tabs]}
    Path(out).write_text(json.dumps(result, indent=1, default=str))
    for name, r in result["rules"].items():
        print(f"{name:10s} nulls named {r['nulls_named']}/{r['nulls']} (unknown {r['nulls_unknown']}), soft dev named "
              f"{r['dev_named']}/{r['dev']}, table anisotropy named {r['tables_named']}/{r['tables_passing_f']} passing F "
              f"(unknown {r['tables_unknown']})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
