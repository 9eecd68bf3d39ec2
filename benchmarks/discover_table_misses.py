"""Why each miss of a confusion table missed: the true cause's candidate against each rule of select.py, read off the
stored row (no simulation). One line per incorrect row.

    PYTHONPATH=. python benchmarks/discover_table_misses.py benchmarks/results/discover_table_2038.json
"""

from __future__ import annotations

import json
import sys

from sim.discovery.confusion import magnitude
from sim.discovery.select import ALPHA, ISO_MODE_FLOOR, MIN_GAIN


def reasons(row: dict) -> str:
    """The rules that the true cause's candidate failed (or, for `none`, what was named and on what evidence)."""
    cause = row["truth"]["cause"]
    detail = {c["cause"]: c for c in row.get("candidates_detail", [])}
    if cause == "none":
        named = detail.get(row["verdict"], {})
        return (f"named {row['verdict']} (gain_pen {named.get('gain_penalised', float('nan')):.3f}, signature p "
                f"{named.get('signature_p', float('nan')):.4f}"
                + (f", mode ratio {named['isotropic_mode_ratio']:.2f}" if named.get("isotropic_mode_ratio") else "")
                + (", from the base misfit" if row.get("base_misfit", {}).get("significant") else "") + ")")
    c = detail[cause]
    profile = c.get("method", "").startswith("profile")
    alpha = ALPHA / 2  # both families split their alpha over two causes
    out = [f"gain_pen {c['gain_penalised']:.3f}" + (" < min_gain" if c["gain_penalised"] < MIN_GAIN else ""),
           f"p {c['signature_p']:.4f}" + (" >= alpha/2" if c["signature_p"] >= alpha else "")]
    if c.get("isotropic_mode_ratio") is not None:
        out.append(f"mode ratio {c['isotropic_mode_ratio']:.2f}"
                   + (" < floor" if c["isotropic_mode_ratio"] < ISO_MODE_FLOOR else ""))
    if profile and not c.get("nameable", True):
        out.append("not nameable (grid edge / extrapolated)")
    misfit = row.get("base_misfit", {})
    if misfit.get("significant"):
        out.append(f"base misfit significant (p {misfit['p_value']:.1g}, offset gain_pen {misfit['gain_penalised']:.3f})")
    if row.get("repeatable_significant"):
        out.append("repeatable residual significant")
    if profile and c["significant"] and row["verdict"] != cause:
        locked = [x for x, d in detail.items() if not d.get("method", "").startswith("profile") and d["significant"]]
        out.append(f"significant, but a locked cause ({', '.join(locked)}) or another profile cause came first")
    return "; ".join(out)


def main(paths: list[str]) -> None:
    for path in paths:
        rows = [r for r in json.load(open(path))["rows"] if r.get("evaluated", True)]
        print(f"{path}: {sum(r['correct'] for r in rows)}/{len(rows)} correct")
        for r in rows:
            if not r["correct"]:
                print(f"  case {r['case']}: {r['truth']['cause']} {magnitude(r['truth']):.2f} at c "
                      f"{1000 * r['truth']['bending_length_m']:.1f} mm -> {r['verdict']}: {reasons(r)}")


if __name__ == "__main__":
    main(sys.argv[1:])
