"""Start points of the fit from the expert database, and their comparison.

Three lookups, each giving (bending length, warp/weft ratio) for a fabric from all its captures:

* ``eq10``: the paper's Eq. 10 norm over (node count, r_max, r_min); per capture the nearest stored drape,
  then the median over captures (in log).
* ``knn``: per capture the nearest stored drape in the rotation-invariant shape descriptor (mean radius
  and harmonic amplitudes of every level), median over captures.
* ``surrogate`` (ours, the default): the fit objective itself, evaluated against every stored parameter
  set (J = mean over captures of the best of the set's seeds, the node count being a random label), then a
  quadratic regression of J over (log c, log ratio) through the best sets: it interpolates between the
  database's grid points instead of snapping to one of them.

:func:`compare_starts` measures which starts closer, leaving each stored parameter set out in turn and
using its seeds as the "captures" of an unknown fabric.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.fitting.features import eq10_features, eq10_norm
from sim.fitting.objective import difference_matrix, locked_mean_difference

METHODS = ("eq10", "knn", "surrogate")
MAX_START_SHIFT = 0.15  # in log c and log ratio: about one database grid step


@dataclass
class ParamSet:
    """One stored parameter set and its simulated drapes (one per seed)."""

    params: dict
    levels: list = field(default_factory=list)  # per seed: list of level dicts
    nodes: list = field(default_factory=list)
    dc: list = field(default_factory=list)
    features: list = field(default_factory=list)

    @property
    def x(self) -> np.ndarray:
        """(log bending length, log ratio): the coordinates the start and the fit work in."""
        return np.array([np.log(self.params["bending_length_m"]), np.log(self.params.get("bending_ratio", 1.0))])


def group_sets(rows, softening: float | None = 0.0) -> list[ParamSet]:
    """Group stored drapes by parameter set (all seeds of one set together); keep only the base model's
    sets (``softening == 0``) unless ``softening`` is None."""
    sets: dict = {}
    for r in rows:
        if softening is not None and abs(float(r.params.get("softening", 0.0)) - softening) > 1e-12:
            continue
        key = json.dumps(r.params, sort_keys=True)
        s = sets.setdefault(key, ParamSet(params=r.params))
        s.levels.append(r.levels)
        s.nodes.append(r.nodes)
        s.dc.append(r.dc_percent)
        s.features.append(r.features.as_array())
    if not sets:
        raise InputError("the expert database holds no drapes of the base model; rebuild it with 'workbench db build'")
    return list(sets.values())


def set_objective(sets: Sequence[ParamSet], captures: Sequence[dict], variant: str = "aligned",
                  mean_weight: float = 1.0) -> np.ndarray:
    """J per stored set, as the fit defines it (:mod:`sim.fitting.fit`): mean over captures of the smallest
    difference over the set's seeds, plus (``aligned``) the re-drape-mean locked second harmonic term (m²)."""
    flat = [lv for s in sets for lv in s.levels]
    owner = np.concatenate([[k] * len(s.levels) for k, s in enumerate(sets)])
    measured = [c["levels"] for c in captures]
    d = difference_matrix(measured, flat, variant, locked_weight=0.0 if variant == "aligned" else 1.0,
                          mean_weight=mean_weight)  # (M, S)
    best = np.full((d.shape[0], len(sets)), np.inf)
    np.minimum.at(best.T, owner, d.T)
    j = best.mean(axis=0)
    if variant == "aligned":
        j = j + mean_weight * np.array([locked_mean_difference(measured, s.levels) for s in sets])
    return j


def _median_x(points: np.ndarray) -> np.ndarray:
    return np.median(points, axis=0)


def start_eq10(sets: Sequence[ParamSet], captures: Sequence[dict]) -> np.ndarray:
    feats = np.array([f for s in sets for f in s.features])
    xs = np.array([s.x for s in sets for _ in s.features])
    picks = [xs[int(np.argmin(eq10_norm(eq10_features(c["nodes"], c["levels"]), feats)))] for c in captures]
    return _median_x(np.array(picks))


def start_knn(sets: Sequence[ParamSet], captures: Sequence[dict]) -> np.ndarray:
    from sim.fitting.expert_db import shape_descriptor

    desc = np.array([shape_descriptor(lv) for s in sets for lv in s.levels])
    xs = np.array([s.x for s in sets for _ in s.levels])
    picks = [xs[int(np.argmin(np.linalg.norm(desc - shape_descriptor(c["levels"]), axis=1)))] for c in captures]
    return _median_x(np.array(picks))


def quadratic_vertex(x: np.ndarray, y: np.ndarray, active: Sequence[bool] = (True, True),
                     extrapolate: float = 0.0, n_keep: int | None = None) -> np.ndarray:
    """Minimum of a least-squares quadratic through points (x (N, d), y (N,)); the best point where the
    quadratic has no minimum or there are too few points.

    Only the ``active`` coordinates are fitted (the others are held at the best point's value). The vertex
    is clipped to the box of the points widened by ``extrapolate`` times its width on each side (0: the
    regression only interpolates, as a database lookup should; a line search may step past its bracket).
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    y = np.asarray(y, dtype=float)
    best = x[int(np.argmin(y))].copy()
    act = [k for k, a in enumerate(active) if a and np.ptp(x[:, k]) > 1e-12]
    if not act:
        return best
    n_coef = 3 if len(act) == 1 else 6
    if len(y) < n_coef:
        return best
    # local fit: the objective is quadratic only near its minimum (the min over seeds adds kinks further
    # out), so use the best points, weighted by 1/y (relative residuals)
    keep = np.argsort(y)[:max(n_coef, n_keep or 3 * len(act))]
    xl, yl = x[keep], y[keep]
    u = xl[:, act] - best[act]
    cols = [np.ones(len(yl))] + [u[:, i] for i in range(len(act))] + [u[:, i] ** 2 for i in range(len(act))]
    if len(act) == 2:
        cols.append(u[:, 0] * u[:, 1])
    a = np.column_stack(cols)
    w = 1.0 / np.maximum(yl, 1e-12 * max(float(yl.max()), 1e-300))
    coef, *_ = np.linalg.lstsq(a * w[:, None], yl * w, rcond=None)
    g = coef[1:1 + len(act)]
    if len(act) == 1:
        h = np.array([[2 * coef[2]]])
    else:
        h = np.array([[2 * coef[3], coef[5]], [coef[5], 2 * coef[4]]])
    if np.any(np.linalg.eigvalsh(h) <= 0):
        return best
    step = -np.linalg.solve(h, g)
    out = best.copy()
    lo, hi = x[:, act].min(axis=0), x[:, act].max(axis=0)
    out[act] = np.clip(best[act] + step, lo - extrapolate * (hi - lo), hi + extrapolate * (hi - lo))
    return out


def start_surrogate(sets: Sequence[ParamSet], captures: Sequence[dict], variant: str = "aligned",
                    n_best: int = 10, fit_ratio: bool = True, mean_weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Quadratic regression of the set objective through the ``n_best`` best sets; returns (x, J per set)."""
    j = set_objective(sets, captures, variant, mean_weight)
    order = np.argsort(j)[:n_best]
    xs = np.array([sets[k].x for k in order])
    vertex = quadratic_vertex(xs, j[order], active=(True, fit_ratio))
    # the regression interpolates between neighbours; it must not carry the start away from the best set
    # (fabric 5: an unclipped vertex 40 % below the best set, which the search could not climb back from)
    vertex = np.clip(vertex, xs[0] - MAX_START_SHIFT, xs[0] + MAX_START_SHIFT)
    if not fit_ratio:
        vertex[1] = 0.0
    return vertex, j


def start_point(sets: Sequence[ParamSet], captures: Sequence[dict], method: str = "surrogate",
                fit_ratio: bool = True, mean_weight: float = 1.0) -> np.ndarray:
    """(log c, log ratio) of the start by one of :data:`METHODS`. An isotropic fit (``fit_ratio=False``)
    looks only among the isotropic sets where there are enough of them."""
    if not fit_ratio:
        iso = [s for s in sets if abs(s.params.get("bending_ratio", 1.0) - 1.0) < 0.05]
        sets = iso if len(iso) >= 3 else sets
    if method == "eq10":
        x = start_eq10(sets, captures)
    elif method == "knn":
        x = start_knn(sets, captures)
    elif method == "surrogate":
        x = start_surrogate(sets, captures, fit_ratio=fit_ratio, mean_weight=mean_weight)[0]
    else:
        raise InputError(f"unknown start method {method!r}; use one of {', '.join(METHODS)}")
    if not fit_ratio:
        x = np.array([x[0], 0.0])
    return x


def scramble_nodes(levels: Sequence[dict], rng: np.random.Generator, free_from: int = 3) -> list[dict]:
    """A re-drape of the same fabric as a real tester makes it: the nodes (harmonics >= ``free_from``) turned
    by a random angle, the warp-locked harmonics 1 and 2 kept. Used to test lookups and objectives on
    simulations the way real captures will challenge them."""
    theta = rng.uniform(0, 2 * np.pi)
    out = []
    for level in levels:
        a = np.asarray(level["a"], dtype=float)
        b = np.asarray(level["b"], dtype=float)
        k = np.arange(len(a))
        c = (a - 1j * b) * np.where(k >= free_from, np.exp(-1j * k * theta), 1.0)
        out.append({**level, "a": np.real(c).tolist(), "b": (-np.imag(c)).tolist()})
    return out


def _held_captures(held: ParamSet, rng, scramble: bool, n: int | None = None) -> list[dict]:
    return [{"levels": scramble_nodes(lv, rng) if scramble else lv, "nodes": nn, "dc_percent": dc}
            for lv, nn, dc in zip(held.levels, held.nodes, held.dc)][:n]


def compare_starts(sets: Sequence[ParamSet], methods: Sequence[str] = METHODS, captures_per_fabric: int | None = None,
                   scramble: bool = True, seed: int = 0) -> dict:
    """Leave-one-set-out comparison of the start methods: each stored set in turn is the unknown fabric
    (its seeds are the captures, their nodes turned at random as on a real tester), the others the
    database. Returns per method the median and 90th percentile of |c_start / c_true - 1| and
    |ratio_start / ratio_true - 1| (fractions)."""
    errors = {m: {"c": [], "ratio": []} for m in methods}
    rng = np.random.default_rng(seed)
    for k, held in enumerate(sets):
        others = [s for i, s in enumerate(sets) if i != k]
        captures = _held_captures(held, rng, scramble, captures_per_fabric)
        truth = held.x
        for m in methods:
            x = start_point(others, captures, m)
            errors[m]["c"].append(abs(np.exp(x[0] - truth[0]) - 1))
            errors[m]["ratio"].append(abs(np.exp(x[1] - truth[1]) - 1))
    out = {"sets": len(sets), "scrambled": scramble}
    for m in methods:
        c, r = np.array(errors[m]["c"]), np.array(errors[m]["ratio"])
        out[m] = {"c_error_median": float(np.median(c)), "c_error_p90": float(np.percentile(c, 90)),
                  "ratio_error_median": float(np.median(r)), "ratio_error_p90": float(np.percentile(r, 90))}
    return out


def compare_variants(sets: Sequence[ParamSet], variants: Sequence[str] = ("eq9", "amplitude", "aligned"),
                     scramble: bool = True, seed: int = 0) -> dict:
    """Leave-one-set-out comparison of the objective variants: which one picks, among the other stored
    sets, the one nearest in parameters (|c| error of the best set and of the regression vertex), with the
    held-out captures' nodes turned at random (``scramble``) as a real tester does."""
    out = {"scrambled": scramble}
    for variant in variants:
        rng = np.random.default_rng(seed)
        best_err, vertex_err, ratio_err = [], [], []
        for k, held in enumerate(sets):
            others = [s for i, s in enumerate(sets) if i != k]
            captures = _held_captures(held, rng, scramble)
            vertex, j = start_surrogate(others, captures, variant)
            best = others[int(np.argmin(j))].x
            best_err.append(abs(np.exp(best[0] - held.x[0]) - 1))
            vertex_err.append(abs(np.exp(vertex[0] - held.x[0]) - 1))
            ratio_err.append(abs(np.exp(vertex[1] - held.x[1]) - 1))
        out[variant] = {"best_set_c_error_median": float(np.median(best_err)),
                        "vertex_c_error_median": float(np.median(vertex_err)),
                        "vertex_c_error_p90": float(np.percentile(vertex_err, 90)),
                        "vertex_ratio_error_median": float(np.median(ratio_err))}
    return out
