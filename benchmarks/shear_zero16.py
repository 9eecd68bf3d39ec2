"""Session-14 check of ``simulate --shear-ratio 0``: what a drape does with no in-plane shear stiffness.

Drapes c = 3 cm (the audit's ``simulate --bending-length 0.03``) at shear_ratio 1, 0.1, 0.03 and 0, one seed, the
default grid and step budget, and records DC, nodes, steps, convergence and the largest in-plane cell shear angle
(``sim.validate.max_cell_shear_deg``). Since session 14 ``ClothParams.validate`` refuses 0, so the 0 row is run on
the tree before that check (the branch's base):

    git archive cd005e8 | tar -x -C /tmp/base && cd /tmp/base && \\
        PYTHONPATH=$PWD python /path/to/benchmarks/shear_zero16.py --out /path/to/benchmarks/results/shear_zero16.json
"""

from __future__ import annotations

import argparse
import json
import os
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True)
    parser.add_argument("--ratios", default="1,0.1,0.03,0")
    args = parser.parse_args()
    from sim.drape import DEFAULT_MAX_STEPS, DEFAULT_SPACING
    from sim.params import ClothParams
    from sim.validate import drapes_with_shear

    ratios = [float(v) for v in args.ratios.split(",")]
    rows = []
    for ratio in ratios:  # one drape per model: a batch shares its step count, so each ratio runs alone
        t0 = time.process_time()
        row = drapes_with_shear([ClothParams.from_bending_length(0.03, shear_ratio=ratio)], [0], DEFAULT_SPACING,
                                DEFAULT_MAX_STEPS)[0]
        rows.append({"shear_ratio": ratio, **row, "cpu_s": round(time.process_time() - t0, 1)})
        print(json.dumps(rows[-1]), flush=True)
    result = {"bending_length_m": 0.03, "spacing_m": DEFAULT_SPACING, "max_steps": DEFAULT_MAX_STEPS, "seed": 0,
              "rows": rows, "load_average": " ".join(f"{v:.2f}" for v in os.getloadavg())}
    with open(args.out, "w") as handle:
        json.dump(result, handle, indent=1)


if __name__ == "__main__":
    main()
