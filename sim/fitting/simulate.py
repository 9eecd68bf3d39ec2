"""One Warp launch of fit candidates, each cloth from the flat sample or warm-started from an earlier drape.

:func:`sim.drape.simulate_drapes` always starts from the flat, seeded sample. A fit's later rounds simulate
parameters within a few per cent of drapes it already has, and a cloth started from such a neighbouring
equilibrium reaches its own in a fraction of the steps (docs/fitting.md, "Fit time": the drop from flat
takes 6800-23600 steps on fabric 10, most of them the node pattern settling). The solver, the step kernel
and the convergence test are the simulator's own (:func:`sim.solver.solve`); only the initial positions
differ. On the CPU the compacted kernel (``kernel="fast"``: threads only for the moving nodes of unconverged
cloths) is used, which is bit-identical to the reference there (docs/simulator.md) and skips the finished
cloths of a batch; on other devices the solver's default kernel, as the database was built.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass
class CandidateDrape:
    seed: int
    vertices: np.ndarray  # (V, 3) mesh of the sample (sim.mesh.grid_mesh)
    faces: np.ndarray
    positions: np.ndarray  # (ncell, 3) every grid node: the state a later candidate can start from
    converged: bool
    failure: str | None
    steps: int
    warm: bool  # started from an earlier drape rather than the flat sample


def drape_candidates(params: Sequence, seeds: Sequence[int], spacing: float, device: str = "cpu",
                     max_steps: int | None = None, warm_from: Sequence[np.ndarray | None] | None = None,
                     callback=None, threads: int | None = None) -> tuple[list[CandidateDrape], float]:
    """Drape every parameter set (with its seed) to equilibrium in ONE batch (one launch per step; on the CPU
    spread over ``threads`` threads, :func:`sim.batch.solve_drapes`). ``warm_from[i]``: the (ncell, 3) grid
    positions of an earlier drape on the same grid to start cloth i from (None: the flat, seeded sample, as
    :func:`sim.drape.simulate_drapes`). Returns (drapes, wall seconds of the solve)."""
    import warp as wp

    from sim.batch import solve_drapes
    from sim.drape import DEFAULT_MAX_STEPS, DEFAULT_SPEED_TOL
    from sim.mesh import grid_mesh

    params, seeds = list(params), list(seeds)
    kernel = "fast" if not wp.get_device(device).is_cuda else None
    t0 = time.perf_counter()
    grid, res = solve_drapes(params, seeds, spacing, device=device, warm_from=warm_from, threads=threads,
                             callback=callback, raise_on_failure=False, max_steps=max_steps or DEFAULT_MAX_STEPS,
                             check_every=200, speed_tol=DEFAULT_SPEED_TOL, kernel=kernel)
    seconds = time.perf_counter() - t0
    out = []
    for b, (p, seed) in enumerate(zip(params, seeds)):
        v, f = grid_mesh(grid, res.positions[b], 0.5 * p.sample_diameter)
        out.append(CandidateDrape(seed=seed, vertices=v, faces=f, positions=res.positions[b].copy(),
                                  converged=bool(res.converged[b]), failure=res.failure[b], steps=int(res.steps[b]),
                                  warm=warm_from is not None and warm_from[b] is not None))
    return out, seconds
