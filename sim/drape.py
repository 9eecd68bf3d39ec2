"""Simulate the Cusick drape test for a batch of parameter sets: equilibrium meshes and their metrics.

The equilibrium mesh goes through exactly the same section / Fourier / metrics code as a measured mesh
(``scanner_io.measure.measure_mesh``), so simulated and measured drapes are comparable by construction.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from sim import solver
from sim.batch import solve_drapes
from sim.builder import DEFAULT_SPACING
from sim.mesh import grid_mesh
from sim.params import ClothParams

DEFAULT_MAX_STEPS = 40000
DEFAULT_SPEED_TOL = solver.DEFAULT_SPEED_TOL  # m/s, window-averaged (sim/solver.py)


@dataclasses.dataclass
class DrapeResult:
    params: ClothParams
    seed: int
    vertices: np.ndarray  # (V, 3) m, pedestal frame
    faces: np.ndarray  # (F, 3)
    converged: bool
    steps: int
    sim_time_s: float
    speed: float  # window-averaged max node speed at the end (m/s)
    residual: float  # max |net force| / (m g) at the end
    strain: float  # max stretch strain at the end
    failure: str | None
    metrics: dict | None = None  # measure_mesh's capture dict

    def trimesh(self):
        import trimesh

        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False)

    @property
    def dc_percent(self) -> float | None:
        return None if self.metrics is None else self.metrics["dc_percent"]

    @property
    def nodes(self) -> int | None:
        return None if self.metrics is None else self.metrics["nodes"]


@dataclasses.dataclass
class BatchResult:
    drapes: list[DrapeResult]
    seconds: float  # stepping wall time of all batches
    cpu_seconds: float  # process CPU time of the stepping
    compile_seconds: float
    measure_seconds: float
    particles_per_drape: int
    spacing: float
    device: str
    # a one-drape batch on two cores: the fraction of its steps run with the nodes banded (sim.bands); None otherwise
    banded_fraction: float | None = None

    @property
    def vertex_steps(self) -> int:
        return int(sum(d.steps for d in self.drapes)) * self.particles_per_drape


def sample_meta(p: ClothParams):
    from scanner_io.meshio import SampleMeta

    return SampleMeta(sample_diameter_m=p.sample_diameter, pedestal_diameter_m=p.pedestal_diameter,
                      areal_density_kg_m2=p.areal_density, warp_angle_deg=p.bending_axis_deg)


def measure(result: DrapeResult) -> dict:
    """The capture JSON of one simulated drape, through the same code as a measured mesh."""
    from scanner_io.measure import measure_mesh

    return measure_mesh(result.trimesh(), sample_meta(result.params), name=f"sim_seed{result.seed}")


def simulate_drapes(params: list[ClothParams], seeds: list[int] | None = None, spacing: float = DEFAULT_SPACING,
                    device: str = "cpu", max_steps: int = DEFAULT_MAX_STEPS, speed_tol: float = DEFAULT_SPEED_TOL,
                    check_every: int = 200, dt: float | None = None, measure_meshes: bool = True,
                    progress: bool = False, raise_on_failure: bool = True, batch_size: int | None = None,
                    callback=None, threads: int | None = None) -> BatchResult:
    """Drape every parameter set (with its seed) to static equilibrium, in batches of up to ``batch_size``
    cloths per launch (default: all). Failed drapes carry ``failure`` and no metrics unless
    ``raise_on_failure`` (the default), which raises :class:`sim.solver.InstabilityError` instead.
    ``callback``: handed to :func:`sim.solver.solve` for every batch (its ``SolveProgress.model`` is that
    batch's model, and ``SolveProgress.cloth_ids`` its cloths' indices in the batch where the CPU batch is spread
    over threads); returning False raises :class:`sim.solver.SolveCancelled` out of this call. ``threads``: how
    many CPU threads a batch is spread over (:func:`sim.batch.cpu_threads`; each drape's result does not depend
    on it)."""
    params = list(params)
    seeds = list(range(len(params))) if seeds is None else list(seeds)
    if len(seeds) != len(params):
        raise ValueError("one seed per parameter set")
    batch_size = batch_size or len(params)
    drapes: list[DrapeResult] = []
    seconds = cpu_s = compile_s = measure_s = 0.0
    n_particles = 0
    banded = None
    for start in range(0, len(params), batch_size):
        ps, ss = params[start:start + batch_size], seeds[start:start + batch_size]
        grid, res = solve_drapes(ps, ss, spacing, device=device, dt=dt, threads=threads, callback=callback,
                                 progress=progress, raise_on_failure=raise_on_failure, max_steps=max_steps,
                                 check_every=check_every, speed_tol=speed_tol)
        n_particles = grid.n_active
        seconds += res.seconds
        cpu_s += res.cpu_seconds
        compile_s += res.compile_seconds
        banded = res.banded_fraction if res.banded_fraction is not None else banded
        for b, (p, seed) in enumerate(zip(ps, ss)):
            v, f = grid_mesh(grid, res.positions[b], 0.5 * p.sample_diameter)
            drapes.append(DrapeResult(params=p, seed=seed, vertices=v, faces=f, converged=bool(res.converged[b]),
                                      steps=int(res.steps[b]), sim_time_s=float(res.sim_time[b]),
                                      speed=float(res.speed[b]), residual=float(res.residual[b]),
                                      strain=float(res.strain[b]), failure=res.failure[b]))
    if measure_meshes:
        t0 = time.perf_counter()
        for k, d in enumerate(drapes):
            if d.failure is None:
                d.metrics = measure(d)
            if progress and len(drapes) > 1:
                sys.stderr.write(f"simulate: measured {k + 1}/{len(drapes)}\r")
        if progress and len(drapes) > 1:
            sys.stderr.write("\n")
        measure_s = time.perf_counter() - t0
    return BatchResult(drapes=drapes, seconds=seconds, cpu_seconds=cpu_s, compile_seconds=compile_s, measure_seconds=measure_s,
                       particles_per_drape=n_particles, spacing=spacing, device=device, banded_fraction=banded)
