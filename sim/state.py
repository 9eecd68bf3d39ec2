"""Time-varying simulation state: positions and velocities of every node of every cloth (Warp arrays)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class State:
    x: object  # wp.array(dtype=wp.vec3), (B*ncell,)
    v: object

    @classmethod
    def from_numpy(cls, positions: np.ndarray, device: str, velocities: np.ndarray | None = None) -> "State":
        import warp as wp

        pos = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
        vel = np.zeros_like(pos) if velocities is None else np.ascontiguousarray(velocities, np.float32).reshape(-1, 3)
        return cls(x=wp.array(pos, dtype=wp.vec3, device=device), v=wp.array(vel, dtype=wp.vec3, device=device))

    @classmethod
    def like(cls, other: "State") -> "State":
        import warp as wp

        return cls(x=wp.empty_like(other.x), v=wp.zeros_like(other.v))

    def positions(self) -> np.ndarray:
        return self.x.numpy().astype(np.float64)
