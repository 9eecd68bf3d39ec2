"""Solve one batch of Cusick drapes, spread over the CPU's cores.

A Warp launch on the CPU runs its threads one after another on one core, so a batch of B cloths in one launch
uses one core of the machine. The cloths of a batch never interact (each has its own parameter row, time step,
convergence test and freezing; the kernels index every array by cloth), so the batch can be cut into groups
solved concurrently, one Python thread per group: Warp calls its compiled CPU kernels through ctypes, which
releases the interpreter lock for the call, so the groups' kernels run in parallel. Each cloth's result is
bit-identical to the one-launch solve (tests/test_sim_batch.py). A batch of one cloth is spread the other way: its
nodes are cut into bands stepped on two threads (sim.solver.solve's ``node_threads``), also bit-identical.

The number of threads: ``threads`` if given, else the ``WORKBENCH_THREADS`` environment variable, else the cores
this process may run on. Processes that already share the cores use fewer: the test suite's xdist workers set
``WORKBENCH_THREADS=1``, and ``workbench db build --workers W`` gives each of its W worker processes cores / W threads.
CUDA batches are always one launch.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

import numpy as np

from scanner_io.errors import InputError

THREADS_ENV = "WORKBENCH_THREADS"
# a single drape's node bands (sim.solver.solve's node_threads): measured to pay on this 2-core box only (1.2x);
# more bands wait on more threads at every step
MAX_NODE_THREADS = 2


def cpu_threads(threads: int | None = None) -> int:
    """How many threads a CPU batch may use: ``threads``, else ``$WORKBENCH_THREADS``, else the usable cores."""
    if threads is None:
        text = os.environ.get(THREADS_ENV, "").strip()
        if text:
            try:
                threads = int(text)
            except ValueError:
                raise InputError(f"{THREADS_ENV} must be a whole number of threads, got {text!r}") from None
        else:
            threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if threads < 1:
        raise InputError(f"the number of threads must be at least 1, got {threads}"
                         f"{f' ({THREADS_ENV})' if os.environ.get(THREADS_ENV, '').strip() else ''}")
    return int(threads)


def interleaved_groups(n: int, parts: int) -> list[np.ndarray]:
    """Cloth indices 0..n-1 dealt round-robin into ``min(parts, n)`` groups (neighbouring cloths of a batch are
    often the same parameters at different seeds, or the same seed at neighbouring parameters: dealing them out
    balances the groups' work better than cutting the batch into blocks)."""
    parts = max(1, min(int(parts), int(n)))
    return [np.arange(g, n, parts) for g in range(parts)]


def _merge(results: list, groups: list[np.ndarray], n: int):
    """One SolveResult in the batch's order from the groups' results (times: wall of the slowest group, CPU summed)."""
    from sim.solver import SolveResult

    def gather(name):
        first = getattr(results[0], name)
        out = np.empty((n,) + first.shape[1:], dtype=first.dtype)
        for res, idx in zip(results, groups):
            out[idx] = getattr(res, name)
        return out

    failure = [None] * n
    for res, idx in zip(results, groups):
        for k, i in enumerate(idx):
            failure[i] = res.failure[k]
    arrays = {f.name: gather(f.name) for f in dataclasses.fields(SolveResult)
              if isinstance(getattr(results[0], f.name), np.ndarray)}
    return SolveResult(failure=failure, seconds=max(r.seconds for r in results),
                       cpu_seconds=sum(r.cpu_seconds for r in results),
                       compile_seconds=sum(r.compile_seconds for r in results), **arrays)


class _GroupWatch:
    """The solve callbacks of a batch's groups: the caller's callback, called by one group at a time with
    ``SolveProgress.cloth_ids`` naming that group's cloths in the caller's batch, and (``progress``) one line on
    stderr every 2 s for the whole batch, as :func:`sim.solver.solve` prints for one launch."""

    def __init__(self, callback, groups: list[np.ndarray], progress: bool):
        self.callback, self.groups, self.progress = callback, groups, progress
        self.lock = threading.Lock()
        self.steps = [0] * len(groups)
        self.converged = [0] * len(groups)
        self.speed = [0.0] * len(groups)
        self.next_report = time.perf_counter() + 2.0

    def for_group(self, g: int):
        if self.callback is None and not self.progress:
            return None

        def call(progress):
            with self.lock:
                if self.progress:
                    self.steps[g], self.converged[g] = progress.steps, int(progress.converged.sum())
                    self.speed[g] = float(np.max(progress.speed, initial=0.0))
                    if time.perf_counter() > self.next_report:
                        self.next_report = time.perf_counter() + 2.0
                        n = sum(len(idx) for idx in self.groups)
                        sys.stderr.write(f"simulate: {max(self.steps)} steps, {sum(self.converged)}/{n} converged, "
                                         f"max speed {max(self.speed):.2e} m/s ({len(self.groups)} threads)\n")
                if self.callback is None:
                    return True
                return self.callback(dataclasses.replace(progress, cloth_ids=self.groups[g],
                                                         batch_cloths=sum(len(idx) for idx in self.groups)))
        return call


def solve_drapes(params: Sequence, seeds: Sequence[int], spacing: float, device: str = "cpu",
                 dt: float | None = None, warm_from: Sequence[np.ndarray | None] | None = None,
                 threads: int | None = None, callback=None, progress: bool = False, raise_on_failure: bool = True,
                 **solve_kwargs):
    """Build the drape model of ``params`` (with their ``seeds``) and solve it to equilibrium
    (:func:`sim.builder.build_drape_model`, :func:`sim.solver.solve`, which takes ``solve_kwargs``). On the CPU the
    batch is spread over :func:`cpu_threads` threads (see the module's docstring). ``warm_from[i]``: (ncell, 3) grid
    positions to start cloth i from instead of the flat, seeded sample. ``callback``: the solver's; on more than
    one thread it is called by one thread at a time, with ``SolveProgress.cloth_ids`` naming each group's cloths.
    Returns (grid, SolveResult) with every per-cloth array in the order of ``params``; the result's ``seconds`` is
    the slowest group's wall time and ``cpu_seconds`` the groups' summed CPU time. An instability is raised (if
    ``raise_on_failure``) after every group has finished, naming the first failed cloth in batch order."""
    import warp as wp

    from sim.builder import build_drape_model
    from sim.solver import InstabilityError, load_kernels, solve

    params, seeds = list(params), list(seeds)
    warm_from = [None] * len(params) if warm_from is None else list(warm_from)
    if not (len(params) == len(seeds) == len(warm_from)):
        raise ValueError("one seed and one warm start (or None) per parameter set")
    cuda = wp.get_device(device).is_cuda
    usable = 1 if cuda else cpu_threads(threads)
    parts = min(usable, len(params))
    groups = interleaved_groups(len(params), parts) if params else [np.arange(0)]
    if len(groups) == 1 and usable > 1:
        # one cloth, several cores: band its nodes over them instead (bit-identical; only measured on 2 cores)
        solve_kwargs.setdefault("node_threads", min(usable, MAX_NODE_THREADS))

    def run(idx: np.ndarray, group_callback, group_progress: bool):
        model, init = build_drape_model([params[i] for i in idx], [seeds[i] for i in idx], spacing=spacing,
                                        device=device, dt=dt)
        ncell = model.grid.ncell
        init = init.reshape(len(idx), ncell, 3)
        for k, i in enumerate(idx):
            if warm_from[i] is not None:
                start = np.asarray(warm_from[i], dtype=init.dtype)
                if start.shape != (ncell, 3):
                    raise ValueError(f"warm start {i} has shape {start.shape}, the grid needs ({ncell}, 3)")
                init[k] = start
        res = solve(model, init.reshape(-1, 3), raise_on_failure=False, callback=group_callback,
                    progress=group_progress, **solve_kwargs)
        return model.grid, res

    if len(groups) == 1:
        grid, res = run(groups[0], callback, progress)
    else:
        load_kernels(device)  # compile (or load) once, before the threads launch
        watch = _GroupWatch(callback, groups, progress)
        with ThreadPoolExecutor(max_workers=len(groups)) as pool:
            futures = [pool.submit(run, idx, watch.for_group(g), False) for g, idx in enumerate(groups)]
            done = [f.result() for f in futures]  # re-raises a group's exception (e.g. a cancelled solve)
        grid = done[0][0]
        res = _merge([r for _, r in done], groups, len(params))
    if raise_on_failure:
        bad = [f for f in res.failure if f]
        if bad:
            raise InstabilityError(bad[0] + (f" (and {len(bad) - 1} more drapes)" if len(bad) > 1 else ""))
    return grid, res
