"""Collect `workbench discover` results of the real fabrics into one JSON and a markdown table.

Run: ``python -m sim.discovery.real_table OUT.json OUT.md RESULT.json ...`` (one result per fabric, named
``fabric_NN.json``). Residual spectra and responses are dropped from the collected JSON to keep it small.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json_out")
    ap.add_argument("md_out")
    ap.add_argument("results", nargs="+")
    args = ap.parse_args(argv)
    from scanner_io.atomic import atomic_write_text

    results = {}
    for f in args.results:
        r = json.loads(Path(f).read_text())
        results[Path(f).stem] = {k: v for k, v in r.items() if k not in DROPPED}
    atomic_write_text(Path(args.json_out), json.dumps(results, indent=1, default=str))
    atomic_write_text(Path(args.md_out), "# `workbench discover` on the 10 real fabrics\n\n" + markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
