"""Does a lightly damped drop change the c = 2 cm refinement shift (issue #3)? (session 10)

A drape's damping does not move its equilibria but it changes which fold pattern the drop selects (fabric 3: 14.5
nodes at the default 12 1/s, 13.0-13.2 at 1-3 1/s; benchmarks/fabric03_nodes.py). The c = 2 cm refinement shift is
node-count selection (docs/simulator.md, "Node-count selection under refinement (session 9)"), so this runs one cell
of ``sim.validate.refinement`` (same budget rule) at another damping:

    PYTHONPATH=. python benchmarks/sim_damping12.py refine OUT.jsonl DAMPING C H [NSEEDS [FIRST]]
"""

from __future__ import annotations

import sys

from study_log import append_row, timed_refinement


def refine(out: str, damping: float, c: float, h: float, nseeds: int = 12, first: int = 0) -> None:
    row = timed_refinement(c, h, range(first, first + nseeds), {"damping": damping})
    append_row(out, {"part": "refine", "damping": damping, "c_m": c, "h_m": h, **row})


if __name__ == "__main__":
    part, out, *rest = sys.argv[1:]
    if part != "refine":
        sys.exit(__doc__)
    damping, c, h = (float(x) for x in rest[:3])
    refine(out, damping, c, h, *(int(x) for x in rest[3:5]))
