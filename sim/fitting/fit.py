"""Iterative fitting of the cloth parameters to all captures of one fabric (paper §4.2, Eq. 8–9).

Unknowns: x = (log bending length c, log warp/weft ratio r), the ratio only for the orthotropic model.
The static drape fixes B/w, not B and w apart, so all simulations use one density (0.2 kg/m², as the
database) and B is reported only for a known density (docs/fitting.md, identifiability).

Objective of a candidate p, jointly over the M captures (re-drapes) of the fabric:
``J(p) = mean_m [min_s D(m, sim(p, seed_s)) + S_m(p)] + L(p)`` with D the rotation/reflection-aligned Eq. 9 over the
mean radius and the free harmonics (k >= 3) (:func:`sim.fitting.objective.difference_matrix`), and L the
difference of the re-drape MEAN second harmonic, locked to the warp axis
(:func:`sim.fitting.objective.locked_mean_difference`): a single drape's second harmonic is mostly where its
nodes fell, its mean over re-drapes is the anisotropy. The first harmonic (placement) is left out. Plus S, the
shadow term (:func:`sim.fitting.objective.shadow_difference`): the drape coefficient, as the radius of the
disc of the shadow's area, against the seeds' mean (weight ``FitOptions.shadow_weight``). Without
it the node-pattern term, which jumps whenever one seed changes its node count, outvoted the mean shape and
the fit missed the DC (fabric 9: by 3.2 points; docs/fitting.md). The node count of a drape is a random
label, so every candidate is draped with several seeds and each capture is compared with the seed that
matches it best; the seeds are the same for every candidate (common random numbers), which keeps J smooth
in p.

Optimiser (derivative-free, batched): a star design around the current point (centre and ±h along every
fitted coordinate), all of it simulated in ONE Warp launch (candidates x seeds), then per axis the vertex
of the parabola through its three star points; h shrinks by 0.4 once the minimum is bracketed. With the
database start (:mod:`sim.fitting.start`) two rounds suffice; docs/fitting.md compares it with a
sequential Brent line search by measurement (``optimiser="brent"``).

Resolution rule (:func:`fine_spacing_for`): where the search's c falls below 2 grid spacings the grid
under-resolves the folds (at c/h ~ 1 the 6 mm grid drapes 5-6 DC points too high), so the remaining rounds
and the verification run on a grid of 2/3 h, in a separate :class:`Evaluator` (docs/fitting.md). There the search
also ends after a bracketed round whose vertex is not predicted to gain significantly (:func:`gain_stop`: less
than 2 standard errors over captures), since a 4 mm drape costs ~3 times a 6 mm one.

Node-count stage (:mod:`sim.fitting.node_stage`): where the verified modal node count still misses the
measured mode by more than one, a short ladder of lower shear stiffnesses (with softening) is tried, c
re-searched for each, and accepted only if it matches the node count without losing the DC or the objective.

Uncertainty (:func:`parameter_uncertainty`): per-capture optima from the same evaluations (the
capture-to-capture spread) and a bootstrap over captures of the joint optimum (the standard error).
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.fitting.objective import (aligned_level_rms, difference_matrix, locked_mean_difference, rotate_levels,
                                   shadow_difference)
from sim.fitting.plan import PLAN_DENSITY
from sim.fitting.start import quadratic_vertex

LOG_C_BOUNDS = (math.log(0.004), math.log(0.08))
LOG_R_BOUNDS = (-math.log(5.0), math.log(5.0))


@dataclass
class FitOptions:
    seeds_per_candidate: int = 2
    final_seeds: int = 4
    rounds: int = 2
    # rounds at unchanged width while the minimum lies outside the star (within the budget: 2 fit an isotropic
    # fit, an orthotropic one gets 1); a limp fabric below the database's range needs them (fabric 3)
    max_extra_rounds: int = 2
    max_simulations: int = 30  # budget: no round starts that would leave too few for the verification
    step: tuple = (0.08, 0.25)  # initial half-widths of the star in log c and log r
    shrink: float = 0.4
    variant: str = "aligned"
    mean_weight: float = 10.0  # weight of the mean-radius (a0/2) term; 1 is Eq. 9 (docs/fitting.md: measured)
    locked_mean: bool = True  # compare locked harmonics by their re-drape mean (see module notes)
    # weight of the shadow-radius (DC) term: a DC error of 2 points (about 1 mm of shadow radius) costs as
    # much as one seed changing its node count costs the node-pattern term (~4e-4 m², measured on fabric 9;
    # docs/fitting.md); 0 leaves it out
    shadow_weight: float = 400.0
    # search rounds after the first start each cloth from the nearest earlier drape of the same seed instead of
    # the flat sample (sim.fitting.simulate): ~15 % fewer solver steps, round-trip accuracy unchanged, while
    # warm-starting the first star's arms from its centre biased c by -3 to -5 % (docs/fitting.md, "Fit
    # time"); the first star and the verification batch always drop from flat
    warm_start: bool = True
    optimiser: str = "star"  # or "brent" (sequential, isotropic only)
    spacing: float | None = None  # the search's grid (None: the simulator's default, 6 mm, as the database)
    # Resolution rule (docs/fitting.md, "Resolution rule"): where the search's bending length c falls below
    # ``refine_below_c_over_h`` grid spacings, the 6 mm grid under-resolves the folds (fabric 3, c ~ 6 mm:
    # 6 -> 4 mm lowers the DC by 5 points, against 1.3-1.6 points at c/h = 2) and the remaining rounds and the
    # verification run on the finer grid ``fine_spacing`` (None: 2/3 of the search grid, 6 -> 4 mm), with
    # their own budget of ``fine_max_simulations`` drapes; 0 switches the rule off
    refine_below_c_over_h: float = 2.0
    fine_spacing: float | None = None
    fine_max_simulations: int = 16
    # the fine stage stops after a bracketed round whose predicted gain is not significant: where the vertex's J,
    # interpolated capture by capture on the star's parabolas, improves on the star's best point by less than
    # ``fine_stop_gain_se`` standard errors (over captures) of that paired difference, the next star (0.4 x as
    # wide: its J differences ~0.16 x, their noise ~0.4 x) cannot tell its points apart (docs/fitting.md, "Fit
    # time"); 2 SE is the node stage's test of a J change (node_stage.J_TOLERANCE_SE); 0 switches it off
    fine_stop_gain_se: float = 2.0
    # a later flat drop of an (x, seed) already dropped from flat in the same stage (a verification at a star
    # point) is taken from the earlier drape, which it equals bit for bit; False re-simulates it
    reuse_flat_drops: bool = True
    # Node-count stage (sim.fitting.node_stage, docs/fitting.md "Node-count stage"): where the verified modal
    # node count misses the measured mode by more than 1, a ladder of lower shear stiffnesses (and softening)
    # with c re-searched, accepted only if it matches the nodes, keeps the DC and does not worsen J; its own
    # budget of ``node_max_simulations`` drapes; False: the base fit only (bit for bit the fit without the stage)
    node_stage: bool = True
    node_max_simulations: int = 20
    max_steps: int | None = None
    device: str = "cpu"
    seed: int = 0
    progress: bool = True
    # Live observers (the GUI's fit view; None for the CLI): ``solve_callback`` goes to every batch's
    # sim.solver.solve (see SolveProgress; returning False cancels the fit with SolveCancelled), and
    # ``on_evaluation(evaluation)`` is called as each candidate is scored (verification batch included).
    solve_callback: object = None
    on_evaluation: object = None


@dataclass
class Evaluation:
    x: np.ndarray  # (log c, log r)
    seeds: list
    sims: list  # capture dicts of the simulated drapes (one per seed; None where a drape failed)
    d: np.ndarray  # (M, S) differences
    converged: list
    locked: float = 0.0  # locked-harmonic mean term (m²), common to all captures
    shadow: np.ndarray | float = 0.0  # per capture: its shadow radius (DC) against the seeds' mean (m²)

    @property
    def per_capture(self) -> np.ndarray:
        return self.d.min(axis=1) + self.locked + self.shadow

    @property
    def j(self) -> float:
        return float(self.per_capture.mean())


@dataclass
class Evaluator:
    """Simulates candidates (batched: every candidate x seed of a call in one Warp launch) and scores them."""

    captures: Sequence[dict]  # in the pedestal frame, as measured
    levels_z_m: Sequence[float]
    meta: object
    options: FitOptions
    axis_deg: float = 0.0  # warp direction of the simulations, in the pedestal frame
    spacing: float | None = None  # grid of its simulations (None: options.spacing, else the simulator's default)
    max_steps: int | None = None  # step cap of its drapes (None: options.max_steps)
    history: list = field(default_factory=list)
    simulations: int = 0
    sim_seconds: float = 0.0
    steps: int = 0  # solver steps summed over the simulated cloths (the CPU cost: sim.fitting.simulate)
    states: list = field(default_factory=list)  # (x, seed, grid positions) of every converged drape so far
    # every drape dropped from flat so far, by (x, seed): the same x, seed, grid and step cap drape bit for bit the
    # same (each cloth of a launch is independent), so a later flat drop of it is taken from here, not re-simulated
    flat_drops: dict = field(default_factory=dict)
    # ClothParams fields held fixed for every candidate (the node-count stage's shear_ratio, softening)
    extra: dict = field(default_factory=dict)
    stage: str = "search"  # what this evaluator does in the fit (the timing record's label)
    # one record per launch: kind (star or verification), drapes, warm starts, solver steps, and the process CPU
    # and wall seconds of the solve and of measuring its meshes (the fit JSON's timing.batches)
    batches: list = field(default_factory=list)
    stopped_early: dict | None = None  # set where optimise_star's gain rule ended the search (its figures)

    @property
    def grid_spacing(self) -> float:
        from sim.builder import DEFAULT_SPACING

        return self.spacing or self.options.spacing or DEFAULT_SPACING

    def params(self, x: np.ndarray):
        from sim.params import ClothParams

        c, r = math.exp(x[0]), math.exp(x[1])
        return ClothParams.from_bending_length(c, PLAN_DENSITY, bending_ratio=r, bending_axis_deg=self.axis_deg,
                                               sample_diameter=self.meta.sample_diameter_m,
                                               pedestal_diameter=self.meta.pedestal_diameter_m,
                                               **self.extra).validate()

    def warm_start_for(self, x: np.ndarray, seed: int) -> np.ndarray | None:
        """Grid positions of the converged earlier drape of ``seed`` nearest to ``x`` (distance in units of the
        star's initial half-widths), or None where there is none."""
        best, best_d = None, np.inf
        scale = np.asarray(self.options.step, dtype=float)
        for x_old, s_old, positions in self.states:
            d = float(np.linalg.norm((x - x_old) / scale))
            if s_old == seed and d < best_d:
                best, best_d = positions, d
        return best

    def evaluate(self, xs: Sequence[np.ndarray], seeds: Sequence[int], warm: bool = False,
                 kind: str = "star") -> list[Evaluation]:
        """Score the candidates ``xs``, each draped with every seed, all in one launch. ``warm``: start each
        cloth from the nearest earlier drape of its seed (:meth:`warm_start_for`) instead of the flat sample.
        ``kind`` labels the launch in :attr:`batches` (star or verification). An (x, seed) this evaluator already
        dropped from flat is taken from that drape instead of simulated again (``FitOptions.reuse_flat_drops``):
        the same inputs drape bit for bit the same."""
        from scanner_io.meshio import mesh_from_arrays
        from sim.fitting.capture import measure_at_levels
        from sim.fitting.simulate import drape_candidates

        xs = [np.clip(np.asarray(x, dtype=float), [LOG_C_BOUNDS[0], LOG_R_BOUNDS[0]],
                      [LOG_C_BOUNDS[1], LOG_R_BOUNDS[1]]) for x in xs]
        jobs = [(x, s) for x in xs for s in seeds]
        starts = [self.warm_start_for(x, s) if warm else None for x, s in jobs]
        keys = [(x.tobytes(), s) for x, s in jobs]
        # a flat drop already made (e.g. a verification at a star point of the same evaluator) is not re-simulated
        reused = [self.options.reuse_flat_drops and start is None and key in self.flat_drops
                  for start, key in zip(starts, keys)]
        todo = [i for i, r in enumerate(reused) if not r]
        t0, cpu0 = time.perf_counter(), time.process_time()
        steps0 = self.steps
        if self.options.progress:
            n_warm = sum(w is not None for w in starts)
            sys.stderr.write(f"fit: simulating {len(xs)} candidates x {len(seeds)} seeds in one batch"
                             f"{f' ({n_warm} warm-started)' if n_warm else ''}"
                             f"{f' ({len(jobs) - len(todo)} flat drops already made)' if len(todo) < len(jobs) else ''}"
                             f", grid {1000 * self.grid_spacing:g} mm\n")
        new = []
        if todo:
            new, _ = drape_candidates([self.params(jobs[i][0]) for i in todo], [jobs[i][1] for i in todo],
                                      spacing=self.grid_spacing, device=self.options.device,
                                      max_steps=self.max_steps or self.options.max_steps,
                                      warm_from=[starts[i] for i in todo], callback=self.options.solve_callback)
        solve_wall, solve_cpu = time.perf_counter() - t0, time.process_time() - cpu0
        new_by_job = dict(zip(todo, new))
        drapes, sims = [], []
        for i, (x, _) in enumerate(jobs):
            if reused[i]:
                d, sim = self.flat_drops[keys[i]]
                drapes.append(d)
                sims.append(sim)
                continue
            d = new_by_job[i]
            drapes.append(d)
            self.steps += d.steps
            sim = None
            if d.failure is None:
                if d.converged:
                    self.states.append((x, d.seed, d.positions))
                sim = measure_at_levels(mesh_from_arrays(d.vertices, d.faces), self.meta, self.levels_z_m,
                                        name=f"sim_seed{d.seed}", check=False)
            if starts[i] is None:
                self.flat_drops[keys[i]] = (d, sim)
            sims.append(sim)
        self.simulations += len(todo)
        self.sim_seconds += time.perf_counter() - t0
        measure_cpu = time.process_time() - cpu0 - solve_cpu
        out = []
        measured = [c["levels"] for c in self.captures]
        for k, x in enumerate(xs):
            group = sims[k * len(seeds):(k + 1) * len(seeds)]
            ok = [s for s in group if s is not None]
            d = np.full((len(measured), len(group)), np.inf)
            locked, shadow = 0.0, np.zeros(len(measured))
            if ok:
                cols = [i for i, s in enumerate(group) if s is not None]
                lw = 0.0 if self.options.locked_mean and self.options.variant == "aligned" else 1.0
                d[:, cols] = difference_matrix(measured, [s["levels"] for s in ok], self.options.variant,
                                               locked_weight=lw, mean_weight=self.options.mean_weight)
                if lw == 0.0:
                    # the re-drape mean second harmonic is a mean-shape term like the mean radius: same weight
                    locked = self.options.mean_weight * locked_mean_difference(measured, [s["levels"] for s in ok])
                shadow = self.options.shadow_weight * shadow_difference(
                    [c["dc_percent"] for c in self.captures], [s["dc_percent"] for s in ok],
                    self.meta.sample_diameter_m, self.meta.pedestal_diameter_m)
            group_drapes = drapes[k * len(seeds):(k + 1) * len(seeds)]
            e = Evaluation(x=x, seeds=list(seeds), sims=group, d=d, converged=[dr.converged for dr in group_drapes],
                           locked=locked, shadow=shadow)
            self.history.append(e)
            out.append(e)
            if self.options.on_evaluation is not None:
                self.options.on_evaluation(e)
        self.batches.append({"stage": self.stage, "kind": kind, "spacing_m": self.grid_spacing,
                             "candidates": len(xs), "seeds": len(seeds), "drapes": len(todo),
                             "reused_flat_drops": len(jobs) - len(todo),
                             "warm_started": sum(w is not None for w in starts), "solver_steps": self.steps - steps0,
                             "drape_steps": [int(d.steps) for d in new],
                             "unconverged": sum(not d.converged for d in new),
                             "solve_cpu_s": solve_cpu, "solve_wall_s": solve_wall,
                             "measure_cpu_s": measure_cpu,
                             "score_cpu_s": time.process_time() - cpu0 - solve_cpu - measure_cpu, **self.extra})
        return out


def _star(x0: np.ndarray, h: np.ndarray, active: Sequence[bool]) -> list[np.ndarray]:
    pts = [x0.copy()]
    for i, a in enumerate(active):
        if a:
            for sign in (-1.0, 1.0):
                p = x0.copy()
                p[i] += sign * h[i]
                pts.append(p)
    return pts


def _vertex(history: Sequence[Evaluation], active) -> np.ndarray:
    xs = np.array([e.x for e in history])
    ys = np.array([e.j for e in history])
    finite = np.isfinite(ys)
    # the vertex may step up to half the bracket past it: the start can be off by more than one step
    return quadratic_vertex(xs[finite], ys[finite], active, extrapolate=0.5)


def _new_points(points: Sequence[np.ndarray], history: Sequence[Evaluation], tol: float = 1e-4) -> list:
    """Drop the points already simulated (same seeds): a repeat costs simulations and adds nothing."""
    done = [e.x for e in history]
    return [p for p in points if all(np.max(np.abs(p - q)) > tol for q in done)]


def _axis_step(f_minus: float, f0: float, f_plus: float, h: float) -> tuple[float, bool]:
    """Parabolic step along one axis through (-h, f-), (0, f0), (h, f+); (step, inside the bracket)."""
    curvature = f_minus - 2 * f0 + f_plus
    if not np.isfinite(curvature) or curvature <= 0:
        # no bowl along this axis: go to the better end, and keep the width
        return (h if f_plus < f_minus else -h), False
    step = 0.5 * h * (f_minus - f_plus) / curvature
    return float(np.clip(step, -1.5 * h, 1.5 * h)), abs(step) <= h


def predicted_gain(star: Sequence[Evaluation], h: np.ndarray, axes: Sequence[int], x_new: np.ndarray) -> tuple:
    """Predicted improvement of J at ``x_new`` over the star's best point, capture by capture: each capture's
    objective interpolated on the star's own parabolas (the diagonal model of :func:`optimise_star`, exact through
    the star's 3 points per axis). Returns (mean gain, its standard error over captures; m²)."""
    per = np.array([e.per_capture for e in star])  # (points, M): centre, then -h/+h per axis
    if not np.all(np.isfinite(per)) or per.shape[1] < 2:
        return float("nan"), float("nan")
    centre = per[0]
    pred = centre.copy()
    for n, i in enumerate(axes):
        u = (x_new[i] - star[0].x[i]) / h[i]
        fm, fp = per[1 + 2 * n], per[2 + 2 * n]
        pred = pred + 0.5 * (fp - fm) * u + 0.5 * (fm - 2 * centre + fp) * u * u
    best = per[int(np.argmin(per.mean(axis=1)))]
    gain = best - pred
    return float(gain.mean()), float(gain.std(ddof=1) / math.sqrt(len(gain)))


def gain_stop(star: Sequence[Evaluation], h: np.ndarray, axes: Sequence[int], x_new: np.ndarray,
              stop_gain_se: float, n_evaluations: int) -> dict | None:
    """The gain rule of :func:`optimise_star` after a bracketed round (``star``: its evaluations, ``x_new``: the
    vertex): its figures where the predicted gain (:func:`predicted_gain`) is below ``stop_gain_se`` standard
    errors and the ``n_evaluations`` made so far determine the local quadratic that the uncertainty needs (3 for
    one fitted axis, 6 for two), else None (go on). ``stop_gain_se`` <= 0: never stop."""
    if stop_gain_se <= 0 or n_evaluations < (3 if len(axes) == 1 else 6):
        return None
    gain, se = predicted_gain(star, h, axes, x_new)
    if not (np.isfinite(gain) and np.isfinite(se)) or gain >= stop_gain_se * se:
        return None
    return {"predicted_gain_m2": gain, "gain_se_m2": se, "rule": f"predicted gain < {stop_gain_se:g} SE"}


def optimise_star(ev: Evaluator, x0: np.ndarray, active: Sequence[bool], budget: int | None = None,
                  stop=None, stop_gain_se: float = 0.0) -> np.ndarray:
    """Batched coordinate-parabola search: per round one Warp launch simulates the star (centre and ±h along
    each fitted axis, every point with the same seeds), then each axis takes the vertex of its own parabola
    (a diagonal quadratic model: well determined by the star alone, unlike a full quadratic through noisy
    points). The width shrinks once the minimum is bracketed; at most ``max_extra_rounds`` unshrunk rounds
    follow the minimum out of the star. ``budget``: the most drapes of ``ev`` (default
    ``options.max_simulations``); ``stop(x)`` True after a round ends the search there (the resolution rule
    hands the remaining rounds to a finer grid). ``stop_gain_se`` > 0: a bracketed round whose vertex is predicted
    to gain less than that many standard errors over the star's best point (:func:`predicted_gain`) ends the search,
    where the evaluations made determine the local quadratic that the uncertainty needs (3 points per axis,
    6 for two)."""
    opts = ev.options
    budget = opts.max_simulations if budget is None else budget
    seeds = [opts.seed * 1000 + k for k in range(opts.seeds_per_candidate)]
    h = np.array(opts.step, dtype=float)
    x = np.array(x0, dtype=float)
    round_, extra = 0, 0
    axes = [i for i, a in enumerate(active) if a]
    while round_ < opts.rounds:
        star = _star(x, h, active)
        # every launch after the first must leave room for the verification batch
        if ev.history and ev.simulations + len(star) * len(seeds) + opts.final_seeds > budget:
            break
        # the first star drops from flat; later rounds start from its drapes (FitOptions.warm_start)
        ev.evaluate(star, seeds, warm=opts.warm_start and bool(ev.history))
        values = [e.j for e in ev.history[-len(star):]]
        new, bracketed = x.copy(), True
        for n, i in enumerate(axes):
            step, inside = _axis_step(values[1 + 2 * n], values[0], values[2 + 2 * n], h[i])
            new[i] += step
            bracketed &= inside
        early = (gain_stop(ev.history[-len(star):], h, axes, new, stop_gain_se, len(ev.history))
                 if bracketed and round_ + 1 < opts.rounds else None)
        x = new
        if opts.progress:
            sys.stderr.write(f"fit: round {round_ + 1}: c = {1000 * math.exp(x[0]):.2f} mm, "
                             f"ratio = {math.exp(x[1]):.3f}\n")
        if stop is not None and stop(x):
            break
        if early is not None:
            # the next, narrower star could not tell its points apart: the search ends at this vertex
            ev.stopped_early = {"round": round_ + 1, **early}
            if opts.progress:
                sys.stderr.write(f"fit: predicted gain {early['predicted_gain_m2']:.2e} m² < {stop_gain_se:g} x its SE "
                                 f"{early['gain_se_m2']:.2e}: no further round\n")
            break
        if not bracketed and extra < opts.max_extra_rounds:
            extra += 1
            continue
        h = h * opts.shrink
        round_ += 1
    return x


def fine_spacing_for(bending_length: float, spacing: float, options: FitOptions) -> float | None:
    """The resolution rule: the grid of the final rounds where the bending length is below
    ``options.refine_below_c_over_h`` spacings of the search grid ``spacing``, else None (no refinement).
    Stated in c/h because the under-resolution is: the folds of a drape are a few bending lengths wide, and
    at c/h ~ 1 a 6 mm grid drapes 5-6 DC points too high (fabric 3), at c/h = 2 1.3-1.6 points
    (docs/simulator.md, 12-seed refinement at c = 1.2 cm), which the DC goal of 2 points tolerates."""
    if options.refine_below_c_over_h <= 0 or bending_length >= options.refine_below_c_over_h * spacing:
        return None
    fine = options.fine_spacing or spacing * 2.0 / 3.0
    return fine if fine < spacing else None


def optimise_brent(ev: Evaluator, x0: np.ndarray, active: Sequence[bool], xtol: float = 0.01,
                   max_evals: int = 12) -> np.ndarray:
    """Sequential bounded Brent line search over log c (for comparison with the batched star)."""
    from scipy.optimize import minimize_scalar

    opts = ev.options
    seeds = [opts.seed * 1000 + k for k in range(opts.seeds_per_candidate)]
    x = np.array(x0, dtype=float)
    lo, hi = x[0] - 2 * opts.step[0], x[0] + 2 * opts.step[0]

    def f(u):
        return ev.evaluate([np.array([u, x[1]])], seeds)[0].j

    res = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": xtol, "maxiter": max_evals})
    return np.array([res.x, x[1]])


def parameter_uncertainty(history: Sequence[Evaluation], active, n_boot: int = 200, seed: int = 0) -> dict:
    """Capture-to-capture spread (per-capture optima) and bootstrap standard error of the joint optimum,
    both from the evaluations already made (no extra simulation)."""
    xs = np.array([e.x for e in history])
    per = np.array([e.per_capture for e in history])  # (E, M)
    ok = np.all(np.isfinite(per), axis=1)
    xs, per = xs[ok], per[ok]
    m = per.shape[1]
    # a wider local fit than the search's (5 points per axis): the spread must not hinge on three noisy points
    keep = 5 * sum(bool(a) for a in active)
    per_capture = np.array([quadratic_vertex(xs, per[:, k], active, extrapolate=0.5, n_keep=keep)
                            for k in range(m)])
    rng = np.random.default_rng(seed)
    boot = np.array([quadratic_vertex(xs, per[:, rng.integers(0, m, m)].mean(axis=1), active, extrapolate=0.5,
                                      n_keep=keep) for _ in range(n_boot)])
    at_grid = np.mean([np.any(np.all(np.abs(xs - b) < 1e-12, axis=1)) for b in boot])
    out = {}
    for i, name in enumerate(("bending_length_m", "bending_ratio")):
        if not active[i]:
            continue
        v_cap, v_boot = np.exp(per_capture[:, i]), np.exp(boot[:, i])
        # where most optima share one value they were clipped at the edge of the evaluated points (the
        # objective still falls there: fabric 3, below the database's range): a spread of them is no spread
        edge = _largest_tie(per_capture[:, i]) if m >= 3 else 0.0
        determined = m > 1 and edge <= 0.5
        out[name] = {"capture_spread_sd": float(np.std(v_cap, ddof=1)) if determined else None,
                     "edge_fraction": float(edge),
                     "capture_p16": float(np.percentile(v_cap, 16)), "capture_p84": float(np.percentile(v_cap, 84)),
                     # where most resamples fall back to an evaluated point the objective has no local
                     # bowl there and a bootstrap SD would be a false zero
                     "standard_error": float(np.std(v_boot, ddof=1)) if determined and at_grid < 0.5 else None,
                     "bootstrap_fallback_fraction": float(at_grid),
                     "boot_p16": float(np.percentile(v_boot, 16)), "boot_p84": float(np.percentile(v_boot, 84)),
                     "per_capture": v_cap.tolist()}
    return out


def _largest_tie(values: np.ndarray) -> float:
    """Fraction of ``values`` equal (to 1e-9) to the most common one."""
    _, counts = np.unique(np.round(np.asarray(values, dtype=float), 9), return_counts=True)
    return float(counts.max() / len(values))


ANISOTROPY_FLOOR_M = 1.5e-3  # isotropic simulations show up to ~0.9 mm of mean second harmonic (grid, seeds)


def warp_axis_from_captures(captures: Sequence[dict]) -> tuple[float, float, float]:
    """Direction (rad, in [0, pi)) of the capture-averaged, phase-locked second harmonic, its significance
    (|mean c2| / its standard error; inf for a single capture) and its amplitude (m, the largest level's).
    A stiffer warp makes the drape reach further along the warp, so R(phi) peaks there."""
    from sim.fitting.objective import level_coefficients

    c2 = np.array([level_coefficients(c["levels"], 2)[1][:, 1] for c in captures])  # (M, L)
    mean = c2.mean(axis=0)
    amplitude = float(np.abs(mean).max())
    total = mean.sum()  # levels share the axis; weight them by their amplitude
    # R ~ Re(c2 e^{2i phi}) peaks at phi = -arg(c2) / 2
    axis = (-np.angle(total) / 2.0) % np.pi
    if len(c2) < 2:
        return float(axis), float("inf"), amplitude
    proj = np.real(c2.sum(axis=1) * np.exp(-1j * np.angle(total)))  # each capture along the mean direction
    se = np.std(proj, ddof=1) / np.sqrt(len(proj))
    return float(axis), float(abs(total) / se) if se > 0 else float("inf"), amplitude


def _significance_threshold(n: int) -> float:
    """|mean c2| / SE above which the warp-locked second harmonic is real: Student's t at 99.9 % (one in a
    thousand isotropic fabrics is fitted as orthotropic); a single capture cannot show it."""
    if n < 2:
        return float("inf")
    from scipy.stats import t

    return float(t.ppf(0.999, n - 1))


def to_material_frame(captures: Sequence[dict], axis_rad: float) -> list[dict]:
    """Rotate captures by -axis so that the warp lies along +x, as in every stored and fitted simulation."""
    return [{**c, "levels": rotate_levels(c["levels"], -axis_rad)} for c in captures]


RMS_DEFINITION = ("per capture, the simulated seed (of the verification batch) closest to it in rms radial "
                  "error, after one best rotation/reflection of its node pattern (harmonics >= 3) for all levels; "
                  "harmonics 1 (placement) and 2 (warp axis) compared in the pedestal frame as they are; rms over "
                  "the 1 degree angles and the levels, by Parseval from the Fourier coefficients; mean over captures")


def quality(captures: Sequence[dict], evaluation: Evaluation, floor: dict | None = None) -> dict:
    """rms radial error (best seed per capture, and averaged over seeds), DC and node counts, measured versus
    simulated, and the repeatability floor of the rms (real captures against each other,
    :mod:`sim.fitting.floor`; ``floor``: one already computed for these captures and as many seeds)."""
    sims = [s for s in evaluation.sims if s is not None]
    if not sims:
        raise InputError("every simulation of the fitted parameters failed; the fit has no result")
    from sim.fitting.features import evaluate_level
    from sim.fitting.floor import repeatability_floor, total_rms

    measured = [c["levels"] for c in captures]
    per_level, theta, reflected = aligned_level_rms(measured, [s["levels"] for s in sims], return_motion=True)
    pair = total_rms(per_level)  # (M, S)
    best = pair.argmin(axis=1)
    rows = np.arange(len(captures))
    rms = pair[rows, best]
    # the sections of the median capture and its best simulated drape, for plots (R in mm at 1 degree steps)
    k = int(np.argsort(rms)[len(rms) // 2])
    aligned = rotate_levels(sims[best[k]]["levels"], theta[k, best[k]], bool(reflected[k, best[k]]), locked=(1, 2))
    phi = np.linspace(0, 2 * np.pi, 361)
    example = {"capture": captures[k].get("name"), "phi_rad": phi.tolist(), "rms_radial_mm": 1000 * rms[k],
               "levels": [{"z_m": float(m["z_m"]), "measured_r_mm": (1000 * evaluate_level(m, phi)).tolist(),
                           "sim_r_mm": (1000 * evaluate_level(s, phi)).tolist()}
                          for m, s in zip(captures[k]["levels"], aligned)]}
    dc_m = np.array([c["dc_percent"] for c in captures])
    dc_s = np.array([s["dc_percent"] for s in sims])
    n_m = [int(c["nodes"]) for c in captures]
    n_s = [int(s["nodes"]) for s in sims]
    out = {"rms_radial_mm": 1000 * float(np.mean(rms)), "rms_radial_mm_per_capture": (1000 * rms).tolist(),
           "rms_definition": RMS_DEFINITION,
           "rms_radial_mm_seed_mean": 1000 * float(pair.mean()),
           "rms_radial_mm_per_level": (1000 * per_level[rows, best].mean(axis=0)).tolist(),
           "rms_radial_mm_per_level_seed_mean": (1000 * per_level.mean(axis=(0, 1))).tolist(),
           "rms_mean_shape_mm": 1000 * mean_shape_rms(measured, [s["levels"] for s in sims]),
           "dc_percent_measured": float(dc_m.mean()), "dc_percent_measured_values": dc_m.tolist(),
           "dc_percent_measured_sd": float(dc_m.std(ddof=1)) if len(dc_m) > 1 else 0.0,
           "dc_percent_sim": float(dc_s.mean()), "dc_percent_sim_values": dc_s.tolist(),
           "nodes_measured": _mode(n_m), "nodes_sim": _mode(n_s),
           "nodes_counts_measured": _counts(n_m), "nodes_counts_sim": _counts(n_s),
           "objective": evaluation.j, "sections_example": example}
    if len(captures) >= max(3, len(sims) + 1):
        # what a second real capture achieves with as many tries as the simulation had seeds
        reuse = floor is not None and floor.get("k_best") == len(sims)
        out["rms_floor"] = floor if reuse else repeatability_floor(captures, k_best=len(sims))
    return out


def mean_shape_rms(measured: Sequence[Sequence[dict]], simulated: Sequence[Sequence[dict]]) -> float:
    """rms radial error (m) of the mean shape: the re-drape means of the mean radius and of the placement and
    warp-axis harmonics (k = 1, 2), measured against simulated. The node pattern (k >= 3) averages away over
    re-drapes and is left out, so this is what a deterministic model can be asked to reproduce."""
    from sim.fitting.objective import level_coefficients

    def means(drapes):
        pairs = [level_coefficients(levels, 2) for levels in drapes]
        return np.mean([p[0] for p in pairs], axis=0), np.mean([p[1] for p in pairs], axis=0)

    hm, cm = means(measured)
    hs, cs = means(simulated)
    return float(np.sqrt(np.mean((hm - hs) ** 2 + 0.5 * (np.abs(cm - cs) ** 2).sum(axis=1))))


def _mode(values: Sequence[int]) -> int:
    v, n = np.unique(values, return_counts=True)
    return int(v[np.argmax(n)])


def _counts(values: Sequence[int]) -> dict:
    v, n = np.unique(values, return_counts=True)
    return {str(int(a)): int(b) for a, b in zip(v, n)}


class _Clock:
    """Process CPU and wall seconds per named phase of a fit (the fit JSON's ``timing.phases``)."""

    def __init__(self):
        self.phases: dict = {}
        self.cpu0, self.wall0 = time.process_time(), time.perf_counter()

    @contextlib.contextmanager
    def phase(self, name: str):
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            yield
        finally:
            p = self.phases.setdefault(name, {"cpu_s": 0.0, "wall_s": 0.0})
            p["cpu_s"] += time.process_time() - cpu
            p["wall_s"] += time.perf_counter() - wall


def _timing(clock: _Clock, evaluators: Sequence[Evaluator]) -> dict:
    """The fit's time by phase and by launch, and per stage and grid the drapes, solver steps and CPU seconds
    (what docs/fitting.md, "Fit time", reads its breakdown from)."""
    batches = [b for ev in evaluators for b in ev.batches]
    stages: dict = {}
    for b in batches:
        key = f"{b['stage']} {b['kind']} {1000 * b['spacing_m']:g} mm"
        s = stages.setdefault(key, {"launches": 0, "drapes": 0, "reused_flat_drops": 0, "solver_steps": 0,
                                    "solve_cpu_s": 0.0, "measure_cpu_s": 0.0})
        s["launches"] += 1
        for k in ("drapes", "reused_flat_drops", "solver_steps", "solve_cpu_s", "measure_cpu_s"):
            s[k] += b[k]
    for s in stages.values():
        s["solve_cpu_s_per_drape"] = s["solve_cpu_s"] / s["drapes"] if s["drapes"] else None
        s["solve_cpu_ms_per_cloth_kstep"] = 1e6 * s["solve_cpu_s"] / s["solver_steps"] if s["solver_steps"] else None
    from sim.batch import cpu_threads

    return {"cpu_s": time.process_time() - clock.cpu0, "wall_s": time.perf_counter() - clock.wall0,
            "solver_threads": cpu_threads(),
            "definition": ("process CPU (time.process_time, every thread's) and wall seconds inside fit_captures; "
                           "solver_threads: the CPU threads a launch's batch is spread over (sim.batch); phases: start "
                           "(warp axis and database start), launches (solve, measuring the simulated meshes, "
                           "scoring), quality (incl. the repeatability floor), uncertainty (bootstrap); per stage "
                           "the launches' sums; the CLI's loading of the captures and the database is outside"),
            "phases": clock.phases, "stages": stages, "batches": batches}


def fit_captures(captures: Sequence[dict], meta, sets=None, options: FitOptions | None = None, model: str = "auto",
                 start_method: str = "surrogate", axis_deg: float | None = None) -> dict:
    """Fit the fabric behind ``captures`` (capture dicts at common levels). ``sets`` are the database's
    parameter sets (:func:`sim.fitting.start.group_sets`) at the same levels, or None (start from a
    Peirce-type guess from the DC). Returns the fit dict (DESIGN §5 fit fields and more)."""
    from sim.fitting.capture import same_levels
    from sim.fitting.start import start_point

    options = options or FitOptions()
    t0 = time.perf_counter()
    clock = _Clock()
    levels_z = same_levels(captures)
    if model not in ("auto", "isotropic", "orthotropic"):
        raise InputError(f"unknown model {model!r}; use auto, isotropic or orthotropic")
    axis_est, significance, amplitude = warp_axis_from_captures(captures)
    if model == "auto":
        # orthotropic where the warp-locked second harmonic is both real (significant over the re-drapes)
        # and larger than what an isotropic simulation shows
        real = significance > _significance_threshold(len(captures))
        model = "orthotropic" if real and amplitude > ANISOTROPY_FLOOR_M else "isotropic"
    active = (True, model == "orthotropic")
    axis = math.radians(axis_deg) if axis_deg is not None else (axis_est if active[1] else 0.0)
    frame = to_material_frame(captures, axis)
    with clock.phase("start"):
        if sets:
            x0 = start_point(sets, frame, start_method, fit_ratio=active[1], mean_weight=options.mean_weight)
        else:
            x0 = np.array([math.log(0.02), 0.0])
    if options.progress:
        sys.stderr.write(f"fit: {len(captures)} captures, model {model}, start c = {1000 * math.exp(x0[0]):.2f} mm, "
                         f"ratio = {math.exp(x0[1]):.3f} ({start_method})\n")
    # the candidates are draped with the warp where the measurement has it, rather than the measurement
    # turned onto a warp-along-x simulation: on the square simulation grid a drape is not exactly
    # rotation-equivariant (the database, at axis 0, only gives the start)
    ev = Evaluator(captures, levels_z, meta, options, axis_deg=math.degrees(axis))
    coarse_h = ev.grid_spacing
    if options.optimiser == "star":
        # the resolution rule ends the search on this grid as soon as c falls below its limit
        x = optimise_star(ev, x0, active,
                          stop=lambda x: fine_spacing_for(math.exp(x[0]), coarse_h, options) is not None)
    elif options.optimiser == "brent":
        x = optimise_brent(ev, x0, active)
    else:
        raise InputError(f"unknown optimiser {options.optimiser!r}; use star or brent")
    stages = [ev]
    fine_h = fine_spacing_for(math.exp(x[0]), coarse_h, options) if options.optimiser == "star" else None
    fine_rule = "2/3 h" if options.fine_spacing is None else f"{1000 * options.fine_spacing:g} mm"
    resolution = {"rule": f"where c < {options.refine_below_c_over_h:g} h, the remaining rounds and the verification "
                          f"on a grid of {fine_rule}", "c_over_h_limit": options.refine_below_c_over_h,
                  "search_spacing_m": coarse_h, "refined": fine_h is not None,
                  "handover_bending_length_m": math.exp(x[0]) if fine_h is not None else None}
    if fine_h is not None:
        if options.progress:
            sys.stderr.write(f"fit: c = {1000 * math.exp(x[0]):.2f} mm is below {options.refine_below_c_over_h:g} grid "
                             f"spacings ({1000 * coarse_h:g} mm): the final rounds on a {1000 * fine_h:g} mm grid\n")
        # a new evaluator: objectives and warm starts of two grids are not comparable; the first fine star drops
        # from flat, its width the initial one (the grid change moves the optimum by ~10 % at fabric 3's c)
        # the same simulated time as the search grid's cap: the stable step scales with h (docs/simulator.md)
        cap = math.ceil(options.max_steps * coarse_h / fine_h) if options.max_steps else None
        ev = Evaluator(captures, levels_z, meta, options, axis_deg=math.degrees(axis), spacing=fine_h, max_steps=cap,
                       stage="fine")
        stages.append(ev)
        x = optimise_star(ev, x, active, budget=options.fine_max_simulations, stop_gain_se=options.fine_stop_gain_se)
    resolution["final_spacing_m"] = ev.grid_spacing
    resolution["stopped_early"] = ev.stopped_early if fine_h is not None else None
    final_seeds = [options.seed * 1000 + k for k in range(options.final_seeds)]
    final = ev.evaluate([x], final_seeds, kind="verification")[0]
    ev.history.pop()  # the verification batch uses other seeds: keep it out of the regression
    # the spread and SE from the final grid's evaluations only (the coarse grid's objective is another one)
    with clock.phase("uncertainty"):
        unc = parameter_uncertainty(ev.history, active, seed=options.seed)
    with clock.phase("quality"):
        q = quality(captures, final)
    # the node-count stage (sim.fitting.node_stage): only where the verified node count misses the measured mode
    node_record, node_evs, extra = None, [], {}
    if options.node_stage:
        from sim.fitting.node_stage import node_count_missed, run_node_stage

        if node_count_missed(q["nodes_measured"], q["nodes_sim"]):
            if options.progress:
                sys.stderr.write(f"fit: {q['nodes_sim']} nodes simulated against {q['nodes_measured']} measured: "
                                 "node-count stage\n")
            with clock.phase("node stage"):
                node_record, accepted, node_evs = run_node_stage(ev, final, final.x, q["nodes_measured"],
                                                                 q["dc_percent_measured"], final_seeds)
            node_record["base"] = {"bending_length_m": math.exp(final.x[0]), "bending_ratio": math.exp(final.x[1]),
                                   "uncertainty": unc,
                                   "quality": {k: v for k, v in q.items() if k != "sections_example"}}
            if accepted is not None:
                _, final, ev_node, extra = accepted
                with clock.phase("quality"):
                    q = quality(captures, final, floor=q.get("rms_floor"))
                # c's spread and SE from the stage's own star (the base's objective is another model's);
                # the ratio and axis are the base fit's, not re-searched
                with clock.phase("uncertainty"):
                    unc = {**unc, **parameter_uncertainty(ev_node.history, (True, False), seed=options.seed)}
        else:
            node_record = {"enabled": True, "triggered": False, "nodes_measured": q["nodes_measured"],
                           "nodes_sim": q["nodes_sim"],
                           "reason": "the verified modal node count is within 1 of the measured mode"}
    c, r = math.exp(final.x[0]), math.exp(final.x[1])
    resolution["final_c_over_h"] = c / ev.grid_spacing
    axis_out = math.degrees(axis) % 180.0
    if r < 1.0:  # report the stiffer direction as the warp
        r, axis_out = 1.0 / r, (axis_out + 90.0) % 180.0
    density = getattr(meta, "areal_density_kg_m2", None)
    params = {"bending_length_m": c, "bending_ratio": r if active[1] else 1.0,
              "bending_axis_deg": axis_out if active[1] else 0.0}
    if extra:
        # fitted by the node-count stage (known only to its ladder's resolution: node_stage.identifiability)
        params.update(shear_ratio=extra["shear_ratio"], softening=extra.get("softening", 0.0),
                      shear_ratio_upper_bound=node_record["shear_ratio_upper_bound"])
    all_evs = stages + node_evs
    out = {"model": model, "params": params, "start": {"method": start_method, "bending_length_m": math.exp(x0[0]),
                                                         "bending_ratio": math.exp(x0[1])},
           "uncertainty": unc, "quality": q,
           "warp_axis": {"estimated_deg": math.degrees(axis_est) % 180.0, "significance": significance,
                         "significance_threshold": _significance_threshold(len(captures)),
                         "second_harmonic_mm": 1000 * amplitude, "floor_mm": 1000 * ANISOTROPY_FLOOR_M},
           "simulations": sum(e.simulations for e in all_evs),
           "simulation_seconds": sum(e.sim_seconds for e in all_evs), "solver_steps": sum(e.steps for e in all_evs),
           "spacing_m": ev.grid_spacing, "resolution": resolution,
           "simulations_per_grid": {f"{1000 * e.grid_spacing:g} mm": e.simulations for e in stages},
           "seconds": time.perf_counter() - t0, "density_used_kg_m2": density,
           "evaluations": [{"bending_length_m": math.exp(e.x[0]), "bending_ratio": math.exp(e.x[1]),
                            "objective_m2": e.j, "spacing_m": stage.grid_spacing,
                            # what each candidate's seeds draped: the diagnosis of a DC or node-count miss
                            "dc_percent_sim": [s["dc_percent"] if s else None for s in e.sims],
                            "nodes_sim": [int(s["nodes"]) if s else None for s in e.sims],
                            **({"stage": "node", **stage.extra} if stage.extra else {})}
                           for stage in all_evs for e in stage.history]}
    if node_record is not None:
        out["node_stage"] = node_record
        if node_evs:
            out["simulations_per_grid"]["node stage"] = sum(e.simulations for e in node_evs)
    out["timing"] = _timing(clock, all_evs)
    return out
