"""Synthetic measured sample sets that hide a cause, made with the simulator's extended model.

A case draws (seeded): a bending length (soft to stiff), a cause from the catalogue or ``none``, its
magnitude and axis; then every capture is a separate drape with its own seed (the nodes fall elsewhere)
and its own placement jitter (a real re-drape is never laid exactly at the same spot or angle), and the
mesh gets measurement noise. The truth is returned apart from the sample set; the folder written by
:func:`write_sample_set` holds only what a tester would record (meshes and meta.json), so the code under
test cannot see it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from sim.discovery.catalogue import CAUSES

PLACEMENT_JITTER_M = 0.001  # sd of the per-capture placement error (each axis)
AXIS_JITTER_DEG = 3.0  # sd of the per-capture laying angle of the warp
VERTEX_NOISE_M = 0.0003  # sd of the scanner's surface noise per vertex
BENDING_LENGTH_RANGE_M = (0.012, 0.04)
DEFAULT_CAUSES = ("none", "bending_anisotropy", "off_centre", "bias_shear_softness", "nonlinear_bending")


@dataclass
class Truth:
    cause: str
    params: dict  # DESIGN §5 names and units
    bending_length_m: float
    warp_angle_deg: float  # declared in meta.json
    seeds: list

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


SOFT_STIFF_SPLIT_M = 0.02  # bending lengths below are "soft", above "stiff" (for stratified designs)


def draw_truth(rng: np.random.Generator, causes: Sequence[str] = DEFAULT_CAUSES, strength: float | None = None,
               bending_length_range_m: tuple[float, float] = BENDING_LENGTH_RANGE_M) -> Truth:
    """A random case. ``strength`` in [0, 1] scales the magnitude from barely detectable to strong (drawn
    uniformly when None); the bending length is log-uniform in ``bending_length_range_m``."""
    cause = str(rng.choice(list(causes)))
    s = float(rng.uniform(0, 1)) if strength is None else float(strength)
    c = float(math.exp(rng.uniform(*np.log(bending_length_range_m))))
    warp = float(rng.choice([0.0, 0.0, 30.0, 90.0]))  # the declared warp, often the default
    if cause == "bending_anisotropy":
        params = {"ratio": float(math.exp(math.log(1.15) + s * (math.log(3.0) - math.log(1.15)))),
                  "axis_deg": float((warp + rng.normal(0, 10.0)) % 180.0)}
    elif cause == "off_centre":
        d, a = 0.001 + s * 0.007, rng.uniform(0, 2 * math.pi)
        params = {"dx_mm": 1000 * d * math.cos(a), "dy_mm": 1000 * d * math.sin(a)}
    elif cause == "bias_shear_softness":
        params = {"shear_ratio": float(1.0 - s * 0.9)}
    elif cause == "nonlinear_bending":
        params = {"softening": float(0.2 + s * 2.0)}
    else:
        params = {}
    seeds = [int(x) for x in rng.integers(0, 2**31 - 1, size=8)]
    return Truth(cause, params, c, warp, seeds)


def capture_params(truth: Truth, n_captures: int, rng: np.random.Generator, meta) -> list:
    """ClothParams of every capture: the truth plus that capture's placement and laying jitter."""
    from sim.discovery.response import base_params

    base = dataclasses.replace(base_params(truth.bending_length_m, meta), bending_axis_deg=truth.warp_angle_deg)
    if truth.cause in CAUSES:
        base = CAUSES[truth.cause].cloth_params(base, truth.params)
    out = []
    for _ in range(n_captures):
        jx, jy = rng.normal(0, PLACEMENT_JITTER_M, 2)
        out.append(dataclasses.replace(base, offset_x=base.offset_x + jx, offset_y=base.offset_y + jy,
                                       bending_axis_deg=base.bending_axis_deg + rng.normal(0, AXIS_JITTER_DEG)
                                       ).validate())
    return out


def make_sample_set(truth: Truth, n_captures: int = 4, seed: int = 0, spacing: float = 0.01,
                    max_steps: int = 20000, device: str = "cpu"):
    """Simulate the captures. Returns ``(meshes, meta)``; the truth stays with the caller."""
    import contextlib
    import sys

    import trimesh

    from scanner_io.meshio import SampleMeta
    from sim.drape import simulate_drapes

    if n_captures < 3:
        raise ValueError("a synthetic sample set needs at least 3 captures")
    rng = np.random.default_rng(seed)
    meta = SampleMeta(warp_angle_deg=truth.warp_angle_deg)
    params = capture_params(truth, n_captures, rng, meta)
    seeds = (truth.seeds * n_captures)[:n_captures]
    with contextlib.redirect_stdout(sys.stderr):
        batch = simulate_drapes(params, seeds, spacing=spacing, device=device, max_steps=max_steps,
                                measure_meshes=False)
    meshes = []
    for d in batch.drapes:
        v = d.vertices + rng.normal(0, VERTEX_NOISE_M, d.vertices.shape)
        meshes.append(trimesh.Trimesh(vertices=v, faces=d.faces, process=False))
    return meshes, meta


def write_sample_set(folder: Path, meshes, meta) -> Path:
    """A sample-set folder as DESIGN §4 describes it: one PLY per capture and meta.json (no truth)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for k, mesh in enumerate(meshes):
        mesh.export(folder / f"capture_{k + 1:02d}.ply")
    meta_d = {"sample_diameter_m": meta.sample_diameter_m, "pedestal_diameter_m": meta.pedestal_diameter_m,
              "areal_density_kg_m2": meta.areal_density_kg_m2, "warp_angle_deg": meta.warp_angle_deg}
    (folder / "meta.json").write_text(json.dumps(meta_d))
    return folder
