"""Time-varying simulation state: positions and velocities of every node of every cloth (Warp arrays).

Two layouts: ``soa=False`` stores (N,) vec3 arrays (the reference kernel, kernels.step_kernel), ``soa=True``
(3, N) float32 arrays, one row per component (kernels.step_kernel_fast: coalesced loads on the GPU)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class State:
    x: object  # wp.array(dtype=wp.vec3), (B*ncell,), or (3, B*ncell) float32 when soa
    v: object
    soa: bool = False

    @classmethod
    def from_numpy(cls, positions: np.ndarray, device: str, velocities: np.ndarray | None = None,
                   soa: bool = False) -> "State":
        import warp as wp

        pos = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
        vel = np.zeros_like(pos) if velocities is None else np.ascontiguousarray(velocities, np.float32).reshape(-1, 3)
        if soa:
            return cls(x=wp.array(np.ascontiguousarray(pos.T), dtype=wp.float32, device=device),
                       v=wp.array(np.ascontiguousarray(vel.T), dtype=wp.float32, device=device), soa=True)
        return cls(x=wp.array(pos, dtype=wp.vec3, device=device), v=wp.array(vel, dtype=wp.vec3, device=device))

    @classmethod
    def like(cls, other: "State") -> "State":
        import warp as wp

        return cls(x=wp.empty_like(other.x), v=wp.zeros_like(other.v), soa=other.soa)

    def copy(self) -> "State":
        import warp as wp

        return State(x=wp.clone(self.x), v=wp.clone(self.v), soa=self.soa)

    def positions(self) -> np.ndarray:
        """(N, 3) float64 positions, whatever the layout."""
        x = self.x.numpy().astype(np.float64)
        return np.ascontiguousarray(x.T) if self.soa else x
