"""The anisotropy test's null distribution (issue 5, docs/discovery.md "The anisotropy test's null").

The locked family's anisotropy signature test (:func:`sim.discovery.select.select`) asks whether the
per-unit projections of the 2nd harmonic on the anisotropy response have a non-zero complex mean, by the
F test that assumes ISOTROPIC scatter (:func:`sim.discovery.repeatability.isotropic_mean_test`). This module
records what that test is handed on development cases (``detectability --run ... --keep``:
:func:`record_locked_inputs`) and re-runs it without simulation (:func:`rerun_locked`), so that its
p-values on cases without anisotropy can be collected (:func:`null_summary`: uniformity, the false-alarm
rate at a level with its binomial interval) and the scatter's shape looked at (its two principal
variances: isotropic scatter has them equal).

Run: ``python -m sim.discovery.aniso_null OUT.json OUT.md KEEP/*.pkl``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from sim.discovery.detectability import RecordReturns


class RecordCalls(RecordReturns):
    """Wrap ``module.name`` and keep the positional and keyword arguments of every call (``calls``) and
    every value returned (``returned``); the original is restored on exit."""

    def __init__(self, module, name: str):
        super().__init__(module, name)
        self.calls = []

    def _record(self, args: tuple, kwargs: dict, value) -> None:
        self.calls.append((args, kwargs))
        super()._record(args, kwargs, value)


class LockedRecorder:
    """Records, during one :func:`sim.discovery.pipeline.discover_captures` run, what the locked family's
    selection needs: the response curves (pipeline.measure_responses) and select's captures, placements,
    groups and twin 2nd harmonics (pipeline.select; the profile callable is dropped: not picklable)."""

    def __enter__(self):
        from sim.discovery import pipeline

        self._resp = RecordCalls(pipeline, "measure_responses").__enter__()
        self._sel = RecordCalls(pipeline, "select").__enter__()
        return self

    def __exit__(self, *exc):
        self._sel.__exit__(*exc)
        self._resp.__exit__(*exc)
        return False

    def record(self) -> dict | None:
        if not self._resp.returned or not self._sel.calls:
            return None
        resp = self._resp.returned[-1]
        args, kwargs = self._sel.calls[-1]
        names = ("captures", "models", "placements", "groups")
        a = dict(zip(names, args))
        a.update({k: v for k, v in kwargs.items() if k in names + ("placement_c2",)})
        return {"aniso_t": resp.aniso_t, "aniso_p2": resp.aniso_p2, "offset_d": resp.offset_d,
                "offset_p1": resp.offset_p1, "offset_p2": resp.offset_p2,
                "placements": a.get("placements"), "groups": a.get("groups"), "placement_c2": a.get("placement_c2")}


def compact_record(record: dict) -> dict:
    """What :func:`rerun_locked` needs of a ``--keep`` record (a few kB instead of ~17 MB): the truth, the
    captures cut to their mean radius and harmonics 1-2 per level, and the locked family's inputs."""
    caps = [{"name": c.get("name"), "placement_offset_m": c.get("placement_offset_m"),
             "levels": [{"z_m": l["z_m"], "a": list(l["a"][:3]), "b": list(l["b"][:3])} for l in c["levels"]]}
            for c in record["captures"]]
    return {"spec": record.get("spec"), "truth": record["truth"], "verdict": record.get("verdict"), "captures": caps,
            "locked": record["locked"]}


def rerun_locked(record: dict) -> dict:
    """The locked family's selection re-run on a ``--keep`` record (captures + ``locked``), without simulation,
    with the signature test's p-value under isotropic scatter (the method up to the eighth session) and under
    the projections' own shape (:func:`sim.discovery.repeatability.shaped_mean_test`), and Hotelling's T^2 on
    the same projections for reference; the locked verdict (no profile family) under each."""
    from unittest import mock

    from sim.discovery import select as sel_mod
    from sim.discovery.repeatability import hotelling_mean_test
    from sim.discovery.select import anisotropy_model, folds, group_means, locked_coefficients, offset_model, select

    lk = record["locked"]
    captures = record["captures"]
    models = [anisotropy_model(lk["aniso_t"], lk["aniso_p2"]), offset_model(lk["offset_d"], lk["offset_p1"], lk["offset_p2"])]
    out = {}
    for name, shaped in (("isotropic", False), ("shaped", True)):
        with mock.patch.object(sel_mod, "SHAPED_SIGNATURE_TEST", shaped):
            sel = select(captures, models, lk["placements"], lk["groups"], None, lk["placement_c2"])
        cand = {x["cause"]: x for x in sel.candidates}
        an = cand["bending_anisotropy"]
        out[name] = {"p": float(an["signature_p"]), "significant": bool(an["significant"]), "verdict": sel.verdict["cause"]}
    c = locked_coefficients(captures)
    c_mat = material_c(c, lk, cand["off_centre"]["significant"], models[1])
    full = an["_full"]
    proj = np.array([models[0].project(cj, full) for cj in c_mat])
    units = group_means(proj, folds(len(captures), lk["groups"]))
    d = units - units.mean()
    return {**out, "p_hotelling": hotelling_mean_test(units)[1], "noncircularity": noncircularity(units),
            "noncircularity_p": noncircularity_p(units),
            # the scatter's long axis in the projection's complex plane (0: along the response's own phase)
            "major_axis_deg": float(np.degrees(np.angle(np.sum(d ** 2))) / 2 % 180.0),
            "mean_phase_deg": float(np.degrees(np.angle(units.mean())) % 360.0),
            "ratio": an["params"]["ratio"], "gain_penalised": an["gain_penalised"],
            "placement_significant": bool(cand["off_centre"]["significant"]), "projections_mm2": (1e6 * units).tolist()}


def material_c(c: np.ndarray, lk: dict, placement_significant: bool, offset) -> np.ndarray:
    """c with the placement's 2nd harmonic removed as :func:`sim.discovery.select.select` removes it."""
    from sim.discovery.select import correct_for_placement

    if lk["placements"] is None:
        return c
    if lk["placement_c2"] is not None and placement_significant:
        out = c.copy()
        out[:, :, 1] -= np.asarray(lk["placement_c2"], dtype=complex)
        return out
    return correct_for_placement(c, np.asarray(lk["placements"], dtype=complex), offset)


def principal_variances(z: np.ndarray) -> tuple[float, float, float]:
    """(larger, smaller principal variance of the complex sample about its mean, the larger one's axis in the
    complex plane, degrees): isotropic scatter has the two equal."""
    x = np.stack([z.real, z.imag], axis=1)
    w, v = np.linalg.eigh(np.cov(x, rowvar=False))
    return float(w[1]), float(w[0]), float(math.degrees(math.atan2(v[1, 1], v[0, 1])) % 180.0)


def binomial_ci(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson interval of a binomial proportion."""
    from scipy.stats import beta

    a = 1 - level
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def null_summary(ps: Sequence[float], alpha: float) -> dict:
    """Uniformity of null p-values (Kolmogorov-Smirnov against U(0, 1); counts below 0.01, 0.05, 0.1, 0.5) and
    the false-alarm rate at ``alpha`` with its 95 % Clopper-Pearson interval."""
    from scipy.stats import kstest

    ps = np.asarray(ps, dtype=float)
    n = len(ps)
    k = int(np.sum(ps < alpha))
    out = {"n": n, "alpha": alpha, "false_alarms": k, "rate": k / n if n else None,
           "rate_ci95": binomial_ci(k, n) if n else None,
           "below": {str(q): int(np.sum(ps < q)) for q in (0.005, 0.01, 0.05, 0.1, 0.5)}}
    if n >= 3:
        out["ks_uniform_p"] = float(kstest(ps, "uniform").pvalue)
    return out


def noncircularity(z: np.ndarray) -> float:
    """|sum (z - mean)^2| / sum |z - mean|^2 in [0, 1]: 0 for scatter equal in every direction, 1 for scatter
    along one line ((major - minor) / (major + minor) of the sample's principal variances)."""
    d = np.asarray(z, dtype=complex) - np.mean(z)
    den = float(np.sum(np.abs(d) ** 2))
    return float(abs(np.sum(d ** 2)) / den) if den > 0 else 0.0


def noncircularity_p(z: np.ndarray, n_draws: int = 20000, seed: int = 0) -> float:
    """P(noncircularity >= observed) for the same number of circular Gaussian samples (Monte Carlo): the
    test of the isotropic-scatter assumption that the anisotropy test makes."""
    rng = np.random.default_rng(seed)
    m = len(z)
    sims = rng.normal(size=(n_draws, m)) + 1j * rng.normal(size=(n_draws, m))
    d = sims - sims.mean(axis=1, keepdims=True)
    e = np.abs(np.sum(d ** 2, axis=1)) / np.sum(np.abs(d) ** 2, axis=1)
    return float((np.sum(e >= noncircularity(z)) + 1) / (n_draws + 1))


def _stiff(c_mm: float) -> bool:
    from sim.discovery.synthetic import SOFT_STIFF_SPLIT_M

    return c_mm / 1000 >= SOFT_STIFF_SPLIT_M


def summarise(cases: dict, alpha: float) -> dict:
    """Null summaries (cases whose truth is not anisotropy: all, soft, stiff) under both p-values, the pooled
    noncircularity test (KS of the per-case noncircularity p against uniform), and the anisotropy cases."""
    from scipy.stats import kstest

    out = {"alpha": alpha, "null": {}, "anisotropy": {}}
    null = {k: v for k, v in cases.items() if v["truth"]["cause"] != "bending_anisotropy"}
    strata = {"all": list(null.values()),
              "soft": [v for v in null.values() if not _stiff(1000 * v["truth"]["bending_length_m"])],
              "stiff": [v for v in null.values() if _stiff(1000 * v["truth"]["bending_length_m"])]}
    for s, rows in strata.items():
        if not rows:
            continue
        out["null"][s] = {t: null_summary([r[t]["p"] for r in rows], alpha) for t in ("isotropic", "shaped")}
        out["null"][s]["hotelling"] = null_summary([r["p_hotelling"] for r in rows], alpha)
        nc = [r["noncircularity_p"] for r in rows]
        out["null"][s]["noncircularity"] = {"median": float(np.median([r["noncircularity"] for r in rows])),
                                            "ks_uniform_p": float(kstest(nc, "uniform").pvalue) if len(nc) >= 3 else None,
                                            "below_0.05": int(np.sum(np.asarray(nc) < 0.05)), "n": len(nc)}
    out["anisotropy"] = {k: {t: v[t] for t in ("isotropic", "shaped")} for k, v in cases.items()
                         if v["truth"]["cause"] == "bending_anisotropy"}
    return out


def _g(x) -> str:
    return "-" if x is None else f"{x:.2g}"


def markdown(cases: dict, summary: dict) -> str:
    a = summary["alpha"]
    lines = ["| case | truth | c mm | p isotropic | p shaped | p Hotelling | noncirc. (p) | long axis deg | ratio | "
             "locked verdict iso / shaped |", "|---|---|---|---|---|---|---|---|---|---|"]
    for k, v in sorted(cases.items(), key=lambda kv: (kv[1]["truth"]["cause"], kv[1]["truth"]["bending_length_m"])):
        t = v["truth"]
        lines.append(f"| {k} | {t['cause']} {t['params']} | {1000 * t['bending_length_m']:.0f} | {v['isotropic']['p']:.4f} | "
                     f"{v['shaped']['p']:.4f} | {v['p_hotelling']:.4f} | {v['noncircularity']:.2f} ({v['noncircularity_p']:.3f}) | "
                     f"{v['major_axis_deg']:.0f} | {v['ratio']:.3f} | {v['isotropic']['verdict']} / {v['shaped']['verdict']} |")
    lines += ["", f"Null cases (truth not anisotropy), false alarms at alpha {a} (95 % Clopper-Pearson), KS of p against "
              "uniform, counts below 0.005 / 0.01 / 0.05 / 0.1 / 0.5:", "",
              "| stratum | test | n | false alarms | rate (95 % CI) | KS p | below 0.005, 0.01, 0.05, 0.1, 0.5 |", "|---|---|---|---|---|---|---|"]
    for s, d in summary["null"].items():
        for t in ("isotropic", "shaped", "hotelling"):
            x = d[t]
            lo, hi = x["rate_ci95"]
            lines.append(f"| {s} | {t} | {x['n']} | {x['false_alarms']} | {x['rate']:.3f} ({lo:.3f}-{hi:.3f}) | "
                         f"{_g(x.get('ks_uniform_p'))} | {', '.join(str(x['below'][q]) for q in x['below'])} |")
        nc = d["noncircularity"]
        lines.append(f"| {s} | noncircularity of the projections | {nc['n']} | median {nc['median']:.2f} | "
                     f"{nc['below_0.05']} below 0.05 | {_g(nc['ks_uniform_p'])} | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_out")
    ap.add_argument("md_out")
    ap.add_argument("records", nargs="+", metavar="PKL", help="detectability --run --keep records")
    ap.add_argument("--compact", metavar="DIR", help="also write each record cut to what this re-run needs (kB, "
                                                     "committable) into DIR")
    ap.add_argument("--alpha", type=float, default=None, help="per-test level (default: the locked family's Bonferroni level)")
    args = ap.parse_args(argv)
    import pickle

    from scanner_io.atomic import atomic_write_text
    from sim.discovery.select import ALPHA

    alpha = args.alpha if args.alpha is not None else ALPHA / 2
    cases, skipped = {}, []
    for f in args.records:
        rec = pickle.loads(Path(f).read_bytes())
        if not rec.get("locked"):
            skipped.append(Path(f).name)  # recorded before the locked inputs were kept
            continue
        cases[Path(f).stem] = {"truth": rec["truth"], **rerun_locked(rec)}
        if args.compact:
            Path(args.compact).mkdir(parents=True, exist_ok=True)
            (Path(args.compact) / Path(f).name).write_bytes(pickle.dumps(compact_record(rec)))
    if not cases:
        sys.stderr.write("aniso_null: none of the records carries the locked family's inputs (record them with "
                         "detectability --run --keep)\n")
        return 2
    summary = summarise(cases, alpha)
    atomic_write_text(Path(args.json_out), json.dumps({"summary": summary, "cases": cases, "skipped": skipped},
                                                      indent=1, default=str))
    atomic_write_text(Path(args.md_out), "# The anisotropy test's null on development cases (no simulation)\n\n"
                      "Generated by `python -m sim.discovery.aniso_null OUT.json OUT.md KEEP/*.pkl`.\n\n"
                      + markdown(cases, summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
