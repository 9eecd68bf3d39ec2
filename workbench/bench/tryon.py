"""``workbench bench tryon [--device cuda] [--quick] --json OUT``: time to settle a skirt on the mannequin.

For each case (the full-circle skirt with a soft and a stiff fabric, c = 8 mm and 35 mm, the A-line
skirt and the shift dress with c = 8 mm and 20 mm; default 2 cm mesh, knee length, default body, each garment's
own settle, ``sim.tryon.tryon.GARMENT_SETTLE``) it reports the steps and the wall and
process-CPU seconds to equilibrium (compile excluded, reported apart) and the fit metrics: penetration,
strain, hem circumference and nodes. The load average is recorded, since this CPU is shared.

Only numpy and warp are needed (the GPU machine may have nothing else; the node count then is None):
``python -m workbench.bench.tryon --device cuda --json OUT``.
"""

from __future__ import annotations

import os
import sys
import time

CASES = (("skirt", 0.008), ("skirt", 0.035), ("a-line", 0.020), ("dress", 0.020), ("a-line", 0.008), ("dress", 0.008))


def _log(msg):
    sys.stderr.write(f"bench tryon: {msg}\n")
    sys.stderr.flush()


def run(args) -> dict:
    from sim.params import ClothParams
    from sim.solver import quiet_warp
    from sim.tryon.tryon import DEFAULT_SPACING, run_tryon

    quiet_warp()
    import warp as wp

    device = getattr(args, "device", "cpu")
    quick = bool(getattr(args, "quick", False))
    spacing = 0.04 if quick else DEFAULT_SPACING
    max_steps = 3000 if quick else 12000
    dev = wp.get_device(device)
    result = {"device": device, "device_name": dev.name, "warp": wp.config.version, "spacing_m": spacing,
              "max_steps": max_steps, "load_average_at_start": os.getloadavg(), "cases": []}
    for garment, c in CASES:
        _log(f"{garment}, c = {c * 1e3:g} mm, spacing {spacing * 1e3:g} mm on {device}")
        t0 = time.perf_counter()
        r = run_tryon(ClothParams.from_bending_length(c), garment=garment, spacing=spacing, device=device,
                      max_steps=max_steps, seed=getattr(args, "seed", 0))
        s = r.summary()
        s["total_wall_seconds"] = time.perf_counter() - t0
        s["seconds_per_step"] = s["settle_seconds"] / max(s["steps"], 1)
        s["cpu_seconds_per_step"] = s["settle_cpu_seconds"] / max(s["steps"], 1)
        s["load_average_after"] = os.getloadavg()
        result["cases"].append(s)
        m = s["metrics"]
        _log(f"  {s['steps']} steps, converged {s['converged']}, {s['settle_seconds']:.1f} s wall, "
             f"{s['settle_cpu_seconds']:.1f} s CPU; hem {m['hem_circumference_mm']:.0f} mm, nodes {m['hem_nodes']}, "
             f"strain max {m['strain_principal_max_percent']:.2f} % (principal; edges {m['strain_max_percent']:.2f} %), "
             f"penetration {m['penetration_max_mm']:.2f} mm")
    soft, stiff = result["cases"][0]["metrics"], result["cases"][1]["metrics"]
    result["two_fabrics"] = {"bending_length_mm": [8.0, 35.0],
                             "hem_circumference_mm": [soft["hem_circumference_mm"], stiff["hem_circumference_mm"]],
                             "hem_nodes": [soft["hem_nodes"], stiff["hem_nodes"]]}
    result["two_fabrics_by_garment"] = two_fabrics_by_garment(result["cases"])
    result["load_average_at_end"] = os.getloadavg()
    return result


def two_fabrics_by_garment(cases: list) -> dict:
    """Per garment, its fabrics from soft to stiff: bending lengths, hems, nodes, and the stiff hem over the soft."""
    out = {}
    for name in dict.fromkeys(c["garment"] for c in cases):
        mine = sorted((c for c in cases if c["garment"] == name), key=lambda c: c["bending_length_mm"])
        hems = [c["metrics"]["hem_circumference_mm"] for c in mine]
        out[name] = {"bending_length_mm": [c["bending_length_mm"] for c in mine], "hem_circumference_mm": hems,
                     "hem_nodes": [c["metrics"]["hem_nodes"] for c in mine],
                     "stiff_over_soft_hem": hems[-1] / hems[0] if len(mine) > 1 else None}
    return out


def main(argv=None) -> int:
    """Standalone entry for a machine with only numpy and warp: ``python -m workbench.bench.tryon --device cuda
    --json OUT``."""
    import argparse

    from workbench.commands.bench import write_suite_json

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="-")
    args = ap.parse_args(argv)
    write_suite_json("tryon", run(args), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
