"""Fit the real fabrics with `workbench fit --device DEVICE` and record the wall time of each fit.

    python benchmarks/gpu/fit_timing.py --device cuda --data DIR --json OUT

Each fit runs in this process, in turn (Warp and the CUDA context are initialised once, by a first warm-up
fit that is timed and reported apart), so the per-fabric time is the fit itself.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from sim.fitting.report import fit_fabric


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[3] / "shared" / "data" / "cusick_bdp"))
    ap.add_argument("--fabrics", type=int, nargs="*", default=list(range(1, 11)))
    ap.add_argument("--json", required=True)
    ap.add_argument("--fit-args", default="", help="extra 'workbench fit' options, one string (e.g. --no-warm-start)")
    args = ap.parse_args(argv)
    import warp as wp

    result = {"device": args.device, "warp": wp.config.version, "python": platform.python_version(),
              "card": wp.get_device(args.device).name if args.device != "cpu" else platform.processor(),
              "fits": {}}
    t0 = time.perf_counter()
    extra = ["--device", args.device, *args.fit_args.split()]
    result["fit_args"] = extra
    fit_fabric(Path(args.data) / f"fabric_{args.fabrics[0]:02d}.npz", 0, extra)
    result["warm_up_first_fit_s"] = time.perf_counter() - t0
    for n in args.fabrics:
        name = f"fabric_{n:02d}"
        t0 = time.perf_counter()
        t_cpu = time.process_time()
        fit = fit_fabric(Path(args.data) / f"{name}.npz", 0, extra)
        fit = json.loads(json.dumps(fit, default=float))
        result["fits"][name] = {"wall_s": time.perf_counter() - t0, "process_cpu_s": time.process_time() - t_cpu,
                                "simulations": fit.get("simulations"), "fit": fit}
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
