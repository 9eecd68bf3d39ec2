"""The repeatability floor of the rms radial error: how close real re-drapes of ONE fabric are to each other.

A deterministic simulation of the fabric cannot be closer to a capture, on average, than a second real
capture of the same fabric is, if it drapes like a real re-drape: the rms radial error between captures
bounds what the fit's rms goal can mean. Every figure here uses the alignment of the fit's quality
(:func:`sim.fitting.objective.aligned_level_rms`): per pair one best rotation/reflection of the node
pattern (harmonics >= 3), the placement (k = 1) and warp-axis (k = 2) harmonics compared in the pedestal
frame as they are.

Figures per fabric (all in mm, over the captures given):

* ``pair``: capture against another capture, mean over ordered pairs; split into re-drapes of the same
  specimen and captures of different specimens where the specimen labels are known;
* ``best_of_k``: capture against the closest of k other captures drawn at random (exact expectation over
  the draws), the counterpart of the fit's "best of k simulated seeds";
* ``vs_mean``: capture against the coefficient mean of the OTHER captures (leave-one-out), i.e. against
  the fabric's mean shape, in which the random node pattern averages away;
* ``pair_rigid``: as ``pair`` but with every harmonic rotated together (a plain rigid motion), a lower
  bound that ignores where placement and warp axis put the drape.
"""

from __future__ import annotations

from math import comb
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.fitting.objective import aligned_level_rms


def total_rms(per_level: np.ndarray) -> np.ndarray:
    """Total rms (root of the mean over levels of the squared per-level rms), last axis = levels."""
    return np.sqrt(np.mean(np.asarray(per_level) ** 2, axis=-1))


def expected_best_of_k(distances: np.ndarray, k: int) -> float:
    """Expected minimum of k values drawn without replacement from ``distances`` (exact, no sampling)."""
    d = np.sort(np.asarray(distances, dtype=float))
    n = len(d)
    if not 1 <= k <= n:
        raise InputError(f"best of {k} needs between 1 and {n} candidates")
    # P(the minimum is the r-th smallest, r = 0..n-k) = C(n-1-r, k-1) / C(n, k)
    weights = np.array([comb(n - 1 - r, k - 1) for r in range(n - k + 1)], dtype=float) / comb(n, k)
    return float(weights @ d[: n - k + 1])


def mean_levels(captures_levels: Sequence[Sequence[dict]]) -> list[dict]:
    """Coefficient mean of several drapes' levels (pedestal frame): the fabric's mean shape."""
    out = []
    for k, level in enumerate(captures_levels[0]):
        a = np.mean([np.asarray(c[k]["a"], dtype=float) for c in captures_levels], axis=0)
        b = np.mean([np.asarray(c[k]["b"], dtype=float) for c in captures_levels], axis=0)
        out.append({"z_m": level["z_m"], "a": a.tolist(), "b": b.tolist()})
    return out


def repeatability_floor(captures: Sequence[dict], specimens: Sequence | None = None, k_best: int = 4,
                        locked: Sequence[int] = (1, 2)) -> dict:
    """The floor figures (module notes) of one fabric's ``captures`` (capture dicts at common levels);
    ``specimens`` labels which captures are re-drapes of the same specimen."""
    levels = [c["levels"] for c in captures]
    m = len(levels)
    if m < max(3, k_best + 1):
        raise InputError(f"the repeatability floor needs at least {max(3, k_best + 1)} captures, got {m}")
    per_level = aligned_level_rms(levels, levels, locked=locked)  # (M, M, L)
    pair = total_rms(per_level)
    off = ~np.eye(m, dtype=bool)
    out = {"captures": m, "levels_z_m": [float(l["z_m"]) for l in levels[0]],
           "pair_mm": 1000 * float(pair[off].mean()), "pair_median_mm": 1000 * float(np.median(pair[off])),
           "pair_per_level_mm": (1000 * np.sqrt((per_level[off] ** 2).mean(axis=0))).tolist(),
           "k_best": k_best,
           "best_of_k_mm": 1000 * float(np.mean([expected_best_of_k(pair[i][off[i]], k_best) for i in range(m)]))}
    if specimens is not None:
        lab = np.asarray(specimens)
        same = (lab[:, None] == lab[None, :]) & off
        if same.any() and (off & ~same).any():
            out["pair_same_specimen_mm"] = 1000 * float(pair[same].mean())
            out["pair_other_specimen_mm"] = 1000 * float(pair[off & ~same].mean())
    to_mean = np.array([aligned_level_rms([levels[i]], [mean_levels([levels[j] for j in range(m) if j != i])],
                                          locked=locked)[0, 0] for i in range(m)])  # (M, L)
    out["vs_mean_mm"] = 1000 * float(total_rms(to_mean).mean())
    out["vs_mean_per_level_mm"] = (1000 * np.sqrt((to_mean ** 2).mean(axis=0))).tolist()
    rigid = total_rms(aligned_level_rms(levels, levels, locked=()))
    out["pair_rigid_mm"] = 1000 * float(rigid[off].mean())
    return out
