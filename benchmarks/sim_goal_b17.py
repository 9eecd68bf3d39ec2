"""Goal B (issue #3: one drape to equilibrium in < 2 s on this CPU, every seed) with a single drape's nodes banded
over two threads, side by side with one thread on the same drapes (workbench.bench.sim._every_seed: c = 1.2 / 2 / 3 cm
x 12 seeds at the default 6 mm, both ways per drape, their order alternating).

    PYTHONPATH=. python benchmarks/sim_goal_b17.py benchmarks/results/sim_goal_b17.json
"""

import json
import os
import subprocess
import sys
import time

from sim.builder import DEFAULT_SPACING
from sim.solver import load_kernels
from workbench.bench.sim import _every_seed
from workbench.commands.bench import machine_info


def main(out: str) -> None:
    load_kernels("cpu")
    start = {"load_average": os.getloadavg(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    result = _every_seed("cpu", [0.012, 0.02, 0.03], range(12), DEFAULT_SPACING)
    result.update(machine=machine_info(), start=start,
                  load_average_at_end=os.getloadavg(),
                  commit=subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip())
    with open(out, "w") as f:
        json.dump(result, f, indent=1)
    nt = result["node_threads"]
    print(f"one thread: max {result['seconds_max']:.2f} s wall, {result['drapes_over_2_s']} over 2 s; "
          f"{nt['threads']} node threads: max {nt['seconds_max']:.2f} s, {nt['drapes_over_2_s']} over 2 s, "
          f"median speed-up {nt['median_wall_speedup']:.2f}x, banded {nt['banded_fraction_median']:.2f}, "
          f"identical {nt['identical']}")


if __name__ == "__main__":
    main(sys.argv[1])
