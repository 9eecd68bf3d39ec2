"""The tenth round's motion study (docs/tryon.md, "Settling, tenth round"): what keeps a garment moving after
the fall. Restarts one garment of the benchmark's case (0.5 m, default body, seed 0, 2 cm) from a saved state
(``benchmarks/tryon_solve9.py --save``), runs ``--steps`` steps with the given settle options, records the
positions every ``--every`` steps and prints one JSON line that says where the motion is and what it is:

* the window speed of the convergence test (largest displacement over 100 steps / 0.1 s) per window, the
  vertex that sets it, and how many vertices move faster than 1 mm/s (one vertex or the whole garment?);
* for the fastest vertices: pattern distance to the waist (``tether``), clearance to the body, hem or not,
  the largest tension / smallest compression stretch of their triangles against the bounds (is the limiter
  active there?), and their motion's net drift against its oscillation (creep or cycle) and dominant
  period (FFT of the recorded track);
* the same for the garment as a whole: the kinetic-energy proxy (sum of squared window displacements);
* with ``--every 1``, the step-to-step motion: the speed of each step's displacement (mean, max), the mean
  of the vertices' saved speeds, and the share of the velocity's power at periods below 4 steps (a
  step-to-step flip reads ~0.8, a smooth motion ~0, white noise 0.5).

``--quasi-static`` (a diagnostic) stops the cloth after every step (kinetic damping that zeroes the velocities
at every step, by replacing ``kernels.kinetic_peak``): what moves then is moved by the step's position map
alone, not by inertia.

    PYTHONPATH=. python benchmarks/tryon_motion10.py GARMENT BENDING_LENGTH_M 'SETTLE_OPTIONS_JSON'
        --restart STATE.npz [--steps 2000] [--every 10] [--frames OUT.npz] [--quasi-static] [--label TEXT]

Results: benchmarks/results/tryon_round10_motion.jsonl.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import warp as wp

from sim.params import ClothParams
from sim.tryon.body import make_body
from sim.tryon.garment import make_garment
from sim.tryon.metrics import signed_distance
from sim.tryon.model import build_model, principal_stretches
from sim.tryon.settle import COMPRESSION_LIMIT, STRAIN_LIMIT, settle

WINDOW_STEPS = 100  # the convergence test's window (settle's check_every default)
ACTIVE = 2.0e-4  # a stretch within this of a bound counts as held by the limiter


def vertex_stretch(garment, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex: the largest σ₁ and the smallest σ₂ of its triangles (is a strain bound active there?)."""
    sigma = principal_stretches(positions, garment.faces, garment.corner_uv)
    hi = np.full(garment.n_vertices, -np.inf)
    lo = np.full(garment.n_vertices, np.inf)
    for c in range(3):
        np.maximum.at(hi, garment.faces[:, c], sigma[:, 0])
        np.minimum.at(lo, garment.faces[:, c], sigma[:, 1])
    return hi, lo


def dominant_period(track: np.ndarray, every: int) -> tuple[float, float]:
    """(period in steps, share of the detrended track's variance in that frequency bin) of a (k, 3) track."""
    k = len(track)
    t = np.arange(k)
    detrended = track - np.polyval(np.polyfit(t, track, 1), t[:, None]) if k > 2 else track
    power = (np.abs(np.fft.rfft(detrended, axis=0)) ** 2).sum(axis=1)
    power[0] = 0.0
    if power.sum() == 0:
        return float("nan"), 0.0
    b = int(np.argmax(power))
    return float(k * every / b), float(power[b] / power.sum())


def step_motion(frames: np.ndarray, every: int) -> dict:
    """The frame-to-frame motion of the second half of ``frames`` (per step with ``every`` = 1): speeds in mm/s
    and the share of the displacement's power at periods below 4 frames."""
    half = frames[len(frames) // 2:].astype(np.float64)
    d = np.diff(half, axis=0)
    speed = np.linalg.norm(d, axis=2) / (every * 1e-3) * 1e3
    power = (np.abs(np.fft.rfft(d, axis=0)) ** 2).sum(axis=(1, 2))
    return {"frame_speed_mean_mm_s": float(speed.mean()), "frame_speed_max_mm_s": float(speed.max()),
            "frame_speed_p99_vertex_mean_mm_s": float(np.percentile(speed.mean(axis=0), 99)),
            "short_period_power_share": float(power[len(power) // 2:].sum() / power.sum())}


def describe(garment, body, frames: np.ndarray, every: int, top: int = 8) -> dict:
    """Where and what the motion of the recorded ``frames`` ((k, n, 3), one every ``every`` steps) is."""
    lag = WINDOW_STEPS // every
    window = np.linalg.norm(frames[lag:] - frames[:-lag], axis=2)  # (k − lag, n) displacement over 100 steps
    speed = window / (WINDOW_STEPS * 1e-3) * 1e3  # mm/s, dt = 1 ms
    tail = speed[-max(1, len(speed) // 2):]  # the second half: past a restart's transient
    fastest = tail.max(axis=0)
    order = np.argsort(fastest)[::-1]
    last = frames[-1].astype(np.float64)
    clearance = signed_distance(last, body)
    hi, lo = vertex_stretch(garment, last)
    hem = np.zeros(garment.n_vertices, bool)
    hem[garment.hem] = True
    span = frames.max(axis=0) - frames.min(axis=0)  # per-vertex bounding box of the track
    drift = np.linalg.norm(frames[-1] - frames[len(frames) // 2], axis=1)
    extent = np.linalg.norm(span, axis=1)
    vertices = []
    for i in order[:top]:
        period, share = dominant_period(frames[len(frames) // 2:, i, :].astype(np.float64), every)
        vertices.append({"vertex": int(i), "max_window_speed_mm_s": float(fastest[i]),
                         "tether_m": float(garment.tether[i]), "z_m": float(last[i, 2]),
                         "clearance_mm": float(clearance[i] * 1e3), "hem": bool(hem[i]),
                         "pinned": bool(garment.pinned[i]),
                         "max_tension_percent": float((hi[i] - 1) * 100),
                         "max_compression_percent": float((1 - lo[i]) * 100),
                         "tension_bound_active": bool(hi[i] > 1 + STRAIN_LIMIT - ACTIVE),
                         "compression_bound_active": bool(lo[i] < 1 - COMPRESSION_LIMIT + ACTIVE),
                         "track_extent_mm": float(extent[i] * 1e3),
                         "drift_second_half_mm": float(drift[i] * 1e3),
                         "period_steps": period, "period_power_share": share})
    setter = np.argmax(speed, axis=1)  # the vertex that sets each window's speed
    moving = tail > 1.0
    in_contact = clearance < 1.5e-3
    active = (hi > 1 + STRAIN_LIMIT - ACTIVE) | (lo < 1 - COMPRESSION_LIMIT + ACTIVE)
    energy = (window ** 2).sum(axis=1)  # ∝ the garment's kinetic energy at the window's scale
    e_period, e_share = dominant_period(np.repeat(energy[len(energy) // 2:, None], 3, axis=1), every)
    fast = fastest > 1.0
    return {
        "window_speed_mm_s_every_100": [float(s) for s in speed.max(axis=1)[::lag]],
        "window_speed_tail_max_mm_s": float(tail.max()), "window_speed_tail_mean_mm_s": float(tail.max(axis=1).mean()),
        "setting_vertices": [int(v) for v in np.unique(setter[-len(tail):])],
        "vertices_over_1_mm_s_ever_in_tail": int(fast.sum()),
        "vertices_over_1_mm_s_per_window_mean": float(moving.sum(axis=1).mean()),
        "vertices": int(garment.n_vertices),
        "fast_vertices_in_contact": int((fast & in_contact).sum()),
        "fast_vertices_on_hem": int((fast & hem).sum()),
        "fast_vertices_limiter_active": int((fast & active).sum()),
        "fast_vertices_tether_m_quartiles":
            [float(q) for q in np.percentile(garment.tether[fast], [0, 25, 50, 75, 100])] if fast.any() else [],
        "all_vertices_in_contact": int(in_contact.sum()), "all_vertices_limiter_active": int(active.sum()),
        "energy_period_steps": e_period, "energy_period_power_share": e_share,
        "fastest": vertices,
        **step_motion(frames, every),
    }


@wp.kernel
def stop_at_every_step(state: wp.array(dtype=float)):
    """``kernels.kinetic_peak`` for ``--quasi-static``: stop the cloth at every step, whatever its energy."""
    state[2] = 1.0
    state[3] = state[3] + 1.0
    state[0] = 0.0


def stop_every_step() -> None:
    """``--quasi-static``: kinetic damping's peak test replaced by one that stops the cloth at every step."""
    from sim.tryon import kernels as K

    K.kinetic_peak = stop_at_every_step


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("garment")
    ap.add_argument("bending_length", type=float)
    ap.add_argument("options", nargs="?", default="{}")
    ap.add_argument("--restart", required=True)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--frames")
    ap.add_argument("--quasi-static", action="store_true")
    ap.add_argument("--label", default="")
    args = ap.parse_args()
    if WINDOW_STEPS % args.every:
        raise SystemExit(f"--every must divide {WINDOW_STEPS}")
    opts = json.loads(args.options)
    if args.quasi_static:
        stop_every_step()
        opts = {**opts, "kinetic_damping": True, "kinetic_damping_speed": float("inf")}
    c0 = time.process_time()
    body = make_body(None)
    garment = make_garment(args.garment, body, spacing=0.02)
    model = build_model(garment, ClothParams.from_bending_length(args.bending_length))
    state = np.load(args.restart)
    frames = [state["positions"].astype(np.float32)]
    r = settle(model, garment, body, initial_positions=state["positions"], initial_velocities=state["velocities"],
               max_steps=args.steps, speed_tol=0.0, relax_passes=0, check_every=args.every,
               on_check=lambda s, p, v: frames.append(p.astype(np.float32)), **opts)
    frames = np.stack(frames)
    out = {"label": args.label, "garment": args.garment, "bending_length_mm": args.bending_length * 1e3,
           "options": opts, "quasi_static": args.quasi_static, "restart": args.restart, "steps": args.steps,
           "every": args.every, "mean_speed_at_end_mm_s": float(np.linalg.norm(r.velocities, axis=1).mean() * 1e3),
           "extra_iterations_per_step": r.extra_iterations / max(r.steps, 1),
           **describe(garment, body, frames, args.every),
           "cpu_seconds": time.process_time() - c0, "load_average": os.getloadavg()}
    if args.frames:
        np.savez_compressed(args.frames, frames=frames, every=args.every)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
