"""``workbench bench sim [--device cuda] [--quick] --json OUT``: speed of the Warp drape simulator.

One call measures everything issue 3 asks for, on the chosen device:
- ``compile``: cold compile of the kernel module (fresh kernel cache, in a subprocess) and warm load;
- ``single``: one drape (c = 2 cm) to equilibrium at the default resolution, a few seeds: steps, seconds;
- ``every_seed``: one drape per solve for 12 seeds at c = 1.2 / 2 / 3 cm: the slowest seed's CPU time;
- ``throughput``: a fixed number of steps for batches of 1 .. 2000 drapes (CUDA) or 1 .. 16 (CPU):
  vertex-steps per second (active particles x steps / wall seconds, compile excluded);
- ``equilibrium_batch``: a batch of drapes with bending lengths 0.8 - 4 cm to equilibrium: time per drape;
- ``bandwidth``: bytes moved per particle-step and the memory-bandwidth floor where the card is known;
- ``consistency`` (CUDA only): the same drape on CPU and CUDA, compared by node positions and a
  numpy-only drape coefficient.
- ``newton``: Newton's cloth solver on the same problem when the ``newton`` package is installed
  (``python -m workbench.bench.sim --no-newton`` skips it).

Only numpy and warp are needed (the GPU machine may have nothing else), so the DC here is a numpy polar
envelope of the mesh, not scanner_io.measure.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

# bytes a step must move per sample node at least: x and v read (2 x 12) and written (2 x 12), flags (4)
BYTES_PER_NODE_STEP = 52
KNOWN_BANDWIDTH = {"H100 80GB HBM3": 3.35e12, "H100 PCIe": 2.0e12, "H100 NVL": 3.9e12, "H200": 4.8e12,
                   "A100-SXM4-80GB": 2.04e12, "A100-SXM4-40GB": 1.56e12}


def _log(msg):
    sys.stderr.write(f"bench sim: {msg}\n")
    sys.stderr.flush()


def quick_dc(vertices: np.ndarray, faces: np.ndarray, sample_radius=0.15, pedestal_radius=0.09,
             pixel=5e-4) -> float:
    """DC (%) from the mesh's projected shadow rasterised at ``pixel`` (numpy only): each triangle's
    bounding box of pixel centres is tested against the triangle, all triangles at once."""
    tri = vertices[faces][:, :, :2]
    lo = np.floor(tri.min(axis=1) / pixel).astype(np.int64)
    k = int(np.ceil((tri.max(axis=1) - tri.min(axis=1)).max() / pixel)) + 2
    off = np.stack(np.meshgrid(np.arange(k), np.arange(k), indexing="ij"), -1).reshape(-1, 2)
    pix = lo[:, None, :] + off[None, :, :]  # (F, k*k, 2) pixel indices
    c = (pix + 0.5) * pixel
    a, b, d = tri[:, None, 0], tri[:, None, 1], tri[:, None, 2]

    def cross(o, p, q):
        return (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (q[..., 0] - o[..., 0])

    w0, w1, w2 = cross(b, d, c), cross(d, a, c), cross(a, b, c)
    inside = ((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0))
    hit = pix[inside]
    n = int(np.ceil(2 * sample_radius / pixel)) + 8
    keys = np.unique((hit[:, 0] + n) * (4 * n) + (hit[:, 1] + n))
    area = len(keys) * pixel * pixel
    ap, a_s = math.pi * pedestal_radius ** 2, math.pi * sample_radius ** 2
    return 100 * (area - ap) / (a_s - ap)


def _cold_compile_seconds(device: str) -> float | None:
    """Compile sim.kernels with an empty kernel cache in a fresh interpreter."""
    code = ("import sys, time, warp as wp; wp.config.kernel_cache_dir = sys.argv[1]; wp.config.log_level = getattr(wp, 'LOG_WARNING', 30); "
            "wp.init(); import sim.kernels as K; t = time.perf_counter(); wp.load_module(K, device=sys.argv[2]); "
            "print(time.perf_counter() - t)")
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with tempfile.TemporaryDirectory() as tmp:
        try:
            # keep the caller's PYTHONPATH: on a bare GPU box warp itself is installed through it
            path = os.pathsep.join(p for p in (repo, os.environ.get("PYTHONPATH", "")) if p)
            out = subprocess.run([sys.executable, "-c", code, tmp, device], capture_output=True, text=True,
                                 timeout=900, cwd=repo, env={**os.environ, "PYTHONPATH": path})
            if out.returncode != 0 or not out.stdout.strip():
                raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "no output")
            return float(out.stdout.strip().splitlines()[-1])
        except Exception as exc:  # report, don't fail the whole benchmark
            _log(f"cold compile measurement failed: {exc}")
            return None


def _params(c=0.02):
    from sim.params import ClothParams

    return ClothParams.from_bending_length(c)


def _single(device, seeds, spacing):
    from sim.builder import build_drape_model
    from sim.mesh import grid_mesh
    from sim.solver import solve

    rows = []
    for seed in seeds:
        p = _params()
        model, init = build_drape_model([p], [seed], spacing=spacing, device=device)
        res = solve(model, init, check_every=200)
        v, f = grid_mesh(model.grid, res.positions[0], 0.15)
        rows.append({"seed": seed, "steps": int(res.steps[0]), "converged": bool(res.converged[0]),
                     "seconds": res.seconds, "cpu_seconds": res.cpu_seconds, "particles": model.grid.n_active,
                     "vertex_steps_per_s": model.grid.n_active * int(res.steps[0]) / res.seconds,
                     "dc_percent_approx": quick_dc(v, f)})
        _log(f"single drape seed {seed}: {rows[-1]['steps']} steps, {res.seconds:.2f} s")
    return {"bending_length_m": 0.02, "runs": rows, "seconds_mean": float(np.mean([r["seconds"] for r in rows])),
            "cpu_seconds_mean": float(np.mean([r["cpu_seconds"] for r in rows])),
            "steps_mean": float(np.mean([r["steps"] for r in rows]))}


def _every_seed(device, lengths, seeds, spacing):
    """One drape per solve to equilibrium for every (bending length, seed): the slowest seed, not the mean,
    decides whether "one drape in under 2 s" holds (issue #3, goal B). On a CPU with two cores or more each drape
    also runs with its nodes banded over two threads (solve's node_threads, what `workbench simulate` does for one
    drape), side by side with the one-thread solve (their order alternating), and must give the same bits."""
    from sim.batch import MAX_NODE_THREADS, cpu_threads
    from sim.builder import build_drape_model
    from sim.solver import solve

    bands = 1 if wp_is_cuda(device) else min(cpu_threads(), MAX_NODE_THREADS)
    rows = []
    for c in lengths:
        for seed in seeds:
            row = {"bending_length_m": c, "seed": seed}
            ways = [1, bands] if bands > 1 else [1]
            for node_threads in (ways if seed % 2 == 0 else ways[::-1]):
                model, init = build_drape_model([_params(c)], [seed], spacing=spacing, device=device)
                res = solve(model, init, check_every=200, node_threads=node_threads)
                if node_threads == 1:
                    one = res
                    row.update(steps=int(res.steps[0]), converged=bool(res.converged[0]), seconds=res.seconds,
                               cpu_seconds=res.cpu_seconds)
                else:
                    banded = res
                    row.update(banded_seconds=res.seconds, banded_cpu_seconds=res.cpu_seconds,
                               banded_fraction=res.banded_fraction)
            if bands > 1:
                row["banded_identical"] = bool(np.array_equal(one.positions, banded.positions)
                                               and np.array_equal(one.steps, banded.steps))
            rows.append(row)
        done = [r for r in rows if r["bending_length_m"] == c]
        _log(f"every seed, c = {c * 100:g} cm: max {max(r['cpu_seconds'] for r in done):.2f} CPU-s, "
             f"max {max(r['steps'] for r in done)} steps"
             + (f", banded max {max(r['banded_seconds'] for r in done):.2f} s wall" if bands > 1 else ""))
    cpu = np.array([r["cpu_seconds"] for r in rows])
    out = {"bending_lengths_m": list(lengths), "seeds": list(seeds), "runs": rows,
           "converged": int(sum(r["converged"] for r in rows)), "drapes": len(rows),
           "cpu_seconds_mean": float(cpu.mean()), "cpu_seconds_max": float(cpu.max()),
           "seconds_max": float(max(r["seconds"] for r in rows)),
           "steps_mean": float(np.mean([r["steps"] for r in rows])), "steps_max": int(max(r["steps"] for r in rows)),
           "cpu_seconds_per_step": float(cpu.sum() / sum(r["steps"] for r in rows)),
           "drapes_over_2_cpu_s": int((cpu > 2.0).sum()),
           "drapes_over_2_s": int(sum(r["seconds"] > 2.0 for r in rows))}
    if bands > 1:
        wall = np.array([r["seconds"] for r in rows])
        banded = np.array([r["banded_seconds"] for r in rows])
        out["node_threads"] = {"threads": bands, "seconds_max": float(banded.max()),
                               "drapes_over_2_s": int((banded > 2.0).sum()),
                               "median_wall_speedup": float(np.median(wall / banded)),
                               "banded_fraction_median": float(np.median([r["banded_fraction"] for r in rows])),
                               "identical": all(r["banded_identical"] for r in rows)}
    return out


def _throughput(device, batches, steps, spacing):
    from sim.builder import build_drape_model
    from sim.solver import solve

    rows = []
    for B in batches:
        lengths = np.geomspace(0.008, 0.04, B)
        model, init = build_drape_model([_params(c) for c in lengths], list(range(B)), spacing=spacing, device=device)
        solve(model, init, max_steps=400, speed_tol=0.0, check_every=200)  # warm-up (graph capture, allocation)
        res = solve(model, init, max_steps=steps, speed_tol=0.0, check_every=200)
        vs = model.n_particles * steps / res.seconds
        rows.append({"batch": B, "steps": steps, "seconds": res.seconds, "vertex_steps_per_s": vs,
                     "cpu_seconds": res.cpu_seconds, "vertex_steps_per_cpu_s": model.n_particles * steps / res.cpu_seconds,
                     "particles_per_drape": model.grid.n_active, "grid_nodes_per_drape": model.grid.ncell})
        _log(f"throughput batch {B}: {vs:.3g} vertex-steps/s")
    return rows


def _equilibrium_batch(device, B, spacing):
    from sim.builder import build_drape_model
    from sim.solver import solve

    lengths = np.geomspace(0.008, 0.04, B)
    model, init = build_drape_model([_params(c) for c in lengths], list(range(B)), spacing=spacing, device=device)
    res = solve(model, init, progress=True, check_every=200)
    out = {"batch": B, "seconds": res.seconds, "seconds_per_drape": res.seconds / B,
           "cpu_seconds_per_drape": res.cpu_seconds / B,
           "converged": int(res.converged.sum()), "steps_max": int(res.steps.max()),
           "steps_mean": float(res.steps.mean()), "bending_lengths_m": [float(lengths[0]), float(lengths[-1])]}
    _log(f"equilibrium batch {B}: {res.seconds:.2f} s, {res.seconds / B:.4f} s per drape")
    return out


def _threaded_batch(B, spacing):
    """The CPU equilibrium batch on one thread and spread over every core (sim.batch), side by side; each cloth's
    result must be the same bit for bit."""
    from sim.batch import cpu_threads, solve_drapes

    lengths = np.geomspace(0.008, 0.04, B)
    params, seeds = [_params(c) for c in lengths], list(range(B))
    runs = {}
    for threads in sorted({1, cpu_threads()}):
        t0, c0 = time.perf_counter(), time.process_time()
        _, res = solve_drapes(params, seeds, spacing, threads=threads, check_every=200)
        runs[threads] = (time.perf_counter() - t0, time.process_time() - c0, res)
    one = runs[1][2]
    out = {"batch": B, "runs": [{"threads": t, "wall_seconds": w, "cpu_seconds": c} for t, (w, c, _) in runs.items()],
           "identical": all(np.array_equal(one.positions, r.positions) and np.array_equal(one.steps, r.steps)
                            for _, _, r in runs.values())}
    most = max(runs)
    out["wall_speedup"] = runs[1][0] / runs[most][0]
    _log(f"threaded batch {B}: {runs[1][0]:.2f} s on 1 thread, {runs[most][0]:.2f} s on {most} "
         f"({out['wall_speedup']:.2f}x), identical {out['identical']}")
    return out


def _consistency(spacing):
    from sim.builder import build_drape_model
    from sim.mesh import grid_mesh
    from sim.solver import solve

    out = {}
    pos = {}
    for dev in ("cpu", "cuda"):
        model, init = build_drape_model([_params()], [0], spacing=spacing, device=dev)
        res = solve(model, init, check_every=200)
        v, f = grid_mesh(model.grid, res.positions[0], 0.15)
        pos[dev] = res.positions[0][model.grid.active]
        out[dev] = {"steps": int(res.steps[0]), "converged": bool(res.converged[0]), "dc_percent_approx": quick_dc(v, f)}
    d = np.linalg.norm(pos["cpu"] - pos["cuda"], axis=1)
    out["max_node_distance_m"] = float(d.max())
    out["rms_node_distance_m"] = float(np.sqrt((d ** 2).mean()))
    out["dc_difference_points"] = out["cuda"]["dc_percent_approx"] - out["cpu"]["dc_percent_approx"]
    return out


def _newton(device, quick, spacing, ours: dict):
    """Newton's SolverVBD on the same drape (sim/newton_compare.py), same stopping rule."""
    try:
        import newton  # noqa: F401
    except Exception as exc:
        return {"available": False, "reason": f"newton not importable: {type(exc).__name__}: {exc}"}
    from sim.newton_compare import newton_drape

    max_steps = 100 if quick else (20000 if wp_is_cuda(device) else 600)
    from sim.solver import DEFAULT_SPEED_TOL

    # the same stopping rule and tolerance as ours (equal-tolerance comparison)
    r = newton_drape(_params(), 0, spacing=spacing, device=device, max_steps=max_steps, speed_tol=DEFAULT_SPEED_TOL)
    v, f = r.pop("vertices"), r.pop("faces")
    r["dc_percent_approx"] = quick_dc(v, f)
    r["seconds_per_step"] = r["seconds"] / max(r["steps"], 1)
    r["ours_seconds"] = ours["seconds_mean"]
    r["ours_seconds_per_step"] = ours["seconds_mean"] / ours["steps_mean"]
    r["ours_dc_percent_approx"] = float(np.mean([x["dc_percent_approx"] for x in ours["runs"]]))
    # if Newton did not converge within max_steps, its time is a lower bound
    r["time_ratio_newton_over_ours"] = r["seconds"] / ours["seconds_mean"]
    r["time_ratio_is_lower_bound"] = not r["converged"]
    _log(f"newton: {r['steps']} steps, {r['seconds']:.1f} s, converged {r['converged']}")
    return r


def wp_is_cuda(device: str) -> bool:
    return device.startswith("cuda")


def run(args) -> dict:
    import warp as wp

    from sim.builder import DEFAULT_SPACING
    from sim.solver import load_kernels, quiet_warp

    device = getattr(args, "device", "cpu") or "cpu"
    quick = bool(getattr(args, "quick", False))
    quiet_warp()
    wp.init()
    if device.startswith("cuda") and not wp.is_cuda_available():
        from scanner_io.errors import InputError

        raise InputError("bench sim --device cuda: no CUDA device is available here")
    dev = wp.get_device(device)
    spacing = DEFAULT_SPACING
    from sim.solver import DEFAULT_KERNEL

    result = {"device": device, "device_name": dev.name, "warp": wp.__version__, "spacing_m": spacing,
              "kernel": DEFAULT_KERNEL,
              "load_average_at_start": os.getloadavg()}
    if dev.is_cuda:
        result["gpu"] = {"name": dev.name, "arch": getattr(dev, "arch", None),
                         "memory_bytes": getattr(dev, "total_memory", None)}
    _log("compile")
    result["compile"] = {"cold_seconds": None if quick else _cold_compile_seconds(device),
                         "warm_load_seconds": load_kernels(device)}
    result["single"] = _single(device, [0] if quick else [0, 1, 2], spacing)
    result["every_seed"] = _every_seed(device, [0.012, 0.02, 0.03], range(2) if quick else range(12), spacing)
    if dev.is_cuda:
        batches = [1, 10, 100] if quick else [1, 10, 100, 1000, 2000]
        steps = 400 if quick else 2000
    else:
        batches = [1, 4] if quick else [1, 4, 16]
        steps = 400 if quick else 2000
    result["throughput"] = _throughput(device, batches, steps, spacing)
    result["equilibrium_batch"] = _equilibrium_batch(device, (100 if quick else 1000) if dev.is_cuda else (2 if quick else 8),
                                                     spacing)
    if not dev.is_cuda:
        result["threaded_batch"] = _threaded_batch(4 if quick else 8, spacing)
    best = max(r["vertex_steps_per_s"] for r in result["throughput"])
    last = result["throughput"][-1]
    inactive_per_particle = (last["grid_nodes_per_drape"] - last["particles_per_drape"]) / last["particles_per_drape"]
    # a sample node moves 52 B per step (x, v read and written, flags); a grid node outside the sample only
    # reads its flags (4 B); neighbour positions are assumed to hit in cache
    bytes_per_particle = BYTES_PER_NODE_STEP + 4 * inactive_per_particle
    bw = {"bytes_per_particle_step": bytes_per_particle, "best_vertex_steps_per_s": best,
          "effective_bytes_per_s": best * bytes_per_particle}
    for name, value in KNOWN_BANDWIDTH.items():
        if name.lower() in dev.name.lower():
            bw["card_bandwidth_bytes_per_s"] = value
            bw["floor_vertex_steps_per_s"] = value / bytes_per_particle
            bw["fraction_of_floor"] = best / bw["floor_vertex_steps_per_s"]
    result["bandwidth"] = bw
    if dev.is_cuda:
        _log("CPU vs CUDA consistency")
        result["consistency"] = _consistency(spacing)
    if quick:  # Newton's first CPU compile alone takes minutes
        result["newton"] = {"available": None, "reason": "skipped with --quick"}
    elif getattr(args, "no_newton", False):
        result["newton"] = {"available": None, "reason": "skipped with --no-newton"}
    else:
        _log("newton comparison")
        result["newton"] = _newton(device, quick, spacing, result["single"])
    result["load_average_at_end"] = os.getloadavg()
    return result


def main(argv=None) -> int:
    """Standalone entry for a machine with only numpy and warp (the CLI imports every command module):
    ``python -m workbench.bench.sim --device cuda --json OUT``."""
    import argparse

    from workbench.commands.bench import write_suite_json

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kernel", choices=["reference", "fast"], default=None,
                    help="step kernel for every solve (default: sim.solver.DEFAULT_KERNEL)")
    ap.add_argument("--no-newton", action="store_true", help="skip the Newton comparison (minutes on a CPU)")
    ap.add_argument("--json", default="-")
    args = ap.parse_args(argv)
    if args.kernel:
        import sim.solver

        sim.solver.DEFAULT_KERNEL = args.kernel
    write_suite_json("sim", run(args), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
