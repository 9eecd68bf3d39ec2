"""The simulation model: B cloths on one shared grid, each with its own parameters (Newton-style split:
the builder makes a Model, the solver advances a State of it)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sim import kernels as K
from sim.params import ClothParams

MASK_ACTIVE = 1
MASK_FIXED = 2


@dataclasses.dataclass
class Grid:
    """A rectangular nx × ny grid of spacing h (m) whose ``mask`` selects the sample's nodes.

    Node (i, j) sits at material coordinates ((i - icx) h, (j - icy) h); index ``j*nx + i``.
    """

    nx: int
    ny: int
    h: float
    icx: float
    icy: float
    mask: np.ndarray  # (ny*nx,) int32, MASK_* bits

    @property
    def ncell(self) -> int:
        return self.nx * self.ny

    @property
    def active(self) -> np.ndarray:
        return (self.mask & MASK_ACTIVE) != 0

    @property
    def n_active(self) -> int:
        return int(self.active.sum())

    def material_coords(self) -> np.ndarray:
        """(ncell, 2) material (u, v) coordinates of every grid node, metres."""
        j, i = np.divmod(np.arange(self.ncell), self.nx)
        return np.stack([(i - self.icx) * self.h, (j - self.icy) * self.h], axis=1)


@dataclasses.dataclass
class Model:
    """Everything constant during a simulation. ``prm`` is the (B, NPARAM) float32 table of kernels.P_*."""

    grid: Grid
    params: list[ClothParams]
    prm: np.ndarray
    rest: np.ndarray  # (B, ncell, 3) float64 rest positions in the pedestal frame
    device: str
    clamp: np.ndarray | None = None  # (B*ncell, 4) float32: x-/y-line clamp weights, held flag, twist weight (builder.clamp_arrays)
    mask_wp: object = None
    prm_wp: object = None
    clamp_wp: object = None
    clamp_soa_wp: object = None  # the same as (4, B*ncell) float32 for kernels.step_kernel_fast

    @property
    def n_cloths(self) -> int:
        return len(self.params)

    @property
    def n_particles(self) -> int:
        """Active (simulated) particles of the whole batch."""
        return self.grid.n_active * self.n_cloths

    def dt(self) -> np.ndarray:
        return self.prm[:, K.P_DT].astype(np.float64)

    def upload(self):
        import warp as wp

        self.mask_wp = wp.array(self.grid.mask.astype(np.int32), dtype=wp.int32, device=self.device)
        self.prm_wp = wp.array(self.prm.astype(np.float32), dtype=wp.float32, device=self.device)
        clamp = self.clamp
        if clamp is None:  # nothing clamped: unit weights
            clamp = np.ones((self.n_cloths * self.grid.ncell, 4), dtype=np.float32)
            clamp[:, 2] = 0.0
        self.clamp_wp = wp.array(clamp.astype(np.float32), dtype=wp.vec4, device=self.device)
        self.clamp_soa_wp = wp.array(np.ascontiguousarray(clamp.astype(np.float32).T), dtype=wp.float32,
                                     device=self.device)
        return self

    def moving_nodes(self) -> np.ndarray:
        """(B, ncell) bool: the nodes the step moves (in the sample, neither rig-clamped nor held by the
        clamp). The others keep their initial position and zero velocity."""
        g = self.grid
        moving = np.broadcast_to(((g.mask & MASK_ACTIVE) != 0) & ((g.mask & MASK_FIXED) == 0),
                                 (self.n_cloths, g.ncell)).copy()
        if self.clamp is not None:
            moving &= ~(self.clamp[:, 2].reshape(self.n_cloths, g.ncell) > 0.5)
        return moving
