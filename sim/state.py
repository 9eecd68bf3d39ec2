"""Time-varying simulation state: positions and velocities of every node of every cloth (Warp arrays).

Three layouts: ``soa=False`` stores (N,) vec3 arrays (the reference kernel, kernels.step_kernel), ``soa=True``
(3, N) float32 arrays, one row per component (kernels.step_kernel_fast: coalesced loads on the GPU), and
``wide=True`` (N,) vec4 arrays, the fourth component unused (kernels.step_kernel_fast: Warp loads a 16-byte
aligned vec4 as one 16-byte word on CUDA, where a vec3 takes three 4-byte loads)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class State:
    x: object  # wp.array(dtype=wp.vec3), (B*ncell,); (3, B*ncell) float32 when soa; vec4 (B*ncell,) when wide
    v: object
    soa: bool = False
    wide: bool = False

    @classmethod
    def from_numpy(cls, positions: np.ndarray, device: str, velocities: np.ndarray | None = None,
                   soa: bool = False, wide: bool = False) -> "State":
        import warp as wp

        pos = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
        vel = np.zeros_like(pos) if velocities is None else np.ascontiguousarray(velocities, np.float32).reshape(-1, 3)
        if soa:
            return cls(x=wp.array(np.ascontiguousarray(pos.T), dtype=wp.float32, device=device),
                       v=wp.array(np.ascontiguousarray(vel.T), dtype=wp.float32, device=device), soa=True)
        if wide:
            pad = np.zeros((len(pos), 1), dtype=np.float32)
            return cls(x=wp.array(np.hstack([pos, pad]), dtype=wp.vec4, device=device),
                       v=wp.array(np.hstack([vel, pad]), dtype=wp.vec4, device=device), wide=True)
        return cls(x=wp.array(pos, dtype=wp.vec3, device=device), v=wp.array(vel, dtype=wp.vec3, device=device))

    @classmethod
    def like(cls, other: "State") -> "State":
        import warp as wp

        return cls(x=wp.empty_like(other.x), v=wp.zeros_like(other.v), soa=other.soa, wide=other.wide)

    def copy(self) -> "State":
        import warp as wp

        return State(x=wp.clone(self.x), v=wp.clone(self.v), soa=self.soa, wide=self.wide)

    def positions(self) -> np.ndarray:
        """(N, 3) float64 positions, whatever the layout."""
        x = self.x.numpy().astype(np.float64)
        if self.wide:
            return np.ascontiguousarray(x[:, :3])
        return np.ascontiguousarray(x.T) if self.soa else x
