"""Re-evaluate committed confusion tables under the misfit-attribution rule (docs/discovery.md, "Attributing an
established base misfit"): the rule reads only the stored misfit test and candidates, so a row's new verdict is
exact without re-simulating. Prints, per table, correct before -> after and the rows that change.

    PYTHONPATH=. python benchmarks/discover_reattribute.py benchmarks/results/discover_confusion_2033.json ...
"""

from __future__ import annotations

import json
import sys

from sim.discovery.select import attribute_misfit


def reattributed(row: dict) -> dict | None:
    """The cause the rule names for a row whose verdict was `unexplained` by the base misfit, else None."""
    misfit = row.get("base_misfit") or {}
    if row["verdict"] != "unexplained" or not misfit.get("significant"):
        return None
    params = {c["cause"]: c["params"] for c in row["candidates"]}
    return attribute_misfit(misfit, [{**c, "params": params[c["cause"]]} for c in row.get("candidates_detail", [])])


def main(paths: list[str]) -> None:
    for path in paths:
        rows = [r for r in json.load(open(path))["rows"] if r.get("evaluated", True)]
        before = sum(r["verdict"] == r["truth"]["cause"] for r in rows)
        changes = [(r, a) for r in rows if (a := reattributed(r)) is not None]
        after = before + sum(a["cause"] == r["truth"]["cause"] for r, a in changes)
        print(f"{path}: {before}/{len(rows)} -> {after}/{len(rows)}")
        for r, a in changes:
            print(f"  case {r['case']}: truth {r['truth']['cause']} {r['truth']['params']} -> {a['cause']} {a['params']}")


if __name__ == "__main__":
    main(sys.argv[1:])
