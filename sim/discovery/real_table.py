"""Collect `workbench discover` results of the real fabrics into one JSON and a markdown table.

Run: ``python -m sim.discovery.real_table OUT.json OUT.md RESULT.json ... [--times DIR]`` (one result per
fabric, named ``fabric_NN.json``; ``--times``: a folder of ``fabric_NN.time`` files written by ``/usr/bin/time -v``,
whose CPU and wall times join the table). Residual spectra and responses are dropped from the collected JSON to
keep it small. A second table holds the evidence behind each verdict: the phase locking of the 1st and 2nd
harmonics across all captures (measurement only) and the model-free placement test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

DROPPED = ("residual_spectrum", "responses", "captures_detail")


def _params(p: dict) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in p.items())


def _candidate(c: dict) -> str:
    extra = f", {c['held_out_reduction_mm2']:.2f}" if "held_out_reduction_mm2" in c else ""
    if c.get("method", "").startswith("profile"):  # its magnitude and the jointly fitted bending length
        extra = f", {_params(c['params'])}, c {1000 * c['bending_length_m']:.1f} mm"
    return f"{c['cause']} {c['gain']:.2f}, p {c['signature_p']:.1e}{extra}" + (" *" if c["significant"] else "")


def markdown(results: dict) -> str:
    lines = ["| fabric | captures (held-out units) | base c mm (x refinement) | base rms mm | noise mm | verdict | "
             "params (se) | also significant | candidates (gain, signature p, locked error removed mm²; * significant) "
             "| profile null c mm | seconds |", "|---|" * 1 + "---|" * 10]
    for name, r in sorted(results.items()):
        b, v = r["baseline"], r["verdict"]
        ref = b.get("bending_length_refinement", {})
        se = v.get("params_se", {})
        params = _params(v.get("params", {})) + (f" (se {_params(se)})" if se else "")
        prof = b.get("profile", {})
        prof_c = f"{1000 * prof['bending_length_m']:.1f}" if prof else "-"
        lines.append(f"| {name} | {r['captures']} ({b.get('held_out_units', '?')}) | "
                     f"{1000 * b['bending_length_m']:.1f} (x {ref.get('factor', 1.0):.2f}) | {b['rms_radial_mm']:.2f} | "
                     f"{b['noise_rms_radial_mm']:.2f} | {v['cause']} | {params} | "
                     f"{', '.join(v.get('also_significant', [])) or '-'} | "
                     f"{'; '.join(_candidate(c) for c in r['candidates'])} | "
                     f"{prof_c} | {r['seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def read_time(path: Path) -> dict:
    """CPU (user + system) and wall seconds from a ``/usr/bin/time -v`` report; {} if missing or unreadable."""
    try:
        text = path.read_text()
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        key, _, value = line.strip().rpartition(": ")
        if key in ("User time (seconds)", "System time (seconds)"):
            out["cpu_s"] = out.get("cpu_s", 0.0) + float(value)
        elif key.startswith("Elapsed (wall clock) time"):
            parts = [float(x) for x in value.split(":")]
            out["wall_s"] = sum(x * 60 ** k for k, x in enumerate(reversed(parts)))
    return out


def _num(x) -> str:
    return "-" if x is None else f"{x:.0f}"


def _lock(entry: dict) -> str:
    return (f"{entry['rayleigh_rbar']:.2f} / {entry['rayleigh_p']:.0e} / {1000 * entry['mean_amplitude_m'] / entry['levels']:.2f} mm "
            f"({entry['mean_direction_deg']:.0f} deg, {entry['levels_locked']}/{entry['levels']} levels)"
            + (" **locked**" if entry["locked"] else ""))


def comparison_markdown(results: dict, previous: dict) -> str:
    """Verdict and parameters now against a previous collected run (``real_table`` JSON) of the same fabrics."""
    lines = ["| fabric | previous verdict (params) | also significant before | now | also significant now | base c mm "
             "before -> now |", "|---|---|---|---|---|---|"]
    for name, r in sorted(results.items()):
        old = previous.get(name)
        if old is None:
            continue
        ov, nv = old["verdict"], r["verdict"]
        lines.append(f"| {name} | {ov['cause']} ({_params(ov.get('params', {}))}) | "
                     f"{', '.join(ov.get('also_significant', [])) or '-'} | {nv['cause']} ({_params(nv.get('params', {}))}) | "
                     f"{', '.join(nv.get('also_significant', [])) or '-'} | "
                     f"{1000 * old['baseline']['bending_length_m']:.1f} -> {1000 * r['baseline']['bending_length_m']:.1f} |")
    return "\n".join(lines) + "\n"


def evidence_markdown(results: dict) -> str:
    """Per fabric: the 2nd and 1st harmonics' phase locking across all captures (Rbar / Rayleigh p / re-drape
    mean amplitude per level and direction), the placement test and the anisotropy signature test."""
    lines = ["| fabric | k=2 locking, warp frame: Rbar / p / mean (dir) | k=1 locking, pedestal frame | placement "
             "offset mm (se), F-test p, scatter sd mm | anisotropy signature p (specimen means) | base misfit of the "
             "mean radius held out / noise mm rms, p (* significant) | CPU s | wall s |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in sorted(results.items()):
        lk = r.get("locking", {})
        cand = {c["cause"]: c for c in r["candidates"]}
        oc, an = cand.get("off_centre"), cand.get("bending_anisotropy")
        place = "-"
        if oc and "placement_scatter_sd_mm" in oc:
            p, se = oc["params"], oc["params_se"]
            place = (f"({p['dx_mm']:+.2f} ± {se['dx_mm']:.2f}, {p['dy_mm']:+.2f} ± {se['dy_mm']:.2f}), "
                     f"p {oc['signature_p']:.0e}, {oc['placement_scatter_sd_mm']:.2f}")
        t = r.get("timing", {})
        an_p = f"{an['signature_p']:.0e}" if an else "-"
        mt = r["baseline"].get("profile", {}).get("misfit_test")  # profile.base_misfit_test (eighth session on)
        misfit = (f"{mt['held_out_rms_mm']:.2f} / {mt['noise_rms_mm']:.2f}, p {mt['p_value']:.0e}"
                  + (" *" if mt["significant"] else "")) if mt else "-"
        lines.append(f"| {name} | {_lock(lk['2']) if '2' in lk else '-'} | {_lock(lk['1']) if '1' in lk else '-'} | "
                     f"{place} | {an_p} | {misfit} | {_num(t.get('cpu_s'))} | {_num(t.get('wall_s'))} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_out")
    ap.add_argument("md_out")
    ap.add_argument("results", nargs="+")
    ap.add_argument("--times", metavar="DIR", help="folder of fabric_NN.time files (/usr/bin/time -v)")
    ap.add_argument("--previous", metavar="OLD_JSON", help="a previous collected JSON to compare the verdicts with")
    ap.add_argument("--previous-label", metavar="TEXT", help="how the table names the previous run (default: its path)")
    args = ap.parse_args(argv)
    from scanner_io.atomic import atomic_write_text

    results = {}
    for f in args.results:
        r = json.loads(Path(f).read_text())
        results[Path(f).stem] = {k: v for k, v in r.items() if k not in DROPPED}
        if args.times:
            results[Path(f).stem]["timing"] = read_time(Path(args.times) / (Path(f).stem + ".time"))
    atomic_write_text(Path(args.json_out), json.dumps(results, indent=1, default=str))
    atomic_write_text(Path(args.md_out), "# `workbench discover` on the 10 real fabrics\n\n" + markdown(results)
                      + "\n## Evidence per fabric\n\n" + evidence_markdown(results)
                      + (f"\n## Against the previous run ({args.previous_label or args.previous})\n\n"
                         + comparison_markdown(results, json.loads(Path(args.previous).read_text()))
                         if args.previous else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
