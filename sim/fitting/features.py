"""The expert-database features of the paper's Eq. 10 and its norm.

Eq. 10 compares a measured drape m with a stored simulation sz by
``5*|h_sz - h_m| + (|r_max,sz - r_max,m| + 1)**3 + (|r_min,sz - r_min,m| + 1)**2``, with h the wave number
(node count) and r_max, r_min the largest and smallest radius. The paper does not state the radius unit;
we use centimetres, the only unit in which the three terms have comparable weight for real drapes (one node
of difference = 5, one centimetre of r_max = 8 - 1 = 7 above the baseline). The radii are taken at the
lowest level, where the folds are most developed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError

_PHI = np.linspace(0.0, 2 * np.pi, 1024, endpoint=False)


def evaluate_level(level: dict, phi: np.ndarray = _PHI) -> np.ndarray:
    """R(phi) of one level (Eq. 5), in metres."""
    a = np.asarray(level["a"], dtype=float)
    b = np.asarray(level["b"], dtype=float)
    k = np.arange(1, len(a))
    return a[0] / 2.0 + np.cos(np.outer(phi, k)) @ a[1:] + np.sin(np.outer(phi, k)) @ b[1:]


@dataclass(frozen=True)
class Eq10Features:
    nodes: int  # h: wave number
    r_max_m: float
    r_min_m: float

    def as_array(self) -> np.ndarray:
        return np.array([self.nodes, self.r_max_m, self.r_min_m], dtype=float)


def eq10_features(nodes: int, levels: Sequence[dict]) -> Eq10Features:
    """Features of one drape: its node count and the extreme radii of its lowest level."""
    if not levels:
        raise InputError("a drape needs at least one level for the expert-database lookup")
    lowest = min(levels, key=lambda level: float(level["z_m"]))
    r = evaluate_level(lowest)
    return Eq10Features(int(nodes), float(r.max()), float(r.min()))


def eq10_norm(measured: Eq10Features, stored: np.ndarray) -> np.ndarray:
    """Eq. 10 between one measured drape and many stored ones (``stored`` is (N, 3) of Eq10Features rows)."""
    stored = np.atleast_2d(np.asarray(stored, dtype=float))
    dh = np.abs(stored[:, 0] - measured.nodes)
    dmax_cm = np.abs(stored[:, 1] - measured.r_max_m) * 100.0
    dmin_cm = np.abs(stored[:, 2] - measured.r_min_m) * 100.0
    return 5.0 * dh + (dmax_cm + 1.0) ** 3 + (dmin_cm + 1.0) ** 2
