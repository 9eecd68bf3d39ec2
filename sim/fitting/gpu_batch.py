"""Simulate (part of) a database plan and store the equilibrium meshes in an npz. numpy + warp + sim core only.

This is the half of ``workbench db build`` that needs the simulator and nothing else, so that it runs on a
bare GPU box (numpy and warp only, no trimesh/scipy/dask)::

    python -m sim.fitting.gpu_batch PLAN.json OUT.npz --device cuda [--start I --stop J] [--batch-size N]

Output npz: ``ids``, ``seeds`` (B,) int64; ``vertices`` (B, V, 3) float32 m (pedestal frame; every drape of a
plan has the same grid, hence the same V); ``faces`` (F, 3) int32; ``converged``, ``failed`` (B,) bool;
``steps`` (B,) int64; ``spacing_m``, ``seconds`` scalars. ``workbench db ingest`` (or
:func:`sim.fitting.build.ingest_npz`) measures the meshes and writes the SQLite database.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def simulate_tasks(tasks: list[dict], spacing: float, device: str = "cpu", max_steps: int | None = None,
                   batch_size: int | None = None, progress: bool = False, threads: int | None = None) -> dict:
    """Run plan tasks to equilibrium (many cloths per Warp launch; on the CPU over ``threads`` threads,
    :func:`sim.batch.cpu_threads`) and return the npz arrays."""
    from sim.drape import DEFAULT_MAX_STEPS, simulate_drapes
    from sim.params import ClothParams, model_settings

    params = [ClothParams(**t["params"]) for t in tasks]
    t0 = time.perf_counter()
    batch = simulate_drapes(params, [int(t["seed"]) for t in tasks], spacing=spacing, device=device,
                            max_steps=max_steps or DEFAULT_MAX_STEPS, measure_meshes=False, progress=progress,
                            raise_on_failure=False, batch_size=batch_size, threads=threads)
    seconds = time.perf_counter() - t0
    vertices = np.stack([d.vertices for d in batch.drapes]).astype(np.float32)
    return {"ids": np.array([int(t["id"]) for t in tasks], dtype=np.int64),
            "seeds": np.array([int(t["seed"]) for t in tasks], dtype=np.int64),
            "vertices": vertices, "faces": np.asarray(batch.drapes[0].faces, dtype=np.int32),
            "converged": np.array([d.converged for d in batch.drapes]),
            "failed": np.array([d.failure is not None for d in batch.drapes]),
            "steps": np.array([d.steps for d in batch.drapes], dtype=np.int64),
            "spacing_m": np.float64(spacing), "seconds": np.float64(seconds),
            # the simulator's model choices, which the ingest checks against the database's (a plain string)
            "model": np.array(json.dumps(model_settings(params[0]) if params else model_settings()))}


def save_batch(arrays: dict, out: str | Path) -> None:
    out = Path(out)
    tmp = out.with_name(f".{out.name}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.fitting.gpu_batch", description=__doc__.split("\n\n")[0])
    ap.add_argument("plan", help="plan JSON (workbench db plan)")
    ap.add_argument("out", help="output npz")
    ap.add_argument("--device", default="cpu", help="Warp device: cpu or cuda (default cpu)")
    ap.add_argument("--start", type=int, default=0, help="first task index")
    ap.add_argument("--stop", type=int, default=None, help="one past the last task index")
    ap.add_argument("--batch-size", type=int, default=None, help="cloths per Warp launch (default: all)")
    args = ap.parse_args(argv)
    try:
        plan = json.loads(Path(args.plan).read_text())
        tasks = plan["tasks"][args.start:args.stop]
    except (OSError, ValueError, KeyError) as exc:
        sys.stderr.write(f"error: cannot read plan {args.plan}: {exc}\n")
        return 2
    if not tasks:
        sys.stderr.write("error: no tasks in that range of the plan\n")
        return 2
    sys.stderr.write(f"gpu_batch: {len(tasks)} drapes at spacing {plan['spacing_m']} m on {args.device}\n")
    arrays = simulate_tasks(tasks, float(plan["spacing_m"]), args.device, plan.get("max_steps"), args.batch_size,
                            progress=True)
    save_batch(arrays, args.out)
    sys.stderr.write(f"gpu_batch: {int(arrays['converged'].sum())}/{len(tasks)} converged in "
                     f"{float(arrays['seconds']):.1f} s -> {args.out}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
