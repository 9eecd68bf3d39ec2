"""One cloth's nodes stepped on several CPU threads (sim.solver.solve's ``node_threads``).

A Warp CPU launch runs on one core. A batch of cloths is spread over the cores by cloth (sim.batch); a single drape
can only be spread by node: its moving nodes are cut into bands of grid rows, each band's launches run on their own
thread (ctypes releases the interpreter lock for the kernel), and a barrier ends every step, since the next step
reads every band's new positions. The angle form's element pass writes terms that the step gathers from the
neighbouring rows, so each band computes its own terms for its nodes and the one-row halo around them
(:func:`gathered_elements`) into a private array: the bands never wait inside a step, and each node's arithmetic
is the one-thread solve's, so the result is the same bit for bit. The price is one barrier per step (~30 us on this
VM, most of it waking the thread that waits) and the halo's repeated terms (~5 %): 1.2–1.4x on this idle
2-core box (docs/simulator.md, "A single drape on two cores"), and slower than one thread when the other core is
busy, which :class:`BandPace` detects.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Callable, Sequence

import numpy as np


def node_bands(nodes: np.ndarray, bands: int) -> list[np.ndarray]:
    """``nodes`` (sorted global node numbers) cut into ``bands`` contiguous runs of equal length (within one): row
    bands of the grid, so that a band's neighbours lie mostly in itself."""
    return np.array_split(nodes, bands) if bands > 1 else [nodes]


# the element-term slots a node's gather reads (kernels.angle_gather): its own, those of (i -/+ 1, j), (i, j -/+ 1)
# and of the cell (i - 1, j - 1), as (di, dj)
GATHER_OFFSETS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1))


def gathered_elements(band: np.ndarray, elements: np.ndarray, nx: int, dim: int) -> np.ndarray:
    """The nodes of ``elements`` whose angle-form terms the step of ``band``'s nodes reads: the band's own and the
    halo around it (kernels.angle_gather), so that a band's element pass needs no other band's."""
    need = np.zeros(dim, dtype=bool)
    for di, dj in GATHER_OFFSETS:
        idx = band + di + dj * nx
        need[idx[(idx >= 0) & (idx < dim)]] = True
    keep = np.zeros(dim, dtype=bool)
    keep[elements] = True
    return np.flatnonzero(need & keep)


def run_in_threads(tasks: Sequence[Callable[[], object]]) -> list:
    """Run ``tasks[0]`` on this thread and the others on new threads; their results in order. An exception raised
    by a task is raised here, after every thread has ended (a task that fails must release the others, as band_steps
    does by aborting its barrier); the broken barrier the others then see is not the one raised."""
    results: list = [None] * len(tasks)
    errors: list = []

    def call(k):
        try:
            results[k] = tasks[k]()
        except BaseException as exc:  # noqa: BLE001 (re-raised on the calling thread)
            errors.append(exc)

    threads = [threading.Thread(target=call, args=(k,), daemon=True) for k in range(1, len(tasks))]
    for t in threads:
        t.start()
    call(0)
    for t in threads:
        t.join()
    if errors:  # the cause, not the BrokenBarrierError it set off in the other threads
        raise next((e for e in errors if not isinstance(e, threading.BrokenBarrierError)), errors[0])
    return results


class BandBarrier:
    """A barrier for the bands of a node_threads solve, one step at a time: each party releases a lock per other
    party and acquires the others' (C-level locks, alternating between two sets by step parity, so that a party one
    step ahead cannot release a lock twice). About 6 us a step for two threads on this CPU, against 15 us for
    threading.Barrier (its Condition allocates a lock per wait)."""

    def __init__(self, parties: int):
        self.parties = parties
        self.locks = [[[threading.Lock() for _ in range(parties)] for _ in range(2)] for _ in range(parties)]
        for party in self.locks:
            for parity in party:
                for lock in parity:
                    lock.acquire()
        self.round = [0] * parties
        self.broken = False

    def wait(self, me: int) -> None:
        parity = self.round[me] % 2
        self.round[me] += 1
        for other in range(self.parties):
            if other != me:
                self.locks[me][parity][other].release()
        for other in range(self.parties):
            if other != me:
                self.locks[other][parity][me].acquire()
        if self.broken:
            raise threading.BrokenBarrierError

    def abort(self, me: int) -> None:
        """Break the barrier: every party waiting (or about to wait) on ``me`` wakes and raises BrokenBarrierError."""
        self.broken = True
        for parity in self.locks[me]:
            for other, lock in enumerate(parity):
                if other != me:
                    try:
                        lock.release()
                    except RuntimeError:  # already released for that step
                        pass


class BandPace:
    """Which way the next chunk of a node_threads solve runs: banded (one thread per band) or serially. A band waits
    for the slowest at every step, so with the other cores busy banding is slower than one thread (measured 1.3x
    slower on this 2-core box beside one busy process, 1.2-1.4x faster when idle). Each way is tried at the start; then
    the way with the lower time per step runs, each way judged by the best of its last ``memory`` chunks (a chunk
    of ~30 ms is often slowed by the machine's other work, never sped up), and the other is re-timed every
    ``probe_every`` chunks."""

    def __init__(self, probe_every: int = 10, memory: int = 3):
        self.per_step = {True: deque(maxlen=memory), False: deque(maxlen=memory)}
        self.probe_every, self.count = probe_every, 0
        self.banded_steps = 0

    def next_banded(self) -> bool:
        self.count += 1
        banded_t, serial_t = self.per_step[True], self.per_step[False]
        if not banded_t or not serial_t:
            return not banded_t
        faster = min(banded_t) <= min(serial_t)
        return (not faster) if self.count % self.probe_every == 0 else faster

    def record(self, banded: bool, seconds_per_step: float, steps: int) -> None:
        self.per_step[banded].append(seconds_per_step)
        if banded:
            self.banded_steps += steps
